"""The paper's Table I from a sweep's aggregate: ``summary.json`` and ``table1.md`` beside the paper's numbers.

``summary.json`` is shaped for readers who want one number per method and object::

    {"methods": {METHOD: {"seeds": N,
                          "seen_avg": {"mean": x, "ci95": [lo, hi]}, "unseen_avg": {...},
                          "objects": {OBJECT: {"mean": x, "ci95": [lo, hi]}}}}}

METHOD is a ``train --method`` name. Each statistic is over the run seeds (one value per seed: that run's
success rate over its evaluation trials), with the 95 % t interval ``mean -/+ t_{0.975, n-1} s / sqrt(n)``
of :func:`learning.sweep.mean_interval`; with a single seed there is no interval and ``ci95`` is null. Each
method also carries the paper's figures (``paper``) for the side-by-side table. The model-based controllers
evaluated on the same episodes follow under
``"model_based": {NAME: {"trials": n, "seen_avg": ..., "unseen_avg": ..., "objects": ...}}``, their intervals
the Wilson intervals over the trials (:func:`learning.sweep.wilson_interval`).

The paper's Table I (success rate, five seeds, 1,000 trials per policy): DeReCo 0.91 seen / 0.80 unseen; MAPPO
w/o PI 0.70 / 0.58; w/o PI + LSTM 0.42 / 0.36; w/o AE 0.82 / 0.68; w/o AE + LSTM 0.55 / 0.40; w PI 0.91 / 0.45.
"""

from __future__ import annotations

from typing import Any

#: (seen, unseen) success of the paper's Table I, by ``train --method`` name
PAPER_TABLE1: dict[str, tuple[float, float]] = {
    "dereco": (0.91, 0.80),
    "mappo_wo_pi": (0.70, 0.58),
    "mappo_wo_pi_lstm": (0.42, 0.36),
    "mappo_wo_ae": (0.82, 0.68),
    "mappo_wo_ae_lstm": (0.55, 0.40),
    "mappo_w_pi": (0.91, 0.45),
}


def _statistic(stat: dict[str, Any]) -> dict[str, Any]:
    half = stat["ci95"]
    interval = None if half is None else [stat["mean"] - half, stat["mean"] + half]
    return {"mean": stat["mean"], "ci95": interval, "seeds": len(stat["seeds"])}


def table1_summary(aggregate: dict[str, Any]) -> dict[str, Any]:
    """``summary.json`` (module doc) from :func:`learning.sweep.aggregate_sweep`'s result."""
    methods: dict[str, Any] = {}
    for method, table in aggregate["success"].items():
        entry: dict[str, Any] = {
            "seeds": max((len(stat["seeds"]) for stat in table.values()), default=0),
            "objects": {name: _statistic(table[name]) for name in aggregate["splits"] if name in table},
        }
        for split in ("seen", "unseen"):
            key = f"{split} avg"
            entry[f"{split}_avg"] = _statistic(table[key]) if key in table else None
        if method in PAPER_TABLE1:
            entry["paper"] = dict(zip(("seen_avg", "unseen_avg"), PAPER_TABLE1[method]))
        methods[method] = entry
    model_based: dict[str, Any] = {}
    for name, stats_of in aggregate.get("model_based", {}).items():
        rates = stats_of["objects"]
        model_based[name] = {
            "trials": min(entry["trials"] for entry in rates.values()),
            "objects": {obj: {"mean": entry["mean"], "ci95": entry["ci95"]} for obj, entry in rates.items()},
        }
        for split in ("seen", "unseen"):
            stat = stats_of["splits"].get(f"{split} avg")
            model_based[name][f"{split}_avg"] = None if stat is None else {"mean": stat["mean"], "ci95": stat["ci95"]}
    return {"methods": methods, "model_based": model_based}


def interval_cell(stat: dict[str, Any] | None) -> str:
    """``mean [lo, hi]`` (or ``mean`` without an interval, ``-`` without a statistic), two decimals."""
    if stat is None:
        return "-"
    if stat["ci95"] is None:
        return f"{stat['mean']:.2f}"
    return f"{stat['mean']:.2f} [{stat['ci95'][0]:.2f}, {stat['ci95'][1]:.2f}]"


def table1_markdown(summary: dict[str, Any]) -> str:
    """Seen and unseen averages per method (mean [95 % interval] over seeds) beside the paper's."""
    lines = ["| method | seeds | seen (measured) | seen (paper) | unseen (measured) | unseen (paper) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for method, entry in summary["methods"].items():
        paper = entry.get("paper", {})
        lines.append(f"| {method} | {entry['seeds']} | {interval_cell(entry['seen_avg'])} | {paper.get('seen_avg', '-')} | "
                     f"{interval_cell(entry['unseen_avg'])} | {paper.get('unseen_avg', '-')} |")
    for name, entry in summary.get("model_based", {}).items():
        lines.append(f"| {name} (model-based, {entry['trials']} trials per object) | - | {interval_cell(entry['seen_avg'])} | - | "
                     f"{interval_cell(entry['unseen_avg'])} | - |")
    if summary.get("model_based"):
        lines += ["", "Learned methods: mean [95 % t interval] over the run seeds. Model-based controllers: one "
                  "evaluation on the same episodes, [Wilson 95 % interval] over its trials."]
    return "\n".join(lines)
