r"""How much the safety filter rewrites each controller's commands, and which of its limits does it.

Why: a controller that was trained with the safety filter in the loop may lean on it, sending references the
robot cannot follow and letting the filter turn them into feasible motion. Such a controller works only with the
filter, and its commands say little about how it will move on a robot whose filter differs. This probe measures
that reliance for any controller, learned or model-based, on the evaluation's own episodes (the seeds of
:func:`hybrid_transport.evaluation.episodes.evaluate`, so the outcomes are those of an ``evaluate`` or ``compare`` run).

Per control step and robot, the filter maps the reference :math:`u^{ref}` (the controller's command after the
command filters, ``info["filter_reference"]``) to the applied command :math:`u` (``info["applied_command"]``),
five components: base :math:`v_x, v_y` (m/s, base frame), arm lift (m/s), arm flex and wrist flex (rad/s).
With :math:`u^{prev}` the previous applied command (zero at an episode's start) and :math:`a_k` the filter's
acceleration limit of component :math:`k` over one control period :math:`\Delta t`, the probe counts

* *changed*: :math:`|u_k - u^{ref}_k| > \epsilon`, and a robot-step changed when any component is;
* *at the acceleration limit*: a changed component with :math:`\big|\,|u_k - u^{prev}_k| - a_k \Delta t\,\big|
  \le \epsilon`, the filter's acceleration window being what bound it (the rest were bound by a velocity or
  position limit, the table or the base's speed polygon, or moved to keep the end effector's twist when
  another component was cut);
* the *relative change* :math:`\sum_t |u_k - u^{ref}_k| \,/\, \sum_t |u^{ref}_k|` over the episode's valid
  robot-steps: the part of the command the filter rewrote (0 when it passes everything, 1 when the change is as
  large as the command);
* the fallback rungs the filter used (:class:`~hybrid_transport.kinematics.safety_filter.FilterStatus`).

:math:`\epsilon = 10^{-6}` (m/s or rad/s). Robot-steps whose reference was invalid (NaN: a refused action) are
left out of the shares and counted under ``invalid``. The report gives these per object and pooled over the
objects, with the success rate of the same episodes; the plot shows the pooled shares and relative changes per
component, one bar per controller.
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
from hybrid_transport.kinematics.safety_filter import COMMAND_DIM, FilterStatus
from hybrid_transport.probes.episodes import EpisodeProbe, play_objects
from hybrid_transport.task.env import NUM_AGENTS
from hybrid_transport.task.env_api import EnvOutput
from hybrid_transport.task.rewards import OUTCOMES

REPORT_FILE = "filter_usage.json"
PLOT_FILE = "filter_usage.png"
#: the command's components, in the filter's order
COMPONENTS = ("base_vx", "base_vy", "arm_lift", "arm_flex", "wrist_flex")
#: a component counts as changed, or at its acceleration limit, beyond this (m/s or rad/s)
EPSILON = 1e-6


@dataclass(frozen=True)
class EpisodeFilterRecord:
    """One episode's counts over both robots (module doc); per-component tuples in :data:`COMPONENTS` order."""

    object_name: str
    episode: int
    outcome: str
    robot_steps: int  #: valid robot-steps (finite reference)
    changed_steps: int  #: of those, the robot-steps with any component changed
    changed: tuple[int, ...]  #: per component, robot-steps changed
    at_acceleration_limit: tuple[int, ...]  #: per component, changed robot-steps at the acceleration limit
    abs_change: tuple[float, ...]  #: per component, the sum of |u - u_ref|
    abs_reference: tuple[float, ...]  #: per component, the sum of |u_ref|
    rungs: dict[str, int]  #: robot-steps per FilterStatus name


