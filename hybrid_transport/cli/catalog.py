"""Grasp feasibility of every catalog object.

``hybrid-transport catalog`` says what every object of a catalog demands of the grasp. For each object (the
shipped catalog, or a scenario's catalog with its inline objects) it prints the friction its grasp needs over the
mass range at the gripper's force and the feasible share of the paper's (mass, friction) box
(:mod:`hybrid_transport.sim.grasp_feasibility`), with the weight each robot carries and the pads' contact tilt,
and what the catalog's geometric grasp rules measure at each grasp point
(:func:`~hybrid_transport.sim.object_catalog.grasp_geometry`: inside the object, width between the pads, height
above the lowest point; a catalog or scenario whose object breaks a rule is refused when it loads, naming the
rule). ``--json`` prints ``{"objects": {NAME: {"mu_min": ..., "feasible_share": ..., ...}}}``. The exit status is
1 when an object's feasible share is below ``--min-share``.
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from hybrid_transport.cli.options import add_json_option, float_in

if TYPE_CHECKING:
    from hybrid_transport.sim.object_catalog import ObjectSpec

EXAMPLE = "hybrid-transport catalog --scenario scenarios/eval_unseen.toml --json"


def catalog_report(catalog: dict[str, ObjectSpec], grip_force: float | None = None) -> dict:
    """Per object: split, centre of mass and the grasp's feasibility (``GraspFeasibility.as_dict``) at
    ``grip_force`` per pad (default: the HSR's maximum)."""
    from hybrid_transport.sim.grasp_feasibility import HSR_MAX_GRIP_FORCE, grasp_feasibility
    from hybrid_transport.sim.object_catalog import grasp_geometry
    from hybrid_transport.sim.scene import unit_mass_properties

    grip_force = HSR_MAX_GRIP_FORCE if grip_force is None else grip_force
    objects = {}
    for name, spec in catalog.items():
        center_of_mass = unit_mass_properties(spec)[1]
        entry = {"split": spec.split, "center_of_mass": [float(v) for v in center_of_mass]}
        entry.update(grasp_feasibility(spec, float(center_of_mass[0]), grip_force).as_dict())
        entry["geometry"] = [
            {"inside": g.inside_hull and g.pinched, "width_m": g.width, "height_above_lowest_m": g.height_above_lowest}
            for g in grasp_geometry(spec)
        ]
        objects[name] = entry
    return {"grip_force_n": grip_force, "objects": objects}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", help="use this scenario's catalog, its inline objects included (default: "
                                           "the shipped catalog)")
    parser.add_argument("--grip-force", type=float_in(0.0, 100.0, lo_open=True, unit=" N"),
                        help="squeeze per pad in N (default: the HSR's maximum grip force)")
    parser.add_argument("--min-share", type=float_in(0.0, 1.0), default=0.95,
                        help="least acceptable feasible share: a smaller one makes the exit status 1")
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    if args.scenario:
        from hybrid_transport.config.scenario import load_scenario

        catalog = load_scenario(args.scenario).catalog
    else:
        from hybrid_transport.sim.object_catalog import load_catalog

        catalog = load_catalog()
    report = catalog_report(catalog, args.grip_force)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{'object':<14} {'split':<7} {'mu_min':>7} {'feasible':>8} {'load r0/r1':>11} {'pad tilt [deg]':>15} "
              f"{'width [m]':>10}")
        for name, entry in report["objects"].items():
            tilt = max(abs(t) for pair in entry["pad_tilt_deg"] for t in pair)
            shares = "/".join(f"{s:.2f}" for s in entry["weight_shares"])
            width = max(g["width_m"] for g in entry["geometry"])
            print(f"{name:<14} {entry['split']:<7} {entry['mu_min']:>7.3f} {entry['feasible_share']:>8.2f} "
                  f"{shares:>11} {tilt:>15.1f} {width:>10.3f}")
    short = [name for name, entry in report["objects"].items() if entry["feasible_share"] < args.min_share]
    return 1 if short else 0
