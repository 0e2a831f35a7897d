"""What the episode probes share (``probe-grasp``, ``probe-filter``, ``probe-arrival``): which controllers to play
and where to write, checked before any episode runs, their run, and the quartiles their reports give.

A probe plays named controllers (``--controllers scripted,oracle``) and trained policies (``--checkpoint PATH``,
repeatable, each labelled by its folder) on the first ``--trials`` evaluation episodes of every object of a
scenario, and writes a report and a plot into ``--out`` (default: a fresh folder under ``runs/``). A probe module
says what it computes in an :class:`EpisodeProbe`; its command (``hybrid_transport.cli.probe_*``, whose arguments
are :func:`hybrid_transport.cli.probes.add_probe_arguments`) hands that to :func:`run_probe_command`.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.config.schema import InputError


@dataclass(frozen=True)
class EpisodeProbe:
    """What one probe computes: ``compute(scenario, factories, episodes, progress)`` returns the report, which is
    written to ``report_file`` and drawn by ``plot(report, path)`` into ``plot_file``; ``summarize(report)`` is
    printed."""

    report_file: str
    plot_file: str
    compute: Callable[[Scenario, dict[str, Callable[[], Any]], int, bool], dict[str, Any]]
    plot: Callable[[dict[str, Any], Path], Path]
    summarize: Callable[[dict[str, Any]], dict[str, Any]]


def run_probe_command(probe: EpisodeProbe, args: argparse.Namespace, command: str) -> int:
    """The ``run`` of probe command ``command``: check the options, run the probe, write its report and plot, print
    its summary as JSON (the whole report with ``--json``)."""
    scenario, factories, out = probe_factories(args, command)
    report = probe.compute(scenario, factories, args.trials, not args.no_progress)
    (out / probe.report_file).write_text(json.dumps(report, indent=1))
    probe.plot(report, out / probe.plot_file)
    print(json.dumps(report) if args.json else json.dumps(probe.summarize(report), indent=1))
    print(f"wrote {out / probe.report_file} and {out / probe.plot_file}", file=sys.stderr)
    return 0


def probe_factories(args: argparse.Namespace, command: str) -> tuple[Scenario, dict[str, Callable[[], Any]], Path]:
    """Check a probe's options (:func:`hybrid_transport.cli.probes.add_probe_arguments`) and build what it plays:
    the scenario, the controllers' constructors by label, and the output folder (``--out``, default a fresh
    ``runs/COMMAND-SCENARIO``), created only once everything else was accepted. Raises :class:`InputError` naming
    the option at fault."""
    from controllers.registry import CONTROLLERS, controller_factory
    from hybrid_transport.cli.options import output_dir_or_fresh
    from hybrid_transport.config.scenario import load_scenario
    from hybrid_transport.output_dir import prepare_output_dir, resolve_output_dir

    scenario = load_scenario(args.scenario)
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    for name in names:
        if name not in CONTROLLERS or name == "policy":
            allowed = ", ".join(n for n in CONTROLLERS if n != "policy")
            raise InputError(f"option '--controllers' names {name!r}: allowed {allowed} (a policy: --checkpoint PATH)")
    if not names and not args.checkpoint:
        raise InputError("nothing to probe: give '--controllers' and/or '--checkpoint'")
    out = output_dir_or_fresh(args.out, command, Path(args.scenario).stem)
    resolve_output_dir(out, "option '--out'")
    factories = {name: controller_factory(name, scenario) for name in names}
    for checkpoint in args.checkpoint:
        label = Path(checkpoint).parent.name or checkpoint
        if label in factories:
            raise InputError(f"option '--checkpoint' = {checkpoint!r}: label {label!r} is taken; policies are "
                             "labelled by their folder")
        try:
            factories[label] = controller_factory("policy", scenario, {"checkpoint": checkpoint})
        except InputError as error:
            raise InputError(f"option '--checkpoint' = {checkpoint!r}: {error}") from error
    path = prepare_output_dir(out, "option '--out'")
    print(f"writing results to {path}", file=sys.stderr)
    return scenario, factories, path


def play_objects(scenario: Scenario, factories: dict[str, Callable[[], Any]], episodes: int,
                 record: Callable[..., list[Any]], desc: str, progress: bool = True) -> dict[str, dict[str, list[Any]]]:
    """Every controller of ``factories`` (label -> constructor) on the first ``episodes`` evaluation episodes of
    each of ``scenario``'s objects, recorded by ``record(scenario, make, object_name, episodes, seed, bar)`` (the
    seeds of :func:`hybrid_transport.evaluation.episodes.evaluate`); returns the records by label, then object."""
    names = scenario.objects.names
    played: dict[str, dict[str, list[Any]]] = {}
    with tqdm(total=episodes * len(names) * len(factories), desc=desc, unit="episode", disable=not progress) as bar:
        for label, make in factories.items():
            played[label] = {name: record(scenario, make, name, episodes, scenario.evaluation.object_seed(index), bar)
                             for index, name in enumerate(names)}
    return played


def quartiles(values: list[float]) -> dict[str, float] | None:
    """The first quartile, median and third quartile of ``values`` (None where there are none)."""
    if not values:
        return None
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return {"q1": float(q1), "median": float(median), "q3": float(q3)}
