"""Render the scene and run a short random-policy episode and an analytic grasp.

``hybrid-transport demo`` is the foundation demo (:mod:`hybrid_transport.sim.demo`): it renders the randomized
scene, runs a random-policy episode and an analytic grasp, and writes ``scene.png``, ``random_policy.mp4``,
``analytic_grasp.mp4`` (not with ``--no-video``) and ``summary.json`` into ``--out``. It shows what the
foundation provides before any controller exists: the composed scene (two robots, table, object, goal) with
per-episode randomization, the robots' actuators, offscreen rendering, and physics that can hold the object.
"""

from __future__ import annotations

import argparse
import json
import sys

from hybrid_transport.cli.options import (
    add_json_option,
    add_no_progress_option,
    add_out_option,
    float_in,
    int_in,
    output_dir_or_fresh,
)
from hybrid_transport.config.schema import InputError

EXAMPLE = "hybrid-transport demo --object bar --seconds 2 --no-video"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--object", default="bar", help="catalog object name")
    parser.add_argument("--seed", type=int_in(0, 2**32 - 1), default=0, help="seed of the scene's randomization")
    parser.add_argument("--seconds", type=float_in(0.0, 60.0, lo_open=True, unit=" s"), default=4.0,
                        help="length of the random-policy episode")
    add_out_option(parser, "folder the demo's files are written into (default: a fresh runs/demo)")
    parser.add_argument("--no-video", action="store_true", help="write no MP4s")
    add_json_option(parser, "print the summary as one JSON object")
    add_no_progress_option(parser)


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.output_dir import prepare_output_dir
    from hybrid_transport.sim.demo import run_demo
    from hybrid_transport.sim.object_catalog import load_catalog

    catalog = load_catalog()
    if args.object not in catalog:
        raise InputError(f"option '--object' = {args.object!r} is not a catalog object: allowed {', '.join(catalog)}")
    out = prepare_output_dir(output_dir_or_fresh(args.out, "demo"), "option '--out'")
    print(f"writing results to {out}", file=sys.stderr)
    summary = run_demo(object_name=args.object, seed=args.seed, seconds=args.seconds, out_dir=out,
                       video=not args.no_video, progress=not args.no_progress)
    if args.json:
        print(json.dumps(summary))
    else:
        for name, path in summary["outputs"].items():
            print(f"{name}: {path}")
    return 0
