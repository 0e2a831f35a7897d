"""Checkpoint files: atomic writes, safe loads, and the layout of a training run's folder.

Writing is atomic: the state is saved to a temporary file in the destination's folder, flushed and fsync'ed,
then moved over the destination with ``os.replace`` (atomic on POSIX within one file system). A run killed at any
instant therefore leaves either the previous checkpoint or the new one, never a torn file.

Loading uses ``torch.load(weights_only=True)``: a checkpoint is plain data (tensors, dicts, lists, numbers,
strings, bools, None), so loading never executes code from the file. Everything written here must stay in that
vocabulary (dataclasses are stored with ``dataclasses.asdict``).

A run folder (``hybrid-transport train ... --out DIR``) holds::

    run.json            the command's settings; a rerun must agree with them (see :func:`check_run_settings`)
    latest.pt           the in-progress MAPPO stage: trainer state, saved every ``checkpoint_every`` iterations
    stage1.pt           DeReCo only: the finished stage-1 teacher (a policy checkpoint + trainer state)
    stage2.pt           DeReCo only: the finished stage-2 adaptive encoder and its losses
    policy.pt           the finished policy (stage 3 for DeReCo): what ``hybrid-transport evaluate`` reads
    <stage>_log.csv     per-iteration training log (see :mod:`learning.training_log`)

A *policy checkpoint* (``stage1.pt``, ``policy.pt``, and ``latest.pt`` too) is a dict with at least
``format``, ``method``, ``stage``, ``actor`` (state dict), ``actor_spec`` (how to rebuild the actor: see
:func:`learning.methods.actor_spec`), ``one_hot_shapes``, ``priv_dim``, ``seed``, ``scenario`` and ``env_steps``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

CHECKPOINT_FORMAT = "hybrid_transport.checkpoint/1"
RUN_SETTINGS = "run.json"
LATEST = "latest.pt"
STAGE1 = "stage1.pt"
STAGE2 = "stage2.pt"
POLICY = "policy.pt"


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` to ``path`` atomically (temporary file + fsync + ``os.replace``); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as stream:
            torch.save({"format": CHECKPOINT_FORMAT, **state}, stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` with ``torch.load(weights_only=True)`` on the CPU."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {path} does not exist")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a hybrid_transport checkpoint (format {CHECKPOINT_FORMAT})")
    return state


def resolve_policy_path(path: str | Path) -> Path:
    """A checkpoint file as given, or the finished policy (else the latest state) of a run folder."""
    path = Path(path)
    if path.is_dir():
        for name in (POLICY, LATEST):
            if (path / name).is_file():
                return path / name
        raise ValueError(f"run folder {path} holds neither {POLICY} nor {LATEST}")
    return path


def check_run_settings(run_dir: Path, settings: dict[str, Any], free_keys: tuple[str, ...] = ()) -> None:
    """Record ``settings`` in ``run_dir/run.json``, or check that a resumed run uses the same ones.

    Every key must agree except the ``free_keys`` (budgets and the like: a finished stage is never re-opened, but
    an unfinished one may be given a larger or smaller budget). A disagreement raises ValueError naming the key.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    file = run_dir / RUN_SETTINGS
    if file.is_file():
        recorded = json.loads(file.read_text())
        for key in sorted(set(recorded) | set(settings)):
            if key in free_keys:
                continue
            if recorded.get(key) != settings.get(key):
                raise ValueError(
                    f"{run_dir} was started with {key} = {recorded.get(key)!r}, this command has "
                    f"{settings.get(key)!r}: use another --out folder or the original settings"
                )
    temporary = file.with_suffix(".json.tmp")
    temporary.write_text(json.dumps(settings, indent=2, sort_keys=True) + "\n")
    os.replace(temporary, file)
