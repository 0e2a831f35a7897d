"""The packages only some commands need, installed as extras of hybrid_transport (``pyproject.toml``).

``ray`` runs the cells of ``hybrid-transport sweep`` (extra ``sweep``) and ``mink`` is the reference that
``hybrid-transport bench ik`` times the safety filter against (extra ``bench``); the core installs and runs without
them. :func:`require` imports one, or says in one line which extra to install.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from hybrid_transport.config.schema import InputError


class MissingExtra(InputError):
    """A command needs a package of an extra that is not installed; the command line prints the message (which says
    what to install) as one line and exits with status 2 before anything runs."""


def require(module: str, extra: str, command: str) -> ModuleType:
    """The module ``module``, or :class:`MissingExtra` ``"<command> needs <module>: pip install
    'hybrid_transport[<extra>]'"`` when it is not installed (an error inside an installed module is not hidden)."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as error:
        if error.name != module:
            raise
        raise MissingExtra(f"{command} needs {module}: pip install 'hybrid_transport[{extra}]'") from None
