"""Run a benchmark and print its figures.

hybrid-transport bench NAME [--json] [options]; NAME --help lists a benchmark's options. The figures are printed as
aligned ``key: value`` lines, or as one JSON object with ``--json``. The benchmarks are the modules registered
under the entry-point group ``hybrid_transport.benchmarks`` (:mod:`hybrid_transport.benchmarks`); only the one
named is imported, each pulling in its own heavy dependencies.
"""

from __future__ import annotations

import argparse
import json
from importlib.metadata import entry_points

from hybrid_transport.cli.options import OneLineParser

#: the entry-point group of the benchmark modules (protocol: :mod:`hybrid_transport.cli`)
BENCHMARKS_GROUP = "hybrid_transport.benchmarks"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("benchmark", choices=sorted(entry_points(group=BENCHMARKS_GROUP).names))
    parser.add_argument("options", nargs=argparse.REMAINDER, help="the benchmark's own options, e.g. --json")


def run(args: argparse.Namespace) -> int:
    module = entry_points(group=BENCHMARKS_GROUP)[args.benchmark].load()
    parser = OneLineParser(
        prog=f"hybrid-transport bench {args.benchmark}", description=(module.__doc__ or "").strip()
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    module.add_arguments(parser)
    options = parser.parse_args(args.options)
    result = module.run(options)
    if options.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>28}: {value}")
    return 0
