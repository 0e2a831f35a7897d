"""What the episode probes' commands share (``probe-grasp``, ``probe-filter``): which controllers to play and where
to write, checked before any episode runs.

A probe plays named controllers (``--controllers scripted,oracle``) and trained policies (``--policy PATH``,
repeatable, each labelled by its folder) on the first ``--episodes`` evaluation episodes of every object of a
scenario, and writes a report and a plot into ``--out``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hybrid_transport.scenario import Scenario
from hybrid_transport.scenario_schema import InputError


def add_probe_arguments(parser: argparse.ArgumentParser, default_episodes: int, writes: str) -> None:
    """The options every episode probe takes; ``writes`` names the files ``--out`` receives."""
    parser.add_argument("scenario", help="scenario whose objects and evaluation episodes are probed")
    parser.add_argument("--controllers", default="", help="comma-separated controller names, e.g. scripted,oracle")
    parser.add_argument("--policy", action="append", default=[], metavar="CHECKPOINT",
                        help="a trained policy (.pt), labelled by its folder; repeatable")
    parser.add_argument("--episodes", type=int, default=default_episodes,
                        help="episodes per object and controller (default %(default)s)")
    parser.add_argument("--out", required=True, help=f"folder for {writes}")
    parser.add_argument("--no-progress", action="store_true")


def probe_factories(args: argparse.Namespace) -> tuple[Scenario, dict[str, Callable[[], Any]], Path]:
    """Check a probe's options (:func:`add_probe_arguments`) and build what it plays: the scenario, the
    controllers' constructors by label, and the output folder, created only once everything else was accepted.
    Raises :class:`InputError` naming the option at fault."""
    from controllers.registry import CONTROLLERS, controller_factory
    from hybrid_transport.machine_limits import MAX_TRIALS
    from hybrid_transport.output_dir import prepare_output_dir, resolve_output_dir
    from hybrid_transport.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if not 1 <= args.episodes <= MAX_TRIALS:
        raise InputError(f"option '--episodes' = {args.episodes}: allowed [1, {MAX_TRIALS}]")
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    for name in names:
        if name not in CONTROLLERS or name == "policy":
            allowed = ", ".join(n for n in CONTROLLERS if n != "policy")
            raise InputError(f"option '--controllers' names {name!r}: allowed {allowed} (a policy: --policy PATH)")
    if not names and not args.policy:
        raise InputError("nothing to probe: give '--controllers' and/or '--policy'")
    resolve_output_dir(args.out, "option '--out'")
    factories = {name: controller_factory(name, scenario) for name in names}
    for checkpoint in args.policy:
        label = Path(checkpoint).parent.name or checkpoint
        if label in factories:
            raise InputError(f"option '--policy' = {checkpoint!r}: label {label!r} is taken; policies are labelled "
                             "by their folder")
        try:
            factories[label] = controller_factory("policy", scenario, {"checkpoint": checkpoint})
        except InputError as error:
            raise InputError(f"option '--policy' = {checkpoint!r}: {error}") from error
    return scenario, factories, prepare_output_dir(args.out, "option '--out'")
