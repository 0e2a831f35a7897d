"""``hybrid-transport catalog``: what every object of a catalog demands of the grasp.

For each object (the shipped catalog, or a scenario's catalog with its inline objects) it prints the
friction its grasp needs over the mass range at the gripper's force and the feasible share of the
paper's (mass, friction) box (:mod:`hybrid_transport.grasp_feasibility`), with the weight each robot
carries and the pads' contact tilt. ``--json`` prints ``{"objects": {NAME: {"mu_min": ...,
"feasible_share": ..., ...}}}``. The exit status is 1 when an object's feasible share is below
``--min-share``.
"""

from __future__ import annotations

import argparse
import json

from hybrid_transport.grasp_feasibility import HSR_MAX_GRIP_FORCE, grasp_feasibility
from hybrid_transport.object_catalog import ObjectSpec, load_catalog
from hybrid_transport.scene import unit_mass_properties


def catalog_report(catalog: dict[str, ObjectSpec], grip_force: float = HSR_MAX_GRIP_FORCE) -> dict:
    """Per object: split, centre of mass and the grasp's feasibility (``GraspFeasibility.as_dict``)."""
    objects = {}
    for name, spec in catalog.items():
        center_of_mass = unit_mass_properties(spec)[1]
        entry = {"split": spec.split, "center_of_mass": [float(v) for v in center_of_mass]}
        entry.update(grasp_feasibility(spec, float(center_of_mass[0]), grip_force).as_dict())
        objects[name] = entry
    return {"grip_force_n": grip_force, "objects": objects}


def add_catalog_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("catalog", help="grasp feasibility of every catalog object",
                                   description=(__doc__ or "").strip())
    parser.add_argument("--scenario", help="use this scenario's catalog (its inline objects included)")
    parser.add_argument("--grip-force", type=float, default=HSR_MAX_GRIP_FORCE,
                        help=f"squeeze per pad in N (default: the HSR's {HSR_MAX_GRIP_FORCE:.1f})")
    parser.add_argument("--min-share", type=float, default=0.95, help="least acceptable feasible share")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=_cmd_catalog)


def _cmd_catalog(args: argparse.Namespace) -> int:
    if args.scenario:
        from hybrid_transport.scenario import load_scenario

        catalog = load_scenario(args.scenario).catalog
    else:
        catalog = load_catalog()
    if not args.grip_force > 0.0:
        raise SystemExit(f"--grip-force must be > 0 N, got {args.grip_force}")
    report = catalog_report(catalog, args.grip_force)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{'object':<14} {'split':<7} {'mu_min':>7} {'feasible':>8} {'load r0/r1':>11} {'pad tilt [deg]':>15}")
        for name, entry in report["objects"].items():
            tilt = max(abs(t) for pair in entry["pad_tilt_deg"] for t in pair)
            shares = "/".join(f"{s:.2f}" for s in entry["weight_shares"])
            print(f"{name:<14} {entry['split']:<7} {entry['mu_min']:>7.3f} {entry['feasible_share']:>8.2f} "
                  f"{shares:>11} {tilt:>15.1f}")
    short = [name for name, entry in report["objects"].items() if entry["feasible_share"] < args.min_share]
    return 1 if short else 0