class FilterTracker:
    """Builds :class:`EpisodeFilterRecord` s from the outputs of
    :func:`hybrid_transport.evaluation.episodes.run_episodes` (its ``observe``: the reset's output first, then every
    step's), in the order the episodes end.
    ``acceleration_step`` (5,): :math:`a_k \\Delta t`, the most a component may change in one control step."""

    def __init__(self, object_name: str, acceleration_step: np.ndarray) -> None:
        if np.shape(acceleration_step) != (COMMAND_DIM,):
            raise ValueError(f"acceleration_step needs {COMMAND_DIM} entries, got shape {np.shape(acceleration_step)}")
        self.object_name = object_name
        self.acceleration_step = np.asarray(acceleration_step, dtype=float)
        self.records: list[EpisodeFilterRecord] = []
        self._previous: np.ndarray | None = None  # (N, 2, 5) the command the next filter call starts from

    def _clear(self, k: int) -> None:
        self._robot_steps[k] = self._changed_steps[k] = 0
        self._changed[k] = self._at_limit[k] = 0
        self._abs_change[k] = self._abs_reference[k] = 0.0
        self._rungs[k] = 0

    def __call__(self, out: EnvOutput) -> None:
        n = len(out.obs)
        if self._previous is None:  # the reset
            self._previous = np.zeros((n, NUM_AGENTS, COMMAND_DIM))
            self._robot_steps = np.zeros(n, dtype=np.int64)
            self._changed_steps = np.zeros(n, dtype=np.int64)
            self._changed = np.zeros((n, COMMAND_DIM), dtype=np.int64)
            self._at_limit = np.zeros((n, COMMAND_DIM), dtype=np.int64)
            self._abs_change = np.zeros((n, COMMAND_DIM))
            self._abs_reference = np.zeros((n, COMMAND_DIM))
            self._rungs = np.zeros((n, len(FilterStatus)), dtype=np.int64)
            self._episode = np.arange(n)
            self._next_episode = n
            return
        assert out.done is not None
        reference, applied = out.info["filter_reference"], out.info["applied_command"]
        valid = np.isfinite(reference).all(axis=-1)  # (N, 2)
        difference = np.where(valid[..., None], np.abs(applied - np.nan_to_num(reference)), 0.0)
        changed = difference > EPSILON
        at_limit = changed & (np.abs(np.abs(applied - self._previous) - self.acceleration_step) <= EPSILON)
        self._robot_steps += valid.sum(axis=1)
        self._changed_steps += changed.any(axis=-1).sum(axis=1)
        self._changed += changed.sum(axis=1)
        self._at_limit += at_limit.sum(axis=1)
        self._abs_change += difference.sum(axis=1)
        self._abs_reference += np.where(valid[..., None], np.abs(np.nan_to_num(reference)), 0.0).sum(axis=1)
        status = out.info["filter_status"]
        for code in range(len(FilterStatus)):
            self._rungs[:, code] += (status == code).sum(axis=1)
        for k in np.flatnonzero(out.done):
            self.records.append(EpisodeFilterRecord(
                self.object_name, int(self._episode[k]), OUTCOMES[int(out.info["outcome"][k])],
                int(self._robot_steps[k]), int(self._changed_steps[k]), tuple(int(c) for c in self._changed[k]),
                tuple(int(c) for c in self._at_limit[k]), tuple(float(x) for x in self._abs_change[k]),
                tuple(float(x) for x in self._abs_reference[k]),
                {rung.name.lower(): int(self._rungs[k, rung]) for rung in FilterStatus},
            ))
            self._clear(k)
            self._episode[k], self._next_episode = self._next_episode, self._next_episode + 1
        # where a step ended an episode, the environment reset its previous command to the new episode's
        self._previous = out.info["previous_command"].copy()


def acceleration_step(scenario: Scenario) -> np.ndarray:
    """:math:`a_k \\Delta t` of the scenario's safety filter (the limit per component over one control period)."""
    return np.asarray(scenario.safety_filter_config().max_acceleration, dtype=float) * scenario.sim.control_period


def record_filter_usage(scenario: Scenario, make_controller: Callable[[], Any], object_name: str, episodes: int,
                        seed: int, progress: tqdm | None = None) -> list[EpisodeFilterRecord]:
    """Run ``episodes`` episodes of ``object_name`` with a fresh ``make_controller()`` through
    :func:`hybrid_transport.evaluation.episodes.run_episodes` (its environments, seeds and episodes) and count what the
    filter did (module doc)."""
    tracker = FilterTracker(object_name, acceleration_step(scenario))
    run_episodes(scenario, make_controller, object_name, episodes, seed, progress=progress, observe=tracker)
    return tracker.records[:episodes]  # the episodes run_episodes keeps: the first to end


