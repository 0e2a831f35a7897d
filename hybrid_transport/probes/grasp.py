r"""Where each controller's hands close on the object, and how often (any controller or trained policy).

Why: on the object-adaptive task an object is held only at some places along it (the cylinder within 0.20 m of
its centre, the board by its handles at 0.35 m, the thick bar across 0.07 m), so success and failure types are
largely decided by where a hand first closes and whether it tries again. This probe measures exactly that for any
controller, learned or model-based, on the evaluation's own episodes, so that a success table can be read
against the mechanism behind it.

Robot ``a``'s hand, written in the object's frame, is ``x = R^T (p_ee - p_obj)`` (``info["hand_in_object_frame"]``
of :class:`~hybrid_transport.task.env.TransportEnv`, the grasp centre between the pads). Per episode and robot the
probe records

* the *closes*: the control steps at which the hand goes from no finger closed to some finger closed (the
  observation's finger bits, :mod:`hybrid_transport.task.observations`), and ``x`` at each; the first close is where
  the controller chose to grasp before anything told it the object, a second close is a regrasp;
* the *hold*: ``x`` at the episode's last step at which both robots' pads squeeze something
  (``info["hand_squeezes"]``, :func:`hybrid_transport.task.rewards.squeezing`, wherever the hands are: the reward's
  grasp, which also asks for the catalog's grasp point, would miss a hold elsewhere), the grip that carried the
  object or the last one before it fell; none if the two never squeezed together;
* the episode's outcome (success or failure type).

Per object it reports the median and quartiles of ``|x_1|`` (the first close's distance along the object's long
axis from its centre) and of the hold's, the share of robot-episodes that never close and that close more than
once, the steps of the first and the last close, and the success rate, beside the catalog's grasp points; the
plot puts each controller's first closes and holds on one axis per object, with the object's ends and its grasp
points marked.

Episodes: the first ``episodes`` of each object's evaluation episodes (the seeds of
:func:`hybrid_transport.evaluation.episodes.evaluate`), so a probe's outcomes are those of the same episodes in a
``compare`` or ``evaluate`` run with the same scenario.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.evaluation.episodes import run_episodes
from hybrid_transport.probes.episodes import (
    EpisodeProbe,
    play_objects,
    quartiles,
)
from hybrid_transport.task.env_api import EnvOutput
from hybrid_transport.task.rewards import OUTCOMES

REPORT_FILE = "grasp_sites.json"
PLOT_FILE = "grasp_sites.png"
#: the observation's finger bits (one per finger) in the 27-D local observation
FINGER_BITS = slice(9, 11)


@dataclass(frozen=True)
class HandRecord:
    """One robot's hand over one episode, in the object's frame (metres)."""

    object_name: str
    episode: int
    robot: int
    closes: tuple[tuple[float, float, float], ...]  #: the hand at each close, in order
    close_steps: tuple[int, ...]  #: the control step of each close, from 0
    hold: tuple[float, float, float] | None  #: the hand at the last step both robots squeezed, or None
    outcome: str


class HandTracker:
    """Builds :class:`HandRecord` s from the outputs of :func:`hybrid_transport.evaluation.episodes.run_episodes`
    (its ``observe``: the reset's output first, then every step's), in the order the episodes end."""

    def __init__(self, object_name: str) -> None:
        self.object_name = object_name
        self.records: list[HandRecord] = []
        self._closed: np.ndarray | None = None  # (N, 2) some finger closed at the previous output

    def __call__(self, out: EnvOutput) -> None:
        now_closed = out.obs[..., FINGER_BITS].any(axis=-1)
        if self._closed is None:  # the reset
            n = len(now_closed)
            self._closes: list[list[list[tuple]]] = [[[], []] for _ in range(n)]
            self._close_steps: list[list[list[int]]] = [[[], []] for _ in range(n)]
            self._holds: list[np.ndarray | None] = [None] * n
            self._step = np.zeros(n, dtype=np.int64)
            self._episode = np.arange(n)
            self._next_episode = n
            self._closed = now_closed
            return
        assert out.done is not None
        hand = out.info["hand_in_object_frame"]  # (N, 2, 3): this step's, also where the step ended an episode
        for k in np.flatnonzero(out.info["hand_squeezes"].all(axis=1)):
            self._holds[k] = hand[k].copy()
        # where the step ended an episode, the observation is the next one's first: no close is read there
        for k, a in zip(*np.nonzero(now_closed & ~self._closed & ~out.done[:, None])):
            self._closes[k][a].append(_point(hand[k, a]))
            self._close_steps[k][a].append(int(self._step[k]))
        for k in np.flatnonzero(out.done):
            outcome = OUTCOMES[int(out.info["outcome"][k])]
            hold = self._holds[k]
            self.records += [HandRecord(self.object_name, int(self._episode[k]), a, tuple(self._closes[k][a]),
                                        tuple(self._close_steps[k][a]), None if hold is None else _point(hold[a]),
                                        outcome) for a in range(2)]
            self._closes[k], self._close_steps[k], self._holds[k] = [[], []], [[], []], None
            self._episode[k], self._next_episode = self._next_episode, self._next_episode + 1
        self._closed = now_closed
        self._step = np.where(out.done, 0, self._step + 1)


def record_hands(scenario: Scenario, make_controller: Callable[[], Any], object_name: str, episodes: int,
                 seed: int, progress: tqdm | None = None) -> list[HandRecord]:
    """Run ``episodes`` episodes of ``object_name`` with a fresh ``make_controller()`` through
    :func:`hybrid_transport.evaluation.episodes.run_episodes` (its environments, seeds and episodes) and record both
    hands (module doc)."""
    tracker = HandTracker(object_name)
    run_episodes(scenario, make_controller, object_name, episodes, seed, progress=progress, observe=tracker)
    return tracker.records[: 2 * episodes]  # the episodes run_episodes keeps: the first to end


def _point(x: np.ndarray) -> tuple[float, float, float]:
    return float(x[0]), float(x[1]), float(x[2])


def summarize_hands(records: list[HandRecord], grasp_points: np.ndarray) -> dict[str, Any]:
    """Per-object figures of one controller's records (module doc); ``grasp_points`` (2, 3) the catalog's."""
    first = [abs(r.closes[0][0]) for r in records if r.closes]
    held = [abs(r.hold[0]) for r in records if r.hold is not None]
    episodes = {r.episode: r.outcome for r in records}
    return {
        "episodes": len(episodes),
        "success_rate": sum(o == "success" for o in episodes.values()) / len(episodes),
        "first_close_abs_x": quartiles(first),
        "hold_abs_x": quartiles(held),
        "never_closed": sum(not r.closes for r in records) / len(records),
        "regrasped": sum(len(r.closes) > 1 for r in records) / len(records),
        "closes_per_hand": float(np.mean([len(r.closes) for r in records])),
        "first_close_step": quartiles([r.close_steps[0] for r in records if r.close_steps]),
        "last_close_step": quartiles([r.close_steps[-1] for r in records if r.close_steps]),
        "catalog_grasp_abs_x": [float(abs(x)) for x in grasp_points[:, 0]],
    }


def object_geometry(spec: Any) -> dict[str, Any]:
    """An object's split, half-length along its long axis and the |x| of its catalog grasp points (metres)."""
    lowest, highest = spec.bounds()
    return {"split": spec.split, "half_length": float(max(-lowest[0], highest[0])),
            "grasp_abs_x": [float(abs(x)) for x in spec.grasp_points[:, 0]]}


