r"""How close each episode's object comes to the goal, when, and where it ends (never there, or there and left).

Why: a transport failure (the object lifted, not dropped, and farther than the success radius ``r`` from the goal
at the episode's end) can be an object that never got there or one that got there and was carried away again; the
two call for different explanations (a policy that cannot carry the object against one that does not stop with
it), and the evaluation's records, which keep only the final distance, cannot tell them apart.

Per episode the probe records the object's distance to the goal at every control step,
``d_t = || p_obj,t - g ||`` (``info["goal_distance"]`` of :class:`~hybrid_transport.task.env.TransportEnv`), and from it

* the closest approach ``d_min = min_t d_t`` and its step ``t_min``, and the final distance ``d_T`` (the
  evaluation record's ``final_error_m``, checked against the trace);
* whether the object *arrived* (``d_min <= r``) and, having arrived, *left* (``d_T > r``), and the departure
  ``d_T - d_min``;
* whether both hands squeeze at the last step (``info["hand_squeezes"]``), i.e. the object is still held;
* the outcome, and the episode's mass, friction and table height (the evaluation's record of the same episode);
* the *departure* in robot 0's base frame: how far the object moved along the line of the two robots (x, robot 0
  faces robot 1 and the grasps lie on that line) and across it (y) from the closest approach to the end,
  ``|g_T - g_{t_min+1}|`` per axis, with ``g`` the goal vector ``goal - p_obj`` that robot 0 observes (its
  actor's input) and ``g_{t+1}`` the observation after step ``t``;
* for an episode that arrived and ends held, the *holding* phase from the closest approach to the end: the
  moments of a least-squares fit of the pair's common base command to the goal vector it was chosen from,

  .. math::

      w_t = \tfrac12 (u_{0,t} - u_{1,t}) \approx K g_t + b, \qquad t = t_{min}+1, \dots, T-1,

  with ``u_i`` robot i's applied base velocity ``(v_x, v_y)`` in its own frame (the safety filter's output);
  robot 1 stands turned by pi and neither base turns (yaw is not commanded), so ``w`` is the two bases' mean
  velocity in robot 0's frame, the motion they give an object both carry (``d g / dt = -w`` if it moves with
  them). ``K`` is the controller's feedback on the goal error near the goal: a controller that keeps the
  object there corrects both components (``k_xx, k_yy > 0``); ``k_yx`` is lateral motion made in answer to an
  error along the grasp line. The record keeps the fit's moments ``X^T X``, ``X^T W``, ``sum |w|^2`` and
  ``sum |w|`` (``X`` the rows ``[g_x, g_y, 1]``, ``W`` the rows ``w``), so that the fit pools episodes exactly.

Per object and controller it reports the shares of episodes that arrived and that arrived and left, the share of
transport failures that had arrived, the quartiles of ``d_min``, ``t_min``, ``d_T`` and the departures over the
successes and over the transport failures, and the holding fit pooled over every episode that arrived and ends
held (``K``, ``b``, its R^2 and the mean common speed ``|w|``); the plot draws every episode's ``d_t`` (every fifth
step, the records' ``trace``) coloured by its outcome, with the success radius marked.

Episodes: as in every probe (:func:`hybrid_transport.probes.episodes.play_objects`), each object's first evaluation
episodes, so the outcomes here are those an ``evaluate`` run of the same scenario records for them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from hybrid_transport.config.scenario import Scenario
from hybrid_transport.evaluation.episodes import EpisodeRecord, run_episodes
from hybrid_transport.probes.episodes import (
    EpisodeProbe,
    play_objects,
    quartiles,
)
from hybrid_transport.task.env_api import EnvOutput
from hybrid_transport.task.observations import OBS_SLICES

REPORT_FILE = "goal_arrival.json"
PLOT_FILE = "goal_arrival.png"
#: the plot's traces keep every TRACE_STRIDE-th control step (the figures use every step)
TRACE_STRIDE = 5
#: outcome colours of the plot
OUTCOME_COLORS = {"success": "tab:green", "transport": "tab:red", "drop": "tab:orange", "grasp_lift": "0.6"}


@dataclass(frozen=True)
class EpisodeTrace:
    """What the tracker saw of one episode of ``T`` steps: ``distances`` d_t after each step (T), robot 0's
    observed goal vector ``(x, y)`` before each step and after the last (T + 1), the pair's common base command
    ``w_t`` of each step (T), and whether both hands squeeze at the end."""

    distances: list[float]
    goal_vectors: list[np.ndarray]
    commands: list[np.ndarray]
    held_at_end: bool


@dataclass(frozen=True)
class HoldingMoments:
    """Sufficient statistics of the least-squares fit ``w = K g + b`` (module doc) over some steps: with ``X`` the
    rows ``[g_x, g_y, 1]`` and ``W`` the rows ``w``, ``xtx = X^T X`` (3 x 3), ``xtw = X^T W`` (3 x 2),
    ``sum_sq = sum |w|^2`` and ``sum_speed = sum |w|``. Moments of disjoint steps add."""

    xtx: tuple[tuple[float, ...], ...]
    xtw: tuple[tuple[float, ...], ...]
    sum_sq: float
    sum_speed: float

    @classmethod
    def of(cls, goal_vectors: np.ndarray, commands: np.ndarray) -> HoldingMoments:
        x = np.column_stack([goal_vectors, np.ones(len(goal_vectors))])
        return cls(xtx=_tuples(x.T @ x), xtw=_tuples(x.T @ commands), sum_sq=float((commands ** 2).sum()),
                   sum_speed=float(np.linalg.norm(commands, axis=1).sum()))


def _tuples(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in a)


def holding_fit(moments: list[HoldingMoments]) -> dict[str, Any] | None:
    r"""The fit ``w = K g + b`` pooled over the records' ``moments``: ``K`` (rows: the command's x, y), ``b``
    (m/s), ``r2`` ``= 1 - RSS / TSS`` and the mean common speed; None without steps. With
    ``C = [K^T; b^T] = (X^T X)^{-1} X^T W``: ``RSS = sum |w|^2 - 2 tr(C^T X^T W) + tr(C^T X^T X C)``,
    ``TSS = sum |w|^2 - |sum w|^2 / n``."""
    if not moments:
        return None
    xtx = sum(np.asarray(m.xtx) for m in moments)
    xtw = sum(np.asarray(m.xtw) for m in moments)
    sum_sq = sum(m.sum_sq for m in moments)
    n = xtx[2, 2]
    c = np.linalg.lstsq(xtx, xtw, rcond=None)[0]
    rss = sum_sq - 2 * np.trace(c.T @ xtw) + np.trace(c.T @ xtx @ c)
    tss = sum_sq - float(xtw[2] @ xtw[2]) / n
    return {"steps": int(round(n)), "episodes": len(moments), "K": c[:2].T.tolist(), "b_mps": c[2].tolist(),
            "r2": float(1 - rss / tss) if tss > 0 else None,
            "mean_speed_mps": sum(m.sum_speed for m in moments) / n}


@dataclass(frozen=True)
class ArrivalRecord:
    """One episode's object-to-goal distance (metres) beside the evaluation's record of the same episode."""

    episode: EpisodeRecord  #: what ``run_episodes`` records: object, seeds, mass, friction, outcome, ...
    closest: float  #: d_min over every control step
    closest_step: int  #: the first step at which d_t = d_min
    held_at_end: bool  #: both hands squeeze at the last step
    steps: int  #: the episode's control steps
    trace: tuple[float, ...]  #: d_t at the steps of :func:`trace_steps`, for the plot (mm resolution)
    departure_along: float  #: |x| of g_T - g_{t_min+1} (m): along the line of the two robots
    departure_across: float  #: |y| of the same (m): across it
    holding: HoldingMoments | None  #: the holding phase's fit moments; None unless it arrived and ends held

    @classmethod
    def from_trace(cls, episode: EpisodeRecord, trace: EpisodeTrace, radius: float) -> ArrivalRecord:
        """The record of ``episode``, whose per-step distances, goal vectors and commands are ``trace``; its last
        distance is the evaluation's final error, which is checked (the tracker and ``run_episodes`` pair the same
        episodes). ``radius`` is the success radius (arrived: ``d_min <= radius``)."""
        d = np.asarray(trace.distances, dtype=float)
        if d[-1] != episode.final_error_m:
            raise RuntimeError(f"episode {episode.episode_index} of env {episode.env_index}: the trace ends at "
                               f"{d[-1]} m, the evaluation recorded {episode.final_error_m} m")
        g, w = np.asarray(trace.goal_vectors, dtype=float), np.asarray(trace.commands, dtype=float)
        if g.shape != (len(d) + 1, 2) or w.shape != (len(d), 2):
            raise ValueError(f"an episode of {len(d)} steps needs {len(d) + 1} goal vectors and {len(d)} commands "
                             f"(x, y), got {g.shape} and {w.shape}")
        t_min = int(d.argmin())
        departure = np.abs(g[-1] - g[t_min + 1])
        holding = None
        if d[t_min] <= radius and trace.held_at_end and t_min + 1 < len(d):
            holding = HoldingMoments.of(g[t_min + 1:len(d)], w[t_min + 1:])
        return cls(episode, closest=float(d[t_min]), closest_step=t_min, held_at_end=trace.held_at_end,
                   steps=len(d), trace=tuple(round(float(d[t]), 3) for t in trace_steps(len(d))),
                   departure_along=float(departure[0]), departure_across=float(departure[1]), holding=holding)


def trace_steps(steps: int) -> list[int]:
    """The control steps a record's trace keeps: every TRACE_STRIDE-th of an episode of ``steps``, and its last."""
    return sorted({*range(0, steps, TRACE_STRIDE), steps - 1})


