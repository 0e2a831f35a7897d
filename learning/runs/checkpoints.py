"""Checkpoint files: atomic writes, safe loads, and the layout of a training run's folder.

Writing is atomic: the state is saved to a temporary file in the destination's folder, flushed and fsync'ed,
then moved over the destination with ``os.replace`` (atomic on POSIX within one file system). A run killed at any
instant therefore leaves either the previous checkpoint or the new one, never a torn file.

Loading uses ``torch.load(weights_only=True)``: a checkpoint is plain data (tensors, dicts, lists, numbers,
strings, bools, None), so loading never executes code from the file. Everything written here must stay in that
vocabulary (dataclasses are stored with ``dataclasses.asdict``).

A run folder (``hybrid-transport train ... --out DIR``) holds::

    run.json            the run's settings (method, seed, the experiment's content); a rerun must agree with
                        them (see :func:`check_run_settings`)
    experiment.toml     a copy of the experiment file the run was started from
    latest.pt           the in-progress MAPPO stage: trainer state, saved every ``checkpoint_every`` iterations
                        (after the stage's last iteration it is the stage's *last* iterate)
    <stage>_best.pt     the stage's best iterate by held-out success so far (with trainer state)
    <stage>_selection.json   best against last on the end-of-stage held-out seeds, and which one was kept
    stage1.pt           DeReCo only: the finished stage-1 teacher (the kept iterate, with trainer state)
    stage2.pt           DeReCo only: the finished stage-2 adaptive encoder, its errors and the pipeline report
    stage2_report.json  the same errors and evaluations, readable
    policy.pt           the finished policy (stage 3 for DeReCo): what ``hybrid-transport evaluate`` reads
    <stage>_log.csv     per-iteration training log (see :mod:`learning.runs.training_log`)
    tensorboard/        TensorBoard event files, one folder per stage (see :mod:`learning.runs.tensorboard_log`)

A *policy checkpoint* (``stage1.pt``, ``policy.pt``, and ``latest.pt`` too) is a dict with at least
``format``, ``method``, ``stage``, ``actor`` (state dict), ``actor_spec`` (how to rebuild the actor: see
:func:`learning.dereco.methods.actor_spec`), ``one_hot_shapes``, ``priv_dim``, ``seed``, ``scenario`` and ``env_steps``;
checkpoints written since issue 12 add ``provenance`` (:mod:`hybrid_transport.provenance`) and, where the iterate was
evaluated on held-out seeds, ``held_out`` (its summary). Older checkpoints (the format string is unchanged) load
as before: every key added since is optional for a reader.
"""

from __future__ import annotations

import json
import os
import pickle
import tempfile
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from hybrid_transport.results_writing import write_text_atomically

if TYPE_CHECKING:
    from learning.ppo.mappo import MAPPOTrainer
    from learning.ppo.networks import Actor

CHECKPOINT_FORMAT = "hybrid_transport.checkpoint/1"
RUN_SETTINGS = "run.json"
LATEST = "latest.pt"
STAGE1 = "stage1.pt"
STAGE2 = "stage2.pt"
POLICY = "policy.pt"
EXPERIMENT_COPY = "experiment.toml"


def best_name(stage: str) -> str:
    return f"{stage}_best.pt"


def selection_name(stage: str) -> str:
    return f"{stage}_selection.json"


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


