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
from types import ModuleType

from hybrid_transport.cli.options import HelpFormatter, OneLineParser, add_json_option, plain_text

#: the entry-point group of the benchmark modules (protocol: :mod:`hybrid_transport.cli`)
BENCHMARKS_GROUP = "hybrid_transport.benchmarks"
EXAMPLE = "hybrid-transport bench cli --json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("benchmark", metavar="BENCHMARK", choices=sorted(entry_points(group=BENCHMARKS_GROUP).names),
                        help="the benchmark to run")
    parser.add_argument("options", nargs=argparse.REMAINDER,
                        help="the benchmark's own options, e.g. --json (bench NAME --help lists them)")


def benchmark_parser(name: str) -> tuple[ModuleType, OneLineParser]:
    """Benchmark ``name``'s module (imported now) and the parser of its options, ``--json`` included."""
    module = entry_points(group=BENCHMARKS_GROUP)[name].load()
    parser = OneLineParser(prog=f"hybrid-transport bench {name}",
                           description=plain_text((module.__doc__ or "").strip()), formatter_class=HelpFormatter)
    add_json_option(parser, "print the figures as one JSON object")
    module.add_arguments(parser)
    return module, parser


def run(args: argparse.Namespace) -> int:
    module, parser = benchmark_parser(args.benchmark)
    options = parser.parse_args(args.options)
    result = module.run(options)
    if options.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:>28}: {value}")
    return 0
