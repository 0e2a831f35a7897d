"""MuJoCo's log file kept out of the working directory.

On every warning (a singular inertia, a NaN in the state, too many contacts) MuJoCo's default handler prints the
message on stderr *and* appends it to ``MUJOCO_LOG.TXT`` in the process's working directory, so a run leaves that
file in whatever folder it was started from, a checkout included. :func:`keep_log_out_of_working_directory` turns
the file off through MuJoCo's log configuration (``mujoco.MjLogConfig``), keeping the stderr line: a warning is
still seen, and what the environment does about a bad step (its divergence flag, the safe stop) is recorded in
the results. It is a C-level setting, not a Python callback, so MuJoCo's rollout threads never call into Python.

The package calls :func:`configure_on_mujoco_import` on import (:mod:`hybrid_transport`), in every process that
uses it (Ray's workers too): MuJoCo is configured at once if it is already imported, otherwise right after its
first import. Importing the package therefore does not import MuJoCo (half a second), so that a command's
``--help`` or a module that never simulates stays fast; no MuJoCo warning can precede MuJoCo's import.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from types import ModuleType


def keep_log_out_of_working_directory() -> None:
    """Stop MuJoCo writing ``MUJOCO_LOG.TXT``; its warnings still go to stderr."""
    import mujoco

    config = mujoco.MjLogConfig.get()
    config.logto_file = False
    config.set()


class _ConfiguringLoader(importlib.abc.Loader):
    """MuJoCo's own loader, followed by :func:`keep_log_out_of_working_directory` once the module is executed."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self._loader = loader

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self._loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self._loader.exec_module(module)
        keep_log_out_of_working_directory()


class _MujocoImportHook(importlib.abc.MetaPathFinder):
    """A meta-path finder that answers only for ``mujoco``, once: it finds MuJoCo with the finders after it and
    wraps the loader in :class:`_ConfiguringLoader`."""

    def find_spec(self, fullname: str, path=None, target=None) -> importlib.machinery.ModuleSpec | None:
        if fullname != "mujoco":
            return None
        sys.meta_path.remove(self)  # once: the real finders answer from now on
        for finder in sys.meta_path:
            spec = finder.find_spec(fullname, path, target) if hasattr(finder, "find_spec") else None
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _ConfiguringLoader(spec.loader)
                return spec
        return None


def configure_on_mujoco_import() -> None:
    """Run :func:`keep_log_out_of_working_directory` now if MuJoCo is imported, else right after its import."""
    if "mujoco" in sys.modules:
        keep_log_out_of_working_directory()
    elif not any(isinstance(finder, _MujocoImportHook) for finder in sys.meta_path):
        sys.meta_path.insert(0, _MujocoImportHook())
