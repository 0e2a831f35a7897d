"""How much the safety filter rewrites each controller's commands, and which of its limits does it.

``hybrid-transport probe-filter SCENARIO`` plays the controllers of ``--controllers`` and the policies of
``--checkpoint`` on the first ``--trials`` evaluation episodes of each of the scenario's objects, with the safety
filter on, and measures per command component how often and how much the filter changes the controller's
command, how often its acceleration limit was what bound it, and which fallback rungs it used; it writes
``filter_usage.json`` and ``filter_usage.png`` (:mod:`hybrid_transport.probes.filter`).
"""

from __future__ import annotations

import argparse

from hybrid_transport.cli.probes import add_probe_arguments

EXAMPLE = "hybrid-transport probe-filter scenarios/eval_seen.toml --controllers scripted --trials 4"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_probe_arguments(parser, 16, "filter_usage.json and filter_usage.png")


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.probes.episodes import run_probe_command
    from hybrid_transport.probes.filter import PROBE

    return run_probe_command(PROBE, args, "probe-filter")
