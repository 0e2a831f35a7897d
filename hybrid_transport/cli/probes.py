"""The arguments every episode probe command takes (``probe-grasp``, ``probe-filter``, ``probe-arrival``); what the
probes compute and their run are in :mod:`hybrid_transport.probes`, imported only when a probe runs."""

from __future__ import annotations

import argparse

from hybrid_transport.cli.options import (
    add_checkpoint_option,
    add_json_option,
    add_no_progress_option,
    add_out_option,
    add_scenario_argument,
    add_trials_option,
)


def add_probe_arguments(parser: argparse.ArgumentParser, default_trials: int, files: str) -> None:
    """SCENARIO, the controllers and policies to play, ``--trials`` (default ``default_trials``), ``--out`` (for
    ``files``, the report and plot), ``--json``, ``--no-progress``."""
    add_scenario_argument(parser, "scenario whose objects and evaluation episodes are probed")
    parser.add_argument("--controllers", default="", help="comma-separated controller names, e.g. scripted,oracle")
    add_checkpoint_option(parser, "a trained policy (.pt), labelled by its folder; repeatable", repeatable=True)
    add_trials_option(parser, "episodes per object and controller", default=default_trials)
    add_out_option(parser, f"folder for {files} (default: a fresh runs/{parser.prog.split()[-1]}-SCENARIO)")
    add_json_option(parser, "print the whole report as one JSON object (default: a summary)")
    add_no_progress_option(parser)
