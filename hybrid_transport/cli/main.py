"""The ``hybrid-transport`` command line.

Subcommands are small functions that parse their arguments and hand off to library code,
so everything the CLI does is also reachable from Python.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from hybrid_transport.benchmarks import BENCHMARKS
from hybrid_transport.config.schema import InputError


def _cmd_bench(args: argparse.Namespace) -> int:
    # Import only the benchmark asked for: each pulls in its own heavy dependencies.
    module = importlib.import_module(BENCHMARKS[args.benchmark])
    parser = argparse.ArgumentParser(
        prog=f"hybrid-transport bench {args.benchmark}", description=(module.__doc__ or "").strip()
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    module.add_arguments(parser)
    args = parser.parse_args(args.options)
    result = module.run(args)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>28}: {value}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from hybrid_transport.cli.demo import run_demo
    from hybrid_transport.sim.object_catalog import load_catalog
    from hybrid_transport.output_dir import prepare_output_dir

    catalog = load_catalog()
    if args.object not in catalog:
        raise InputError(f"option '--object' = {args.object!r} is not a catalog object: allowed {', '.join(catalog)}")
    if not 0.0 < args.seconds <= 60.0:
        raise InputError(f"option '--seconds' = {args.seconds}: allowed (0, 60] s")
    if not 0 <= args.seed < 2**32:
        raise InputError(f"option '--seed' = {args.seed}: allowed [0, {2**32 - 1}]")
    run_demo(
        object_name=args.object,
        seed=args.seed,
        seconds=args.seconds,
        out_dir=prepare_output_dir(args.out, "option '--out'"),
        video=not args.no_video,
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hybrid-transport", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    bench = sub.add_parser(
        "bench",
        help="run a benchmark and print its figures",
        description="hybrid-transport bench NAME [--json] [options]; NAME --help lists a benchmark's options",
    )
    bench.add_argument("benchmark", choices=sorted(BENCHMARKS))
    bench.add_argument("options", nargs=argparse.REMAINDER, help="the benchmark's own options, e.g. --json")
    bench.set_defaults(func=_cmd_bench)

    demo = sub.add_parser("demo", help="render the scene and run a short random-policy episode")
    demo.add_argument("--object", default="bar", help="catalog object name")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--seconds", type=float, default=4.0)
    demo.add_argument("--out", default="results/demo")
    demo.add_argument("--no-video", action="store_true")
    demo.set_defaults(func=_cmd_demo)

    from hybrid_transport.cli.catalog import add_catalog_command
    from hybrid_transport.probes import arrival, filter, grasp
    from hybrid_transport.probes.episodes import add_probe_command
    from hybrid_transport.cli.run import add_run_commands

    add_catalog_command(sub)
    add_run_commands(sub)
    add_probe_command(sub, grasp.PROBE)
    add_probe_command(sub, filter.PROBE)
    add_probe_command(sub, arrival.PROBE)
    from learning.cli.commands import add_learning_commands

    add_learning_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run a subcommand; a bad input (:class:`InputError`) is one line on stderr and exit status 2."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as error:
        print("error: " + " ".join(str(error).split()), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