def probe_grasp_sites(scenario: Scenario, factories: dict[str, Callable[[], Any]], episodes: int,
                      progress: bool = True) -> dict[str, Any]:
    """Every controller of ``factories`` (label -> constructor) on the first ``episodes`` evaluation episodes of
    each of ``scenario``'s objects: the report (module doc), its raw records under ``records``."""
    played = play_objects(scenario, factories, episodes, record_hands, "grasp-site probe", progress)
    return {"scenario": scenario.name, "episodes_per_object": episodes, "episode_steps": scenario.episode_steps,
            "objects": {name: object_geometry(scenario.catalog[name]) for name in scenario.objects.names},
            "controllers": {label: {name: summarize_hands(records, scenario.catalog[name].grasp_points)
                                    for name, records in per_object.items()} for label, per_object in played.items()},
            "records": {label: [asdict(r) for records in per_object.values() for r in records]
                        for label, per_object in played.items()}}


def plot_grasp_sites(report: dict[str, Any], path: str | Path) -> Path:
    """One panel per object: each controller's first closes (circles) and holds (crosses) as |x| from the
    object's centre, its ends (solid) and the catalog's grasp points (dashed), its success rate on the right."""
    import matplotlib.pyplot as plt

    from hybrid_transport.evaluation.plots import save_figure  # selects the Agg backend

    objects = list(report["objects"])
    labels = list(report["controllers"])
    fig, axes = plt.subplots(len(objects), 1, figsize=(8, 1.1 + 0.35 * len(labels) * len(objects)), squeeze=False,
                             sharex=True)
    for ax, name in zip(axes[:, 0], objects):
        geometry = report["objects"][name]
        ax.axvline(geometry["half_length"], color="0.3", lw=1.5)
        for x in set(geometry["grasp_abs_x"]):
            ax.axvline(x, color="tab:green", ls="--", lw=1)
        for row, label in enumerate(labels):
            records = [r for r in report["records"][label] if r["object_name"] == name]
            first = [abs(r["closes"][0][0]) for r in records if r["closes"]]
            held = [abs(r["hold"][0]) for r in records if r["hold"] is not None]
            jitter = np.linspace(-0.15, 0.15, max(len(first), 1))[: len(first)]
            ax.scatter(first, row + jitter, s=12, facecolors="none", edgecolors="tab:blue")
            ax.scatter(held, row + 0.3 + np.zeros(len(held)), s=14, marker="x", color="tab:red")
            rate = report["controllers"][label][name]["success_rate"]
            ax.text(1.01, row, f"{rate:.2f}", transform=ax.get_yaxis_transform(), va="center", fontsize=7)
        ax.set_yticks(range(len(labels)), labels, fontsize=7)
        ax.set_ylim(-0.5, len(labels) - 0.2)
        ax.set_ylabel(name, rotation=0, ha="right", va="center", fontsize=8, labelpad=40)
    axes[0, 0].set_title("o first close, x hold; solid: the object's end, dashed: catalog grasp point; "
                         "right: success", fontsize=8)
    axes[-1, 0].set_xlabel("|x|: the hand's distance from the object's centre along it (m)")
    axes[-1, 0].set_xlim(0.0, max(g["half_length"] for g in report["objects"].values()) + 0.12)
    return save_figure(fig, path, dpi=120)


def _printed_summary(report: dict[str, Any]) -> dict[str, Any]:
    return {label: {name: {"success": s["success_rate"], "first_close_median": (s["first_close_abs_x"] or {})
                           .get("median"), "regrasped": s["regrasped"]} for name, s in per_object.items()}
            for label, per_object in report["controllers"].items()}


PROBE = EpisodeProbe(report_file=REPORT_FILE, plot_file=PLOT_FILE,
                     compute=probe_grasp_sites, plot=plot_grasp_sites, summarize=_printed_summary)

