"""Where a checkpoint or a result came from: code version, package versions, input files and their hashes.

:func:`provenance` returns a plain dict (weights_only-loadable, JSON-serialisable)::

    {"git_commit": "8de45d2...", "git_dirty": false,
     "packages": {"torch": "2.13.0", "mujoco": "4.0.1", ...},
     "scenario": {"path": "scenarios/train.toml", "sha256": "..."},
     "experiment": {"path": "scenarios/experiments/dereco.toml", "sha256": "...", "digest": "..."},
     "deployment": {"path": "scenarios/real_robot.toml", "sha256": "..."},
     "command": ["hybrid-transport", "compare", "scenarios/quickstart.toml", "--controllers", "oracle,mpc"]}

``deployment`` is the scenario whose chain and sensors a domain-randomized training run took (the experiment's
``domain_randomization.deployment``), only where there is one; ``command`` the command line that produced the
result (its program's name, then its arguments), only where one is given.

Paths are relative to the repository (the folder holding ``models/`` and ``scenarios/``, see
:func:`hybrid_transport.paths.data_root`) when they lie inside it, so that a shipped checkpoint or result cites
``checkpoints/...`` and ``scenarios/...`` wherever the repository is checked out; paths outside it stay absolute.
A file's ``sha256`` is of its bytes; an experiment's ``digest`` is of its validated content
(:meth:`learning.runs.experiment.Experiment.digest`). ``git_commit`` is None outside a git checkout.
"""

from __future__ import annotations

import hashlib
import subprocess
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from hybrid_transport.paths import data_root

PACKAGES = ("hybrid_transport", "torch", "numpy", "mujoco", "pin", "qpsolvers", "daqp")


def repo_relative(path: str | Path) -> str:
    """``path`` relative to the repository root if it lies inside it, else absolute (POSIX separators)."""
    resolved = Path(path).resolve()
    try:
        return resolved.relative_to(data_root().resolve()).as_posix()
    except ValueError:
        return resolved.as_posix()


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _git(*args: str) -> str | None:
    try:
        result = subprocess.run(["git", *args], cwd=data_root(), capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return result.stdout.strip() if result.returncode == 0 else None


def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def file_record(path: str | Path) -> dict[str, str]:
    return {"path": repo_relative(path), "sha256": file_sha256(path)}


def provenance(*, scenario_file: str | Path | None = None, experiment_file: str | Path | None = None,
               experiment_digest: str | None = None, deployment_file: str | Path | None = None,
               command: Sequence[str] | None = None) -> dict[str, Any]:
    """The record of the module doc; files that do not exist (e.g. an in-memory scenario) are left out."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    record: dict[str, Any] = {
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": bool(status) if status is not None else None,
        "packages": package_versions(),
    }
    if scenario_file and Path(scenario_file).is_file():
        record["scenario"] = file_record(scenario_file)
    if experiment_file and Path(experiment_file).is_file():
        record["experiment"] = {**file_record(experiment_file), "digest": experiment_digest}
    if deployment_file and Path(deployment_file).is_file():
        record["deployment"] = file_record(deployment_file)
    if command is not None:
        record["command"] = [Path(command[0]).name, *command[1:]] if command else []
    return record
