"""Learning curves, success table and failure bars.

``hybrid-transport plot-training RUN... --out DIR`` draws the learning curves of run folders (grouped by method;
seeds give the spread) into ``tracking_reward.png``, ``training_success.png``, ``mean_reward.png`` and
``never_lifted.png`` and, given ``evaluate --json`` outputs (``--results``), the success table
(``success_table.png``, ``success_table.md``) and the failure-type bars (``failure_types.png``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hybrid_transport.cli.options import add_json_option, add_out_option, int_in, output_dir_or_fresh

EXAMPLE = (
    "hybrid-transport plot-training checkpoints/table1/dereco_seed0 checkpoints/table1/dereco_seed1 --out runs/plots"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders (grouped by method; seeds give the spread)")
    add_out_option(parser, "folder for the PNG files (default: a fresh runs/plot-training)")
    parser.add_argument("--results", nargs="*", default=[], help="evaluate --json outputs for the table and bars")
    parser.add_argument("--x", default="env_steps", choices=("env_steps", "total_env_steps", "wall_time_s"),
                        help="the curves' x axis")
    parser.add_argument("--smooth", type=int_in(1, 100_000), default=10, help="moving-average window in iterations")
    add_json_option(parser, 'print {"written": [paths]} as one JSON object')


def run(args: argparse.Namespace) -> int:
    from hybrid_transport.output_dir import prepare_output_dir
    from learning.experiments.plots import (
        load_results,
        plot_failure_bars,
        plot_learning_curves,
        plot_success_table,
        run_curves,
        success_table_markdown,
    )

    out = prepare_output_dir(output_dir_or_fresh(args.out, "plot-training"), "option '--out'")
    try:
        curves = run_curves([Path(r) for r in args.runs], x=args.x)
        written = [plot_learning_curves(curves, out / "tracking_reward.png", x_label=args.x, smooth=args.smooth)]
        runs = [Path(r) for r in args.runs]
        for column_name, file_name in (("success", "training_success.png"), ("mean_reward", "mean_reward.png"),
                                       ("fail_grasp_lift", "never_lifted.png")):
            written.append(plot_learning_curves(run_curves(runs, x=args.x, y=column_name), out / file_name,
                                                x_label=args.x, y_label=column_name.replace("_", " "),
                                                smooth=args.smooth))
        if args.results:
            results = load_results([Path(r) for r in args.results])
            written.append(plot_success_table(results, out / "success_table.png"))
            (out / "success_table.md").write_text(success_table_markdown(results) + "\n")
            written.append(out / "success_table.md")
            written.append(plot_failure_bars(results, out / "failure_types.png"))
    except ValueError as error:
        raise SystemExit(f"error: {error}") from error
    if args.json:
        print(json.dumps({"written": [str(path) for path in written]}))
    else:
        for path in written:
            print(path, file=sys.stderr)
    return 0
