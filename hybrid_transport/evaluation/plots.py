"""Plots of evaluation results: success rate per object and failure types, per controller."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

FAILURE_COLOURS = {"grasp_lift": "#d95f02", "drop": "#7570b3", "transport": "#e7298a"}


def plot_results(results: dict, path: str | Path, title: str | None = None) -> Path:
    """Grouped bars of success rate per object (top) and stacked failure-type rates (bottom)."""
    controllers = list(results["controllers"])
    objects = list(next(iter(results["controllers"].values()))["objects"])
    x = np.arange(len(objects))
    width = 0.8 / max(1, len(controllers))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(max(6, 1.3 * len(objects) * max(1, len(controllers)) ** 0.5), 7))
    for i, name in enumerate(controllers):
        per_object = results["controllers"][name]["objects"]
        offset = x - 0.4 + width * (i + 0.5)
        top.bar(offset, [per_object[o]["success_rate"] for o in objects], width, label=name)
        base = np.zeros(len(objects))
        for failure, colour in FAILURE_COLOURS.items():
            values = np.array([per_object[o]["failures"][failure] for o in objects])
            bottom.bar(offset, values, width, bottom=base, color=colour, edgecolor="white",
                       label=failure if i == 0 else None)
            base += values
    top.set_ylabel("success rate")
    top.set_ylim(0, 1.3)
    top.set_yticks(np.linspace(0, 1, 6))
    top.legend(fontsize=8, ncol=min(4, len(controllers)), loc="upper center")
    bottom.set_ylabel("failure rate (stacked by type)")
    bottom.set_ylim(0, 1.3)
    bottom.set_yticks(np.linspace(0, 1, 6))
    bottom.legend(fontsize=8, ncol=3, loc="upper center")
    for axis in (top, bottom):
        axis.set_xticks(x, objects, rotation=20)
        axis.grid(axis="y", alpha=0.3)
    trials = next(iter(next(iter(results["controllers"].values()))["objects"].values()))["trials"]
    fig.suptitle(title or f"{results.get('scenario', '')}: {trials} trials per object")
    return save_figure(fig, path)


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 110) -> Path:
    """Lay ``fig`` out, write it to ``path`` (its folder created) and close it; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
