"""How close each episode's object comes to the goal, when, and where it ends (never there, or there and left).

``hybrid-transport probe-arrival SCENARIO`` plays the controllers of ``--controllers`` and the policies of
``--checkpoint`` on the first ``--trials`` evaluation episodes of each of the scenario's objects and records each
episode's distance from the object to the goal at every step: its closest approach, whether it arrived and left
again, and how the pair holds the object near the goal; it writes ``goal_arrival.json`` and ``goal_arrival.png``
(:mod:`hybrid_transport.probes.arrival`).
"""

from __future__ import annotations

import argparse

from hybrid_transport.cli.probes import add_probe_arguments

EXAMPLE = "hybrid-transport probe-arrival scenarios/eval_seen.toml --controllers scripted --trials 4"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_probe_arguments(parser, 32, "goal_arrival.json and goal_arrival.png")


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.probes.arrival import PROBE
    from hybrid_transport.probes.episodes import run_probe_command

    return run_probe_command(PROBE, args, "probe-arrival")