class GoalDistanceTracker:
    """Collects every environment's ``d_t``, robot 0's goal vector and the pair's common base command from the
    outputs of :func:`hybrid_transport.evaluation.episodes.run_episodes` (its ``observe``: the reset's output first,
    then every step's); ``finished`` holds, in the order the episodes end (the order of ``run_episodes``' records),
    each episode's :class:`EpisodeTrace`."""

    def __init__(self) -> None:
        self.finished: list[EpisodeTrace] = []
        self._open: list[tuple[list[float], list[np.ndarray], list[np.ndarray]]] = []

    @staticmethod
    def _goal_vectors(obs: np.ndarray) -> np.ndarray:
        return obs[:, 0, OBS_SLICES["goal_vector"]][:, :2].astype(float)

    def __call__(self, out: EnvOutput) -> None:
        if not self._open:  # the reset
            self._open = [([], [g], []) for g in self._goal_vectors(out.obs)]
            return
        assert out.done is not None
        distance = out.info["goal_distance"]  # this step's, also where the step ended an episode
        held = out.info["hand_squeezes"].all(axis=1)
        base = out.info["applied_command"][:, :, :2]
        common = (base[:, 0] - base[:, 1]) / 2  # robot 1's frame is robot 0's turned by pi
        after = self._goal_vectors(out.obs)  # where an episode ended: the next one's first observation
        final = self._goal_vectors(out.info["final_obs"]) if out.done.any() else None
        for k, (distances, goals, commands) in enumerate(self._open):
            distances.append(float(distance[k]))
            commands.append(common[k].copy())
            if out.done[k]:
                goals.append(final[k])
                self.finished.append(EpisodeTrace(distances, goals, commands, bool(held[k])))
                self._open[k] = ([], [after[k]], [])
            else:
                goals.append(after[k])


