"""Where each controller's hands close on the object, and how often (any controller or trained policy).

``hybrid-transport probe-grasp SCENARIO`` plays the controllers of ``--controllers`` and the policies of
``--checkpoint`` on the first ``--trials`` evaluation episodes of each of the scenario's objects and records, per
hand, where along the object it first closes and where it holds, and how often it closes again; it writes
``grasp_sites.json`` and ``grasp_sites.png`` (:mod:`hybrid_transport.probes.grasp`).
"""

from __future__ import annotations

import argparse

from hybrid_transport.cli.probes import add_probe_arguments

EXAMPLE = "hybrid-transport probe-grasp scenarios/eval_seen.toml --controllers scripted,oracle --trials 4"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_probe_arguments(parser, 16, "grasp_sites.json and grasp_sites.png")


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.probes.episodes import run_probe_command
    from hybrid_transport.probes.grasp import PROBE

    return run_probe_command(PROBE, args, "probe-grasp")
