"""How a results folder is written: atomically, the files of one run as one set, by one writer at a time.

*Atomic, as one set* (:func:`write_together`): each file is written to a temporary file in the destination folder
(so that the rename never crosses a file system), flushed and fsync'ed; only once every file of the set is
complete on disk are they moved over their destinations with ``os.replace`` (atomic on POSIX), back to back, and
the folder's entry is fsync'ed. A run killed while writing leaves the previous set or the new one, never a torn
file: at worst, a kill between the renames of one set (microseconds, after all the writing) leaves the new
``results.png`` beside the previous ``results.json``. Temporaries of a failed write are removed. This is how SQLite
and git write: through a temporary file and a rename.

*One writer at a time* (:func:`results_lock`): a command that writes a results folder holds an exclusive
``flock`` on ``<folder>/.results.lock`` from before its first episode until its results are written. A second run
into the same folder is refused at once, in one line naming the folder and the holder's process id, before it does
any work (an :class:`~hybrid_transport.config.schema.InputError`, exit status 2): two runs would otherwise both
report success and only the last one's results survive. The lock dies with its process (a killed run never leaves
a stale lock), and the lock file is removed when the run ends.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from hybrid_transport.config.schema import InputError

#: the lock file of a results folder (hidden: it is no result)
LOCK_NAME = ".results.lock"
#: the permissions of a written file: what ``open`` gives under the usual umask 022 (``mkstemp`` makes 0600)
FILE_MODE = 0o644


def write_together(folder: str | Path, writers: Mapping[str, Callable[[Path], object]]) -> list[Path]:
    """Write each file ``name`` of ``folder`` by calling ``writers[name](temporary_path)``, then move them all into
    place (module doc); returns the written paths. A temporary keeps its destination's suffix, so that a writer
    choosing the format by extension (matplotlib's ``savefig``) writes the right one."""
    folder = Path(folder)
    temporaries: dict[str, Path] = {}
    try:
        for name, write in writers.items():
            handle, temporary = tempfile.mkstemp(prefix=f".{name}.", suffix=Path(name).suffix, dir=folder)
            os.close(handle)
            temporaries[name] = Path(temporary)
            write(temporaries[name])
            _fsync(temporaries[name])
            os.chmod(temporaries[name], FILE_MODE)
        for name, temporary in temporaries.items():
            os.replace(temporary, folder / name)
        _fsync(folder)
    finally:
        for temporary in temporaries.values():
            temporary.unlink(missing_ok=True)
    return [folder / name for name in writers]


def write_text_atomically(path: str | Path, text: str) -> Path:
    """:func:`write_together` of one text file."""
    path = Path(path)
    write_together(path.parent, {path.name: lambda temporary: temporary.write_text(text)})
    return path


def _fsync(path: Path) -> None:
    handle = os.open(path, os.O_RDONLY)
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


@contextmanager
def results_lock(folder: str | Path) -> Iterator[Path]:
    """Hold the results folder ``folder`` (an existing directory) for this run (module doc); yields the folder.
    InputError at once if another run holds it."""
    folder = Path(folder)
    path = folder / LOCK_NAME
    while True:
        handle = os.open(path, os.O_RDWR | os.O_CREAT, FILE_MODE)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(handle, 32).decode(errors="replace").strip() or "unknown"
            os.close(handle)
            raise InputError(f"results folder {folder} is being written by another run (process {holder}, lock "
                             f"{path}): allowed one run per results folder at a time; wait for it to end or give "
                             "another --out") from None
        if _same_file(handle, path):
            break
        os.close(handle)  # the holder removed the file as we locked it: lock the one now there
    try:
        os.ftruncate(handle, 0)
        os.write(handle, f"{os.getpid()}\n".encode())
        yield folder
    finally:
        path.unlink(missing_ok=True)  # before the unlock, so that nobody locks a file that is gone
        os.close(handle)


def _same_file(handle: int, path: Path) -> bool:
    """Whether the open ``handle`` is still the file at ``path`` (not one removed since it was opened)."""
    try:
        return os.stat(path).st_ino == os.fstat(handle).st_ino
    except FileNotFoundError:
        return False
