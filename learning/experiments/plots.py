"""Figures of the paper's experiments from training logs and evaluation results (matplotlib Agg, PNG).

- :func:`plot_learning_curves`: per method, the mean over seeds of a logged quantity (the tracking reward by
  default) against environment steps, with a band of +- one standard deviation over seeds. Each seed's curve is
  first smoothed by a trailing moving average of ``smooth`` iterations, then interpolated onto a common grid
  spanning the steps that every seed reached. For DeReCo the stage-3 curve is the method's curve (as in the
  paper's figure, its stage 1 having MAPPO w PI's networks); the stage-1 (teacher) curve is drawn beside it when
  present; with delayed privilege its episodes are not all MAPPO w PI's, so it is labelled as the teacher.
- :func:`plot_success_table` / :func:`success_table_markdown`: per-object success rates and split averages per
  controller (the paper's Table), from ``evaluate --json`` outputs, seen and unseen files merged.
- :func:`plot_success_heatmap`: rows of methods or controllers against objects and split averages, each cell
  coloured by its mean success over seeds and annotated with the mean and, for more than one seed, the range
  of the seeds' values (Table I at a glance).
- :func:`plot_failure_bars`: per controller, the rate of each failure type (grasp-and-lift, post-lift drop,
  transport) per object of a split (the paper's failure analysis on unseen objects).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hybrid_transport.evaluation.plots import save_figure  # noqa: E402
from hybrid_transport.task.rewards import OUTCOMES  # noqa: E402
from learning.dereco.methods import METHODS  # noqa: E402
from learning.runs.checkpoints import RUN_SETTINGS  # noqa: E402
from learning.runs.training_log import column, read_log  # noqa: E402

FAILURE_LABELS = {"grasp_lift": "grasp-and-lift", "drop": "post-lift drop", "transport": "transport"}
Curve = tuple[np.ndarray, np.ndarray]


def _logs_of_run(run_dir: Path) -> list[tuple[str, Path]]:
    """(label, log file) pairs of one run folder."""
    settings_file = run_dir / RUN_SETTINGS
    if not settings_file.is_file():
        raise ValueError(f"{run_dir} is not a run folder (no {RUN_SETTINGS})")
    method = json.loads(settings_file.read_text())["method"]
    if method not in METHODS:
        raise ValueError(f"{run_dir}: unknown method {method!r}")
    label = METHODS[method].label
    if METHODS[method].staged:
        return [(label, run_dir / "stage3_log.csv"), (f"{label} stage 1 (teacher)", run_dir / "stage1_log.csv")]
    return [(label, run_dir / "mappo_log.csv")]


def run_curves(run_dirs: list[Path], *, x: str = "env_steps", y: str = "tracking_reward") -> dict[str, list[Curve]]:
    """Per label, one (x, y) curve per run folder that has logged at least one iteration of it."""
    curves: dict[str, list[Curve]] = {}
    for run_dir in run_dirs:
        for label, log in _logs_of_run(run_dir):
            rows = read_log(log) if log.is_file() else []
            if rows:
                curves.setdefault(label, []).append((column(rows, x), column(rows, y)))
    if not curves:
        raise ValueError(f"no training log rows in {', '.join(map(str, run_dirs))}")
    return curves


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean: at i, the mean of the finite values among entries i - window + 1 .. i (NaN if none)."""
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    finite = np.isfinite(values)
    sums = np.cumsum(np.where(finite, values, 0.0))
    counts = np.cumsum(finite)
    shifted_sums = np.concatenate([np.zeros(window), sums[:-window]])[: len(values)]
    shifted_counts = np.concatenate([np.zeros(window), counts[:-window]])[: len(values)]
    total = counts - shifted_counts
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, (sums - shifted_sums) / np.maximum(total, 1), np.nan)