def record_arrivals(scenario: Scenario, make_controller: Callable[[], Any], object_name: str, episodes: int,
                    seed: int, progress: tqdm | None = None) -> list[ArrivalRecord]:
    """Run ``episodes`` episodes of ``object_name`` with a fresh ``make_controller()`` through
    :func:`hybrid_transport.evaluation.episodes.run_episodes` and pair each of its records with the episode's trace."""
    tracker = GoalDistanceTracker()
    records, _ = run_episodes(scenario, make_controller, object_name, episodes, seed, progress=progress,
                              observe=tracker)
    radius = scenario.task.success_radius
    return [ArrivalRecord.from_trace(r, trace, radius) for r, trace in zip(records, tracker.finished)]


def _figures(records: list[ArrivalRecord]) -> dict[str, Any]:
    return {
        "episodes": len(records),
        "closest_m": quartiles([r.closest for r in records]),
        "closest_step": quartiles([r.closest_step for r in records]),
        "final_m": quartiles([r.episode.final_error_m for r in records]),
        "departure_m": quartiles([r.episode.final_error_m - r.closest for r in records]),
        "departure_along_m": quartiles([r.departure_along for r in records]),
        "departure_across_m": quartiles([r.departure_across for r in records]),
        "held_at_end": float(np.mean([r.held_at_end for r in records])) if records else None,
        "mean_friction": float(np.mean([r.episode.friction for r in records])) if records else None,
        "mean_mass": float(np.mean([r.episode.mass for r in records])) if records else None,
    }


