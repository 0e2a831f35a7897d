"""Two results on the same episodes, object by object: who succeeds where the other fails, and whether it is chance.

``hybrid-transport pair A B`` reads two results files of one scenario (``results.json`` of ``run``, ``compare`` or
``evaluate``, or a sweep run's ``sweep_result.json``; a folder holding one will do), matches their episodes by
seed, environment and episode index (refusing files whose episodes differ in object, mass, friction or table),
and prints per object the success of each, the episodes only A or only B succeeded in, the paired difference with
its 95 % interval and McNemar's exact p-value (:mod:`hybrid_transport.evaluation.paired`). A file holding several
controllers (``compare``'s) needs ``--controller-a`` or ``--controller-b`` to say which. It writes nothing.
"""

from __future__ import annotations

import argparse

from hybrid_transport.cli.options import add_json_option

EXAMPLE = "hybrid-transport pair checkpoints/estimated/eval_unseen checkpoints/table1/dereco_seed0"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("a", metavar="A", help="the first results file (or a folder holding one)")
    parser.add_argument("b", metavar="B", help="the second results file (or a folder holding one)")
    parser.add_argument("--controller-a", help="the controller of A to compare, where A holds several")
    parser.add_argument("--controller-b", help="the controller of B to compare, where B holds several")
    add_json_option(parser)


def run(args: argparse.Namespace) -> int:
    import json

    from hybrid_transport.evaluation.paired import as_json, format_table, load_outcomes, pair_outcomes

    name_a, a = load_outcomes(args.a, args.controller_a)
    name_b, b = load_outcomes(args.b, args.controller_b)
    label_a, label_b = f"{name_a} ({args.a})", f"{name_b} ({args.b})"
    rows = pair_outcomes(a, b)
    print(json.dumps(as_json(label_a, label_b, rows)) if args.json else format_table(label_a, label_b, rows))
    return 0
