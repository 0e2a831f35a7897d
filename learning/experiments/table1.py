"""The paper's Table I from a sweep's aggregate: ``summary.json`` and ``table1.md`` beside the paper's numbers.

``summary.json`` is shaped for readers who want one number per method and object::

    {"methods": {METHOD: {"seeds": N,
                          "seen_avg": {"mean": x, "ci95": [lo, hi]}, "unseen_avg": {...},
                          "objects": {OBJECT: {"mean": x, "ci95": [lo, hi]}}}}}

METHOD is a ``train --method`` name. Each statistic is over the run seeds (one value per seed: that run's
success rate over its evaluation trials), with the 95 % t interval ``mean -/+ t_{0.975, n-1} s / sqrt(n)``
of :func:`learning.experiments.statistics.mean_interval`, clipped to the range the statistic can take (a success rate's
to [0, 1]: at two seeds t_{0.975, 1} = 12.7 and the raw interval often reaches past 0 or 1; ``t_half_width`` keeps
the unclipped half-width); with a single seed there is no interval and ``ci95`` is null;
``per_seed`` maps each seed to its value, so a reader can see the spread that a wide two- or three-seed t
interval summarises, ``std`` is the spread's standard deviation, and ``per_seed_ci95`` each run's Wilson
interval over its own trials, ``trial_half_width`` their mean half-width: the noise of one run's figure, which
``table1.md`` sets beside the spread over seeds. Each
method also carries the paper's figures (``paper``) for the side-by-side table. The model-based controllers
evaluated on the same episodes follow under
``"model_based": {NAME: {"trials": n, "seen_avg": ..., "unseen_avg": ..., "objects": ...}}``, their intervals
the Wilson intervals over the trials (:func:`learning.experiments.statistics.wilson_interval`).

Each method with finished runs also carries ``diagnostics``: what its training recorded on the held-out
episodes (150 here, 50 per seen object, fixed seeds), mean [95 % t interval] over seeds, read from the run
folders by :func:`run_diagnostics`. For every method, ``held_out_success`` of the iterate it kept. For DeReCo
also the pipeline (``stage2_report.json``): ``teacher_true_p`` and ``teacher_mean_p`` (the stage-1 teacher given
the true privileged information p and the stage-2 data's mean p; their difference ``privileged_worth`` is what
knowing the object is worth to it; ``teacher_contact_p``, given the prior until a hand probes the object and
the true p after, is the most its student could know, recorded by runs since that evaluation exists), the encoder's MSE
on its student's rollouts as a fraction of the trivial predictor g(o_t, mean p) over whole episodes
(``encoder_loss_ratio``) and over their first 40 control steps (``encoder_early_loss_ratio``), and the student's success
before stage 3 (``student_before_stage3``). Where a run folder holds ``object_probe.json`` (the sweep writes it; by hand
``hybrid-transport probe-object scenarios/eval_seen.toml --checkpoint RUN --out RUN``), any method also gets
what a linear probe reads of the object from its actor's features (:mod:`learning.diagnostics.object`, probe MSE
over trivial MSE, 1 = nothing): ``probe_identity_early`` (first 40 control steps), ``probe_identity_late``,
``probe_mass_late``, ``probe_friction_late``.

The paper's Table I (success rate, five seeds, 1,000 trials per policy): DeReCo 0.91 seen / 0.80 unseen; MAPPO
w/o PI 0.70 / 0.58; w/o PI + LSTM 0.42 / 0.36; w/o AE 0.82 / 0.68; w/o AE + LSTM 0.55 / 0.40; w PI 0.91 / 0.45.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from learning.experiments.statistics import interval_cell, mean_interval

#: (seen, unseen) success of the paper's Table I, by ``train --method`` name
PAPER_TABLE1: dict[str, tuple[float, float]] = {
    "dereco": (0.91, 0.80),
    "mappo_wo_pi": (0.70, 0.58),
    "mappo_wo_pi_lstm": (0.42, 0.36),
    "mappo_wo_ae": (0.82, 0.68),
    "mappo_wo_ae_lstm": (0.55, 0.40),
    "mappo_w_pi": (0.91, 0.45),
}


#: the range a success rate can take, to which its interval is clipped
RATE_RANGE = (0.0, 1.0)


def _statistic(stat: dict[str, Any], value_range: tuple[float, float] = RATE_RANGE) -> dict[str, Any]:
    """``{"mean", "ci95": [lo, hi] | None, "t_half_width", "seeds": n}``, plus ``"per_seed": {seed: value}``
    where the statistic names its seeds.

    ``ci95`` is ``[max(a, mean - h), min(b, mean + h)]`` for the t half-width h and ``value_range`` (a, b): the
    true value lies in (a, b), so clipping keeps the interval's coverage and only drops values it cannot take.
    """
    half = stat["ci95"]
    low, high = value_range
    interval = None if half is None else [max(low, stat["mean"] - half), min(high, stat["mean"] + half)]
    out = {"mean": stat["mean"], "ci95": interval, "t_half_width": half, "seeds": len(stat["seeds"])}
    if "std" in stat:
        out["std"] = stat["std"]
    if "per_seed" in stat:
        out["per_seed"] = {str(seed): value for seed, value in stat["per_seed"].items()}
    if "per_seed_trials" in stat:
        out["per_seed_ci95"] = {str(seed): rate["ci95"] for seed, rate in stat["per_seed_trials"].items()}
        out["trial_half_width"] = float(sum((hi - lo) / 2 for lo, hi in out["per_seed_ci95"].values())
                                        / len(out["per_seed_ci95"]))
    return out


def noise_markdown(summary: dict[str, Any]) -> list[str]:
    """The table of one run's trial noise (``trial_half_width``: the Wilson 95 % half-width of a run's split
    success over its trials, mean over the runs) beside the spread over the seeds (``std``); empty where no
    statistic has both."""
    rows = []
    for method, entry in summary["methods"].items():
        cells = []
        for split in ("seen_avg", "unseen_avg"):
            stat = entry.get(split) or {}
            noise, spread = stat.get("trial_half_width"), stat.get("std")
            cells += [f"{noise:.3f}" if noise is not None else "-", f"{spread:.3f}" if spread is not None else "-"]
        if any(cell != "-" for cell in cells[1::2]):
            rows.append(f"| {method} | " + " | ".join(cells) + " |")
    if not rows:
        return []
    return ["", "One run's trial noise against the spread over seeds: the Wilson 95 % half-width of a run's "
            "success over its trials (mean over the runs) and the standard deviation of success over the seeds. "
            "Where the spread is several times the noise, more seeds, not more trials, narrow the table.", "",
            "| method | seen: trial half-width | seen: seed std | unseen: trial half-width | unseen: seed std |",
            "| --- | --- | --- | --- | --- |", *rows]


#: diagnostic -> path of keys inside a DeReCo run's ``stage2_report.json``
STAGE2_DIAGNOSTICS: dict[str, tuple[str, ...]] = {
    "teacher_true_p": ("pipeline", "teacher", "success"),
    "teacher_mean_p": ("pipeline", "teacher_mean_priv", "success"),
    "teacher_contact_p": ("pipeline", "teacher_contact_priv", "success"),
    "encoder_loss_ratio": ("student_rollouts", "loss_ratio_to_trivial"),
    "encoder_early_loss_ratio": ("student_rollouts", "early_loss_ratio_to_trivial"),
    "student_before_stage3": ("pipeline", "encoder_before_finetuning", "success"),
}

#: diagnostic -> (window, target group) of an ``object_probe.json``
PROBE_DIAGNOSTICS: dict[str, tuple[str, str]] = {
    "probe_identity_early": ("early", "identity"),
    "probe_identity_late": ("late", "identity"),
    "probe_mass_late": ("late", "mass"),
    "probe_friction_late": ("late", "friction"),
}


#: the range of each diagnostic that is not a success rate (success rates take :data:`RATE_RANGE`)
DIAGNOSTIC_RANGES: dict[str, tuple[float, float]] = {
    "privileged_worth": (-1.0, 1.0),  # a difference of two success rates
    "encoder_loss_ratio": (0.0, math.inf),  # MSE ratios
    "encoder_early_loss_ratio": (0.0, math.inf),
    **{key: (0.0, math.inf) for key in PROBE_DIAGNOSTICS},
}


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text()) if path.is_file() else None


def run_diagnostics(run_dir: str | Path) -> dict[str, float]:
    """One run's training diagnostics (module doc) that its folder holds; absent files give absent keys."""
    from learning.dereco.stages import STAGE2_REPORT
    from learning.diagnostics.object import PROBE_FILE
    from learning.runs.checkpoints import selection_name

    run_dir = Path(run_dir)
    found: dict[str, float] = {}
    for stage in ("stage3", "mappo"):  # the last trained stage's selection: the iterate the run kept
        selection = _read_json(run_dir / selection_name(stage))
        if selection is not None:
            found["held_out_success"] = float(selection[selection["kept"]]["final"]["success"])
            break
    report = _read_json(run_dir / STAGE2_REPORT)
    for key, path in STAGE2_DIAGNOSTICS.items():
        value = report
        for part in path:
            value = value.get(part) if isinstance(value, dict) else None
        if value is not None:
            found[key] = float(value)
    if "teacher_true_p" in found and "teacher_mean_p" in found:
        found["privileged_worth"] = found["teacher_true_p"] - found["teacher_mean_p"]
    probe = _read_json(run_dir / PROBE_FILE)
    if probe is not None:
        ratios = probe["loss_ratio_to_trivial"]
        for key, (window, group) in PROBE_DIAGNOSTICS.items():
            if ratios[window].get(group) is not None:
                found[key] = float(ratios[window][group])
    return found


