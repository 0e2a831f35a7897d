"""Plots of evaluation results: success rate and failure types per object, for every run of a results document."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: one colour per outcome, the same in both panels: success above, the failure types below (ColorBrewer Dark2)
SUCCESS_COLOUR = "#1b9e77"
FAILURE_COLOURS = {"grasp_lift": "#d95f02", "drop": "#7570b3", "transport": "#e7298a"}
#: the hatch of a run with the safety filter off, in both panels
FILTER_OFF_HATCH = "///"
#: bar width, and the gaps between two controllers and between two objects, in bar widths
BAR, CONTROLLER_GAP, OBJECT_GAP = 1.0, 0.4, 1.6


def bar_positions(keys: list[str], objects: list[str]) -> tuple[dict[tuple[str, str], float], dict[str, float]]:
    """``({(object, run key): x}, {object: x of its group's centre})``: the runs of each object side by side in
    document order, a controller's filter-on and filter-off runs adjacent (the runs of one name, the key without
    :data:`~hybrid_transport.evaluation.results_document.FILTER_OFF_KEY`), a gap between controllers and a wider
    one between objects."""
    from hybrid_transport.evaluation.results_document import FILTER_OFF_KEY

    names = list(dict.fromkeys(key.removesuffix(FILTER_OFF_KEY) for key in keys))
    order = sorted(keys, key=lambda key: (names.index(key.removesuffix(FILTER_OFF_KEY)), key.endswith(FILTER_OFF_KEY)))
    positions, centres, x = {}, {}, 0.0
    for obj in objects:
        first = x
        for k, key in enumerate(order):
            if k and order[k - 1].removesuffix(FILTER_OFF_KEY) != key.removesuffix(FILTER_OFF_KEY):
                x += CONTROLLER_GAP
            positions[obj, key] = x
            x += BAR
        centres[obj] = (first + x - BAR) / 2
        x += OBJECT_GAP
    return positions, centres


def plot_results(results: dict, path: str | Path, title: str | None = None) -> Path:
    """Write :func:`results_figure` of ``results`` to ``path``; returns the path."""
    return save_figure(results_figure(results, title), path)


def results_figure(results: dict, title: str | None = None) -> plt.Figure:
    """Success rate (top) and failure rates stacked by type (bottom) of every run on every object.

    ``results`` is a results document (:mod:`hybrid_transport.evaluation.results_document`). Both panels share the
    layout of :func:`bar_positions`: per object a group of bars, one per run, each labelled with its run's label
    below it, a controller's two safety-filter runs side by side, the filter-off one hatched. A colour is an outcome
    in both panels (:data:`SUCCESS_COLOUR`, :data:`FAILURE_COLOURS`). A bar of height 0 is drawn as a hairline with
    a "0" above it, so that a rate of zero does not read as a run missing."""
    from matplotlib.patches import Patch

    runs = results["controllers"]
    objects = list(next(iter(runs.values()))["objects"])
    positions, centres = bar_positions(list(runs), objects)
    xs = [positions[obj, key] for obj in objects for key in runs]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(max(7.0, 0.3 * len(xs) + 2.0), 9.5))
    for key, run in runs.items():
        hatch = None if run["safety_filter"] else FILTER_OFF_HATCH
        x = np.array([positions[obj, key] for obj in objects])
        rates = np.array([run["objects"][obj]["success_rate"] for obj in objects])
        top.bar(x, rates, BAR * 0.9, color=SUCCESS_COLOUR, hatch=hatch, edgecolor="white", linewidth=0)
        _mark_zeros(top, x, rates)
        base = np.zeros(len(objects))
        for failure, colour in FAILURE_COLOURS.items():
            values = np.array([run["objects"][obj]["failures"][failure] for obj in objects])
            bottom.bar(x, values, BAR * 0.9, bottom=base, color=colour, hatch=hatch, edgecolor="white", linewidth=0)
            base += values
        _mark_zeros(bottom, x, base)
    off = Patch(facecolor="#bbbbbb", hatch=FILTER_OFF_HATCH, edgecolor="white", label="safety filter off")
    top.legend(handles=[Patch(color=SUCCESS_COLOUR, label="success"), off], fontsize=8, ncol=2, loc="upper right")
    bottom.legend(handles=[*(Patch(color=c, label=f) for f, c in FAILURE_COLOURS.items()), off], fontsize=8, ncol=4,
                  loc="upper right")
    labels = [runs[key]["label"] for obj in objects for key in runs]
    for axis, ylabel in ((top, "success rate"), (bottom, "failure rate (stacked by type)")):
        axis.set_ylabel(ylabel)
        axis.set_ylim(0, 1.3)
        axis.set_yticks(np.linspace(0, 1, 6))
        axis.set_xticks(xs, labels, rotation=90, fontsize=7)
        axis.set_xlim(min(xs) - BAR, max(xs) + BAR)
        axis.grid(axis="y", alpha=0.3)
        for obj, centre in centres.items():
            axis.text(centre, 1.08, obj, ha="center", va="bottom", fontsize=9, fontweight="bold")
        for left, right in zip(objects, objects[1:]):
            axis.axvline((max(positions[left, k] for k in runs) + min(positions[right, k] for k in runs)) / 2,
                         color="#999999", linewidth=0.6)
    trials = next(iter(next(iter(runs.values()))["objects"].values()))["trials"]
    fig.suptitle(title or f"{results.get('scenario', '')}: {trials} trials per object")
    return fig


def _mark_zeros(axis: plt.Axes, x: np.ndarray, heights: np.ndarray) -> None:
    """A black hairline at 0 and a "0" above it at each bar of height 0 (to the printed two decimals)."""
    for position in x[np.round(heights, 2) == 0]:
        axis.plot([position - 0.4 * BAR, position + 0.4 * BAR], [0, 0], color="black", linewidth=1.2,
                  solid_capstyle="butt")
        axis.text(position, 0.015, "0", ha="center", va="bottom", fontsize=7)


def save_figure(fig: plt.Figure, path: str | Path, dpi: int = 110) -> Path:
    """Lay ``fig`` out, write it to ``path`` (its folder created) and close it; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
