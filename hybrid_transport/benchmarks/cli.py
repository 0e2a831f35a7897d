"""How long ``--help`` takes for every command, each in a fresh interpreter (what a user waits for).

Times ``python -m hybrid_transport.cli --help``, ``--version`` and ``COMMAND --help`` for every registered
command, ``--repeats`` times each in a fresh subprocess, and reports each one's fastest and median wall time in
seconds, the slowest median, and whether every median is under ``--limit`` (one second by default): a command's
``--help`` imports only the command modules, so a heavy import (torch, MuJoCo, Pinocchio, Ray, matplotlib) at a
command module's top level shows up here. The machine's load counts: run it on an idle machine to compare.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from importlib.metadata import entry_points

from hybrid_transport.cli.main import COMMANDS_GROUP
from hybrid_transport.cli.options import float_in, int_in

NAME = "cli"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--repeats", type=int_in(1, 100), default=3, help="runs of each command line")
    parser.add_argument("--limit", type=float_in(0.0, 60.0, lo_open=True), default=1.0,
                        help="the wall time in seconds every median must stay under")


def _wall_times(argv: list[str], repeats: int) -> list[float]:
    """Wall seconds of ``python -m hybrid_transport.cli ARGV`` in a fresh subprocess, ``repeats`` times; a
    command line that fails raises RuntimeError with its stderr."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "hybrid_transport.cli", *argv], capture_output=True, text=True)
        times.append(time.perf_counter() - started)
        if done.returncode != 0:
            raise RuntimeError(f"hybrid-transport {' '.join(argv)} exited {done.returncode}: {done.stderr.strip()}")
    return times


def run(args: argparse.Namespace) -> dict:
    lines = {"--help": ["--help"], "--version": ["--version"]}
    lines |= {f"{name} --help": [name, "--help"] for name in sorted(entry_points(group=COMMANDS_GROUP).names)}
    result: dict = {"benchmark": NAME, "repeats": args.repeats, "limit_s": args.limit}
    medians = {}
    for label, argv in lines.items():
        times = _wall_times(argv, args.repeats)
        medians[label] = statistics.median(times)
        result[f"{label} median_s"] = round(medians[label], 3)
        result[f"{label} min_s"] = round(min(times), 3)
    slowest = max(medians, key=medians.get)
    result["slowest"] = slowest
    result["slowest_median_s"] = round(medians[slowest], 3)
    result["all_under_limit"] = all(m < args.limit for m in medians.values())
    return result