def mean_and_spread(curves: list[Curve], smooth: int, points: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(grid, mean, std) over the seeds' smoothed curves on the x range every seed covers."""
    smoothed = []
    for x, y in curves:
        ys = moving_average(y, smooth)
        keep = np.isfinite(ys) & np.isfinite(x)
        if keep.any():
            smoothed.append((x[keep], ys[keep]))
    if not smoothed:
        raise ValueError("curves hold no finite values")
    low = max(x[0] for x, _ in smoothed)
    high = min(x[-1] for x, _ in smoothed)
    grid = np.linspace(low, high, points) if high > low else np.array([low])
    values = np.stack([np.interp(grid, x, y) for x, y in smoothed])
    return grid, values.mean(axis=0), values.std(axis=0)


def plot_learning_curves(curves: dict[str, list[Curve]], path: str | Path, *, x_label: str = "env_steps",
                         y_label: str = "tracking reward", smooth: int = 10) -> Path:
    """Mean +- std over seeds per label (see the module doc)."""
    fig, axis = plt.subplots(figsize=(7, 4.5))
    for label, seeds in curves.items():
        grid, mean, std = mean_and_spread(seeds, smooth)
        (line,) = axis.plot(grid, mean, label=f"{label} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})")
        axis.fill_between(grid, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    axis.set_xlabel(x_label.replace("_", " "))
    axis.set_ylabel(y_label)
    axis.grid(alpha=0.3)
    axis.legend(fontsize=8)
    axis.set_title(f"{y_label}: mean and std over seeds, {smooth}-iteration moving average")
    return save_figure(fig, path)


def load_results(paths: list[Path]) -> dict:
    """Merge evaluation JSON files ({"scenario", "controllers": {name: {"objects": ...}}}) per controller name."""
    controllers: dict[str, dict] = {}
    for path in paths:
        document = json.loads(Path(path).read_text())
        if "controllers" not in document:
            raise ValueError(f"{path} is not an evaluation result (no 'controllers')")
        for name, result in document["controllers"].items():
            controllers.setdefault(name, {"objects": {}})["objects"].update(result["objects"])
    for result in controllers.values():
        for split in ("seen", "unseen"):
            rates = [o["success_rate"] for o in result["objects"].values() if o.get("split") == split]
            result[f"{split}_avg"] = float(np.mean(rates)) if rates else None
    return {"controllers": controllers}


def _table(results: dict) -> tuple[list[str], list[str], list[list[str]]]:
    objects: list[str] = []
    for result in results["controllers"].values():
        objects += [o for o in result["objects"] if o not in objects]
    splits = {o: r["objects"][o].get("split") for r in results["controllers"].values() for o in r["objects"]}
    objects = sorted(objects, key=lambda o: splits[o] != "seen")  # stable: seen first, each in its order
    columns = objects + [f"{s} avg" for s in ("seen", "unseen") if any(v == s for v in splits.values())]
    cells = []
    for result in results["controllers"].values():
        row = [f"{result['objects'][o]['success_rate']:.2f}" if o in result["objects"] else "-" for o in objects]
        row += [f"{result[f'{s}_avg']:.2f}" if result.get(f"{s}_avg") is not None else "-"
                for s in ("seen", "unseen") if f"{s} avg" in columns]
        cells.append(row)
    return list(results["controllers"]), columns, cells


def success_table_markdown(results: dict) -> str:
    """The success table as Markdown (rows: controllers; columns: objects, then split averages)."""
    rows, columns, cells = _table(results)
    lines = ["| method | " + " | ".join(columns) + " |", "|" + " --- |" * (len(columns) + 1)]
    lines += [f"| {name} | " + " | ".join(row) + " |" for name, row in zip(rows, cells)]
    return "\n".join(lines)


def plot_success_table(results: dict, path: str | Path) -> Path:
    """The success table rendered as a figure."""
    rows, columns, cells = _table(results)
    fig, axis = plt.subplots(figsize=(1.0 + 0.9 * len(columns) + 1.5, 0.6 + 0.4 * len(rows)))
    axis.axis("off")
    table = axis.table(cellText=cells, rowLabels=rows, colLabels=[c.replace("_", " ") for c in columns],
                       loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.scale(1.0, 1.3)
    axis.set_title("success rate per object")
    return save_figure(fig, path)


def plot_failure_bars(results: dict, path: str | Path, split: str = "unseen") -> Path:
    """Per controller, grouped bars of the failure-type rates per object of ``split`` (all objects if none)."""
    names = list(results["controllers"])
    if not names:
        raise ValueError("no controllers in the results")
    fig, axes = plt.subplots(1, len(names), figsize=(3.6 * len(names), 3.4), sharey=True, squeeze=False)
    for axis, name in zip(axes[0], names):
        per_object = results["controllers"][name]["objects"]
        objects = [o for o, v in per_object.items() if v.get("split") == split] or list(per_object)
        x = np.arange(len(objects))
        width = 0.8 / len(FAILURE_LABELS)
        for i, failure in enumerate(OUTCOMES[1:]):
            axis.bar(x - 0.4 + width * (i + 0.5), [per_object[o]["failures"][failure] for o in objects], width,
                     label=FAILURE_LABELS[failure])
        axis.set_xticks(x, [o.replace("_", " ") for o in objects], rotation=35, fontsize=8)
        axis.set_title(name, fontsize=9)
        axis.grid(axis="y", alpha=0.3)
        axis.set_ylim(0, 1.0)
    axes[0][0].set_ylabel("failure rate")
    axes[0][0].legend(fontsize=7)
    return save_figure(fig, path)


def success_matrix(rows: dict[str, dict[str, list[float]]], columns: list[str]) -> np.ndarray:
    """``rows[label][column]`` (one value per seed) as a (rows x columns) array of means; NaN where absent."""
    matrix = np.full((len(rows), len(columns)), np.nan)
    for i, values_of in enumerate(rows.values()):
        for j, name in enumerate(columns):
            if values_of.get(name):
                matrix[i, j] = float(np.mean(values_of[name]))
    return matrix


def plot_success_heatmap(rows: dict[str, dict[str, list[float]]], columns: list[str], path: str | Path,
                         title: str = "success rate: mean over seeds (range of seeds below)") -> Path:
    """Success per row (method or controller) and column (object or split average), coloured 0 (red) to 1
    (green); a cell shows the mean of its values and, when there are several, their min to max."""
    if not rows or not columns:
        raise ValueError("a success heatmap needs at least one row and one column")
    matrix = success_matrix(rows, columns)
    fig, axis = plt.subplots(figsize=(1.6 + 0.85 * len(columns), 0.9 + 0.5 * len(rows)))
    axis.imshow(np.ma.masked_invalid(matrix), cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for i, values_of in enumerate(rows.values()):
        for j, name in enumerate(columns):
            values = values_of.get(name) or []
            if not values:
                axis.text(j, i, "-", ha="center", va="center", fontsize=8)
                continue
            text = f"{np.mean(values):.2f}"
            if len(values) > 1:
                text += f"\n{min(values):.2f}-{max(values):.2f}"
            axis.text(j, i, text, ha="center", va="center", fontsize=7 if len(values) > 1 else 8)
    axis.set_xticks(np.arange(len(columns)), [c.replace("_", " ") for c in columns], rotation=35, ha="right",
                    fontsize=8)
    axis.set_yticks(np.arange(len(rows)), list(rows), fontsize=8)
    axis.set_title(title, fontsize=9)
    return save_figure(fig, path)