#: what a checkpoint file must be, for the messages that refuse one
EXPECTED = (f"expected a hybrid_transport checkpoint (format {CHECKPOINT_FORMAT}): a torch.save zip archive of "
            "tensors, numbers, strings, lists and dicts, as training writes it")


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` with ``torch.load(weights_only=True)`` on the CPU.

    Any file that is not one raises ValueError saying what the file is and what was expected. ``torch.load``'s
    failures on an arbitrary file are no documented set (a text file gives a KeyError, a truncated one a
    RuntimeError from the zip reader, an object outside the safe vocabulary an UnpicklingError whose text
    advises unsafe loading), so every exception it raises is caught, classified by what the file is, and torch's
    own text is not repeated.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"checkpoint {path} does not exist")
    if not path.is_file():
        raise ValueError(f"checkpoint {path} is not a regular file: {EXPECTED}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except OSError as error:
        raise ValueError(f"checkpoint {path}: cannot read it: {error.strerror or error}") from None
    except Exception as error:  # noqa: BLE001 - see the docstring: torch.load's failures are no closed set
        raise ValueError(f"checkpoint {path}: {_what_it_is(path, error)}: {EXPECTED}") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"checkpoint {path} is a torch file but not a hybrid_transport checkpoint (no 'format' "
                         f"= {CHECKPOINT_FORMAT!r}): {EXPECTED}")
    return state


def _what_it_is(path: Path, error: Exception) -> str:
    """What a file ``torch.load(weights_only=True)`` refused is, in words."""
    if not zipfile.is_zipfile(path):
        return "not a torch zip archive (a text file, a truncated copy or another format)"
    if isinstance(error, pickle.UnpicklingError):
        return "it holds objects other than tensors and plain data, which are refused because loading them runs code"
    return f"a zip archive torch cannot read as a checkpoint ({type(error).__name__})"


def resolve_policy_path(path: str | Path) -> Path:
    """A checkpoint file as given, or the finished policy (else the latest state) of a run folder."""
    path = Path(path)
    if path.is_dir():
        for name in (POLICY, LATEST):
            if (path / name).is_file():
                return path / name
        raise ValueError(f"run folder {path} holds neither {POLICY} nor {LATEST}")
    return path


def check_run_settings(run_dir: Path, settings: dict[str, Any], free_keys: tuple[str, ...] = (),
                       defaults: dict[str, Any] | None = None) -> None:
    """Record ``settings`` in ``run_dir/run.json``, or check that a resumed run uses the same ones.

    Every key must agree except the ``free_keys`` (budgets and the like: a finished stage is never re-opened, but
    an unfinished one may be given a larger or smaller budget). A key the recorded file lacks (a setting added
    after the run started) agrees when this command's value is the setting's entry in ``defaults``: the run ran
    with the behaviour that default keeps. A disagreement raises ValueError naming the key.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    file = run_dir / RUN_SETTINGS
    defaults = defaults or {}
    if file.is_file():
        recorded = json.loads(file.read_text())
        for key in sorted(set(recorded) | set(settings)):
            if key in free_keys:
                continue
            if key not in recorded and key in defaults and settings.get(key) == defaults[key]:
                continue
            if recorded.get(key) != settings.get(key):
                raise ValueError(
                    f"{run_dir} was started with {key} = {recorded.get(key)!r}, this command has "
                    f"{settings.get(key)!r}: use another --out folder or the original settings"
                )
    write_json(file, settings)


def policy_state(
    *,
    method: str,
    stage: str,
    actor: Actor,
    spec: dict[str, Any],
    one_hot_shapes: tuple[str, ...],
    privileged: str,
    scenario_name: str,
    seed: int,
    env_steps: int,
    total_env_steps: int,
    seed_ranges: list[list[int]] | list[tuple[int, int]],
    wall_time_s: float,
    trainer: MAPPOTrainer | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """A policy checkpoint (module doc), with the trainer's state for resuming if given."""
    state: dict[str, Any] = {
        "method": method,
        "stage": stage,
        "actor": actor.state_dict(),
        "actor_spec": dict(spec),
        "one_hot_shapes": list(one_hot_shapes),
        "privileged": privileged,
        "priv_dim": int(spec["priv_dim"]),
        "scenario": scenario_name,
        "seed": seed,
        "env_steps": int(env_steps),
        "total_env_steps": int(total_env_steps),
        "training_seed_ranges": [list(map(int, r)) for r in seed_ranges],
        "wall_time_s": float(wall_time_s),
        **extra,
    }
    if trainer is not None:
        state["trainer"] = trainer.state_dict()
    return state


def without_trainer(state: dict[str, Any]) -> dict[str, Any]:
    """A policy checkpoint without the trainer's state (what is shipped)."""
    return {key: value for key, value in state.items() if key not in ("trainer", "format")}


#: the trainer's optimizer states: what a resume needs and a finished run does not
OPTIMIZER_STATES = ("actor_optimizer", "critic_optimizer")


def without_optimizer_states(state: dict[str, Any]) -> dict[str, Any]:
    """``state`` with its trainer's optimizer states dropped; the critic and the value normalizer stay, so a
    finished teacher can still start another stage 1 (``stage1.init_from``)."""
    if "trainer" not in state:
        return state
    trainer = {key: value for key, value in state["trainer"].items() if key not in OPTIMIZER_STATES}
    return {**state, "trainer": trainer}


def compact_finished_run(run_dir: str | Path) -> list[str]:
    """Shrink a finished run folder to what is shipped (committed): drop ``latest.pt`` and the
    ``<stage>_best.pt`` files (the kept iterates are ``stage1.pt`` and ``policy.pt``, their choice recorded in
    the selections) and the optimizer states inside the remaining checkpoints. Returns what it did, one line
    per file; ValueError if the run has no ``policy.pt`` (an unfinished run keeps what its resume needs)."""
    run_dir = Path(run_dir)
    if not (run_dir / POLICY).is_file():
        raise ValueError(f"{run_dir} holds no {POLICY}: only a finished run is compacted")
    done = []
    for path in sorted([run_dir / LATEST, *run_dir.glob("*_best.pt")]):
        if path.is_file():
            path.unlink()
            done.append(f"removed {path.name}")
    for path in sorted(run_dir.glob("*.pt")):
        state = load_checkpoint(path)
        if any(key in state.get("trainer", {}) for key in OPTIMIZER_STATES):
            save_checkpoint(path, without_optimizer_states(state))
            done.append(f"dropped the optimizer states of {path.name}")
    return done


def write_json(path: Path, record: dict[str, Any]) -> None:
    """Write ``record`` as indented JSON atomically (:func:`hybrid_transport.results_writing.write_text_atomically`:
    a temporary of its own, fsync'ed, so that two writers never share one)."""
    write_text_atomically(path, json.dumps(record, indent=2, sort_keys=True) + "\n")
