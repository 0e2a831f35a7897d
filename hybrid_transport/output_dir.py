"""Where a run writes: its results directory, resolved and checked, then created and probed for writing.

A relative path is taken from the working directory and must stay inside it (``results/../../x`` would
climb out); a path elsewhere must be written absolute, as a deliberate choice. :func:`prepare_output_dir`
creates the directory and writes and removes a probe file in it, so that a run that cannot write its
results is refused before its first episode instead of losing them after the last.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from hybrid_transport.config.schema import InputError


def resolve_output_dir(value: str, label: str) -> Path:
    """The absolute directory ``value`` names; InputError starting with ``label`` (e.g. ``option '--out'``)."""
    if not value.strip():
        raise InputError(f"{label} is empty: allowed a directory path")
    if "\0" in value:
        raise InputError(f"{label} = {value!r} holds a NUL byte: allowed a path without one")
    path = Path(value).expanduser()
    if path.is_absolute():
        return Path(os.path.abspath(path))
    cwd = Path.cwd().resolve()
    resolved = (cwd / path).resolve()
    if not resolved.is_relative_to(cwd):
        raise InputError(
            f"{label} = {value!r} leaves the working directory {cwd} (to {resolved}): allowed a relative path "
            "inside it, or an absolute path to write elsewhere"
        )
    return resolved


def prepare_output_dir(value: str, label: str) -> Path:
    """:func:`resolve_output_dir`, then create the directory and probe it for writing.

    On failure nothing is left behind (directories this call created are removed) and InputError says why.
    """
    path = resolve_output_dir(value, label)
    _probe(path, value, label)
    return path


def check_output_dir(value: str, label: str) -> Path:
    """:func:`prepare_output_dir` that leaves no trace: the directories it created for the probe are removed
    again, so a command can check where it will write before any other input and create the folder only once
    everything is checked (a run folder whose existence means a run started)."""
    path = resolve_output_dir(value, label)
    for created in _probe(path, value, label):
        created.rmdir()
    return path


def _probe(path: Path, value: str, label: str) -> list[Path]:
    """Create ``path`` and write and remove a probe file in it; the directories created, innermost first.
    InputError if ``path`` or an ancestor is a file, or it cannot be written (nothing is left behind then)."""
    for existing in (path, *path.parents):
        if existing.exists():
            if not existing.is_dir():
                raise InputError(f"{label} = {value!r}: {existing} is a file: allowed a directory path")
            break
    missing = [p for p in (path, *path.parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        for created in missing:  # innermost first
            if created.is_dir():
                created.rmdir()
        raise InputError(f"{label} = {value!r}: cannot write to {path}: {error.strerror or error}") from error
    return missing