def summarize_filter_usage(records: list[EpisodeFilterRecord]) -> dict[str, Any]:
    """Pooled figures of a list of records (module doc): shares over the valid robot-steps."""
    steps = sum(r.robot_steps for r in records)
    changed = np.sum([r.changed for r in records], axis=0)
    at_limit = np.sum([r.at_acceleration_limit for r in records], axis=0)
    abs_change = np.sum([r.abs_change for r in records], axis=0)
    abs_reference = np.sum([r.abs_reference for r in records], axis=0)
    rung_steps = {name: sum(r.rungs[name] for r in records) for name in records[0].rungs}
    all_steps = sum(rung_steps.values())

    def share(count: float, total: float) -> float | None:
        return float(count / total) if total > 0 else None

    return {
        "episodes": len(records),
        "success_rate": sum(r.outcome == "success" for r in records) / len(records),
        "robot_steps": int(steps),
        "changed_share": share(sum(r.changed_steps for r in records), steps),
        "components": {
            name: {
                "changed_share": share(changed[k], steps),
                "at_acceleration_limit_share_of_changed": share(at_limit[k], changed[k]),
                "relative_change": share(abs_change[k], abs_reference[k]),
                "mean_abs_reference": share(abs_reference[k], steps),
            }
            for k, name in enumerate(COMPONENTS)
        },
        "rungs_share": {name: share(count, all_steps) for name, count in rung_steps.items()},
    }


def probe_filter_usage(scenario: Scenario, factories: dict[str, Callable[[], Any]], episodes: int,
                       progress: bool = True) -> dict[str, Any]:
    """Every controller of ``factories`` (label -> constructor) on the first ``episodes`` evaluation episodes of
    each of ``scenario``'s objects: per object and pooled (``all``), and the raw records under ``records``."""
    report: dict[str, Any] = {"scenario": scenario.name, "episodes_per_object": episodes,
                              "episode_steps": scenario.episode_steps, "safety_filter": scenario.safety_filter.enabled,
                              "epsilon": EPSILON, "acceleration_step": acceleration_step(scenario).tolist(),
                              "components": list(COMPONENTS), "controllers": {}, "records": {}}
    for label, per_object in play_objects(scenario, factories, episodes, record_filter_usage, "filter probe",
                                          progress).items():
        pooled = [r for records in per_object.values() for r in records]
        summaries = {name: summarize_filter_usage(records) for name, records in per_object.items()}
        report["controllers"][label] = {**summaries, "all": summarize_filter_usage(pooled)}
        report["records"][label] = [asdict(r) for r in pooled]
    return report


def plot_filter_usage(report: dict[str, Any], path: str | Path) -> Path:
    """Pooled over the objects, per component and controller: the share of robot-steps the filter changed (the
    darker part at the acceleration limit), and the relative change."""
    import matplotlib.pyplot as plt

    from hybrid_transport.evaluation.plots import save_figure  # selects the Agg backend

    labels = list(report["controllers"])
    x = np.arange(len(COMPONENTS))
    width = 0.8 / max(len(labels), 1)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.6))
    for row, label in enumerate(labels):
        components = report["controllers"][label]["all"]["components"]
        changed = np.array([components[c]["changed_share"] or 0.0 for c in COMPONENTS])
        at_limit = changed * np.array([components[c]["at_acceleration_limit_share_of_changed"] or 0.0
                                       for c in COMPONENTS])
        relative = np.array([components[c]["relative_change"] or 0.0 for c in COMPONENTS])
        offset = x - 0.4 + width * (row + 0.5)
        bars = left.bar(offset, changed, width, alpha=0.45, label=label)
        left.bar(offset, at_limit, width, color=bars.patches[0].get_facecolor()[:3])
        right.bar(offset, relative, width, label=label)
    left.set_title("share of commands changed (dark: at the acceleration limit)", fontsize=9)
    right.set_title("relative change: sum |u - u_ref| / sum |u_ref|", fontsize=9)
    for ax in (left, right):
        ax.set_xticks(x, COMPONENTS, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    left.set_ylim(0.0, 1.0)
    right.legend(fontsize=7)
    fig.suptitle(f"what the safety filter does to each controller's commands: {report['scenario']}, "
                 f"{report['episodes_per_object']} episodes per object", fontsize=9)
    return save_figure(fig, path, dpi=120)


def _printed_summary(report: dict[str, Any]) -> dict[str, Any]:
    return {label: {"success": s["all"]["success_rate"], "changed_share": s["all"]["changed_share"],
                    "relative_change": {c: v["relative_change"] for c, v in s["all"]["components"].items()}}
            for label, s in report["controllers"].items()}


PROBE = EpisodeProbe(report_file=REPORT_FILE, plot_file=PLOT_FILE,
                     compute=probe_filter_usage, plot=plot_filter_usage, summarize=_printed_summary)

