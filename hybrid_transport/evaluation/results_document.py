"""The results document of an evaluation (``results.json``): each run keyed by controller name and safety filter,
with its display label, and where the results came from.

::

    {"scenario": "quickstart",
     "provenance": {"git_commit": "...", "git_dirty": false, "packages": {...},
                    "scenario": {"path": "scenarios/quickstart.toml", "sha256": "..."},
                    "command": ["hybrid-transport", "compare", "scenarios/quickstart.toml", ...]},
     "controllers": {
         "scripted": {"controller": "scripted", "safety_filter": true, "label": "scripted", "objects": {...}, ...},
         "scripted:filter_off": {"controller": "scripted", "safety_filter": false,
                                 "label": "scripted (filter off)", ...}}}

A run's key is its name (the controller's, or a policy's label) with :data:`FILTER_OFF_KEY` appended when the safety
filter was off, so a reader finds a run without parsing a display text; ``label`` is what tables and plots show.
``provenance`` is :func:`hybrid_transport.provenance.provenance` of the scenario file and, where the caller gives
it, the command line.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from hybrid_transport.provenance import provenance

if TYPE_CHECKING:
    from hybrid_transport.config.scenario import Scenario

#: appended to a run's name in its key when the safety filter was off
FILTER_OFF_KEY = ":filter_off"
#: appended to a run's name in its label when the safety filter was off
FILTER_OFF_LABEL = " (filter off)"


def run_entry(controller: str, result: dict, name: str | None = None) -> tuple[str, dict]:
    """``(key, entry)`` of one run: ``result`` (an evaluation's, with its ``safety_filter`` flag) with the fields
    ``controller`` and ``label``; ``name`` (default: ``controller``) is the run's name, e.g. a policy's label."""
    name = name or controller
    filter_on = bool(result["safety_filter"])
    key = name if filter_on else name + FILTER_OFF_KEY
    return key, {"controller": controller, "label": name if filter_on else name + FILTER_OFF_LABEL, **result}


def results_document(scenario: Scenario, runs: Sequence[tuple[str, dict]],
                     command: Sequence[str] | None = None) -> dict:
    """The document of the module doc for ``runs`` (``(key, entry)`` pairs of :func:`run_entry`) on ``scenario``;
    ``command`` is the command line that ran them (``sys.argv``; None: not recorded, e.g. a sweep's worker).
    ValueError if two runs share a key."""
    controllers = dict(runs)
    if len(controllers) != len(runs):
        keys = [key for key, _ in runs]
        raise ValueError(f"two runs are keyed {next(k for k in keys if keys.count(k) > 1)!r}")
    return {"scenario": scenario.name,
            "provenance": provenance(scenario_file=scenario.source or None, command=command),
            "controllers": controllers}