def summarize_arrivals(records: list[ArrivalRecord], radius: float) -> dict[str, Any]:
    """Per-object figures of one controller's records (module doc), ``radius`` the success radius."""
    arrived = [r.closest <= radius for r in records]
    left = [a and r.episode.final_error_m > radius for a, r in zip(arrived, records)]
    transport = [r for r in records if r.episode.outcome == "transport"]
    return {
        "episodes": len(records),
        "success_rate": sum(r.episode.outcome == "success" for r in records) / len(records),
        "transport_rate": len(transport) / len(records),
        "arrived": float(np.mean(arrived)),
        "arrived_and_left": float(np.mean(left)),
        "transport_arrived": (sum(r.closest <= radius for r in transport) / len(transport)) if transport else None,
        "success": _figures([r for r in records if r.episode.outcome == "success"]),
        "transport": _figures(transport),
        "holding": holding_fit([r.holding for r in records if r.holding is not None]),
    }


def probe_goal_arrival(scenario: Scenario, factories: dict[str, Callable[[], Any]], episodes: int,
                       progress: bool = True) -> dict[str, Any]:
    """Every controller of ``factories`` (label -> constructor) on the first ``episodes`` evaluation episodes of
    each of ``scenario``'s objects: the report (module doc), its raw records under ``records``."""
    radius = scenario.task.success_radius
    played = play_objects(scenario, factories, episodes, record_arrivals, "goal-arrival probe", progress)
    return {"scenario": scenario.name, "episodes_per_object": episodes, "episode_steps": scenario.episode_steps,
            "success_radius_m": radius, "objects": list(scenario.objects.names),
            "controllers": {label: {name: summarize_arrivals(records, radius) for name, records in per_object.items()}
                            for label, per_object in played.items()},
            "records": {label: [asdict(r) for records in per_object.values() for r in records]
                        for label, per_object in played.items()}}


def plot_goal_arrival(report: dict[str, Any], path: str | Path) -> Path:
    """One panel per controller and object: every episode's distance to the goal over the control steps,
    coloured by its outcome, the success radius dashed."""
    import matplotlib.pyplot as plt

    from hybrid_transport.evaluation.plots import save_figure  # selects the Agg backend

    objects, labels = report["objects"], list(report["controllers"])
    fig, axes = plt.subplots(len(labels), len(objects), figsize=(2.4 * len(objects), 1.9 * len(labels) + 0.3),
                             squeeze=False, sharex=True, sharey=True)
    for row, label in enumerate(labels):
        for col, name in enumerate(objects):
            ax = axes[row, col]
            for r in (r for r in report["records"][label] if r["episode"]["object_name"] == name):
                color = OUTCOME_COLORS.get(r["episode"]["outcome"], "k")
                ax.plot(trace_steps(r["steps"]), r["trace"], color=color, lw=0.6, alpha=0.6)
            ax.axhline(report["success_radius_m"], color="k", ls="--", lw=0.8)
            s = report["controllers"][label][name]
            ax.set_title(f"{name}: success {s['success_rate']:.2f}, left {s['arrived_and_left']:.2f}", fontsize=7)
            if col == 0:
                ax.set_ylabel(f"{label}\ngoal distance (m)", fontsize=7)
            if row == len(labels) - 1:
                ax.set_xlabel("control step", fontsize=7)
    handles = [plt.Line2D([], [], color=c, label=o) for o, c in OUTCOME_COLORS.items()]
    axes[0, 0].legend(handles=handles, loc="upper right", fontsize=6, frameon=False)
    return save_figure(fig, path, dpi=90)


def _printed_summary(report: dict[str, Any]) -> dict[str, Any]:
    return {label: {name: {"success": s["success_rate"], "transport": s["transport_rate"],
                           "arrived_and_left": s["arrived_and_left"]} for name, s in per_object.items()}
            for label, per_object in report["controllers"].items()}


PROBE = EpisodeProbe(report_file=REPORT_FILE, plot_file=PLOT_FILE,
                     compute=probe_goal_arrival, plot=plot_goal_arrival, summarize=_printed_summary)