def method_diagnostics(runs: Sequence[tuple[str, str | Path]]) -> dict[str, dict[str, Any]]:
    """``{method: {diagnostic: {"mean", "ci95": [lo, hi] | None, "seeds"}}}`` over ``(method, run_dir)`` pairs."""
    values: dict[str, dict[str, list[float]]] = {}
    for method, run_dir in runs:
        for key, value in run_diagnostics(run_dir).items():
            values.setdefault(method, {}).setdefault(key, []).append(value)
    return {method: {key: _statistic(mean_interval(v) | {"seeds": v}, DIAGNOSTIC_RANGES.get(key, RATE_RANGE))
                     for key, v in table.items()}
            for method, table in values.items()}


def table1_summary(aggregate: dict[str, Any], diagnostics: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """``summary.json`` (module doc) from :func:`learning.experiments.sweep.aggregate_sweep`'s result and, if given,
    :func:`method_diagnostics`."""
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
        if diagnostics and method in diagnostics:
            entry["diagnostics"] = diagnostics[method]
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


def per_seed_cell(seen: dict[str, Any] | None, unseen: dict[str, Any] | None) -> str:
    """``seed k: seen / unseen`` for every seed either statistic names (``-`` where one lacks it), two decimals."""
    seen_of = (seen or {}).get("per_seed", {})
    unseen_of = (unseen or {}).get("per_seed", {})
    seeds = sorted(set(seen_of) | set(unseen_of), key=int)
    if not seeds:
        return "-"

    def value(table: dict[str, float], seed: str) -> str:
        return f"{table[seed]:.2f}" if seed in table else "-"

    return "; ".join(f"seed {seed}: {value(seen_of, seed)} / {value(unseen_of, seed)}" for seed in seeds)


def table1_markdown(summary: dict[str, Any]) -> str:
    """Seen and unseen averages per method (mean [95 % interval] over seeds) beside the paper's."""
    lines = ["| method | seeds | seen (measured) | seen (paper) | unseen (measured) | unseen (paper) "
             "| seen / unseen per seed |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for method, entry in summary["methods"].items():
        paper = entry.get("paper", {})
        lines.append(f"| {method} | {entry['seeds']} | {interval_cell(entry['seen_avg'])} | "
                     f"{paper.get('seen_avg', '-')} | "
                     f"{interval_cell(entry['unseen_avg'])} | {paper.get('unseen_avg', '-')} | "
                     f"{per_seed_cell(entry['seen_avg'], entry['unseen_avg'])} |")
    for name, entry in summary.get("model_based", {}).items():
        lines.append(f"| {name} (model-based, {entry['trials']} trials per object) | - | "
                     f"{interval_cell(entry['seen_avg'])} | - | "
                     f"{interval_cell(entry['unseen_avg'])} | - | - |")
    if summary.get("model_based"):
        lines += ["", "Learned methods: mean [95 % t interval, clipped to [0, 1]] over the run seeds. "
                  "Model-based controllers: one "
                  "evaluation on the same episodes, [Wilson 95 % interval] over its trials."]
    lines += noise_markdown(summary)
    diagnosed = {m: e["diagnostics"] for m, e in summary["methods"].items() if e.get("diagnostics")}
    if diagnosed:
        columns = list(dict.fromkeys(key for table in diagnosed.values() for key in table))
        lines += ["", "What training recorded on its held-out episodes (mean [95 % t interval, clipped to the "
                  "values each can take] over seeds; "
                  "`learning.experiments.table1` defines each column):", "",
                  "| method | " + " | ".join(columns) + " |", "|" + " --- |" * (len(columns) + 1)]
        for method, table in diagnosed.items():
            lines.append(f"| {method} | " + " | ".join(interval_cell(table.get(c)) for c in columns) + " |")
    return "\n".join(lines)
