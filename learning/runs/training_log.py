"""Per-iteration training logs: a monitor of the task's own statistics and a resumable CSV file.

:class:`RolloutMonitor` wraps a transport environment and measures, between two calls of :meth:`~RolloutMonitor.pop`,

- ``tracking_reward``: the mean per step (over environments and steps) of the unweighted tracking term
  ``r_track = 1 - tanh(d_goal / 0.3)`` in [0, 1] (``info["reward_track"]``; the paper's learning-curve quantity,
  here without its weight 20 so that the curve reads as a distance: about 0.05 to 0.15 with the object on the
  table 0.4 to 0.6 m from the goal, 0.68 at the 0.1 m success radius, 1 at the goal);
- ``success`` and the failure fractions ``fail_<type>`` of the episodes that ended (outcome codes of
  :data:`hybrid_transport.task.rewards.OUTCOMES`), and ``episodes``, their count. Episodes that started from an
  expert snapshot (``info["from_snapshot"]``, :mod:`learning.dereco.expert_starts`) are left out of these, so that they
  always describe episodes from the scene's initial state, as evaluation runs them; they are counted apart in
  ``snapshot_episodes`` and ``snapshot_success``.

At every held-out evaluation the stage loop (:mod:`learning.runs.mappo_stage`) also logs
``calibration_raw_rollout_steps_per_s``: ``mujoco.rollout`` alone on the run's environments for 20 control periods
(:func:`hybrid_transport.benchmarks.calibration.raw_rollout_steps_per_s`), so that ``env_steps_per_s`` can be read
against the machine's speed at that time (these machines' speed varies by a factor of several within a day).

:class:`TrainingLog` appends one CSV row per iteration and flushes it, so the file is current when a run is
killed. On resume, :meth:`TrainingLog.open` drops the rows written after the checkpoint that the run resumes
from (and a last row cut short by the kill), so that every iteration appears exactly once.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_transport.task.rewards import OUTCOMES
from learning.ppo.env_protocol import EnvOutput, MultiAgentVecEnv

LOG_COLUMNS = (
    "iteration",
    "env_steps",
    "total_env_steps",
    "wall_time_s",
    "env_steps_per_s",
    "mean_reward",
    "tracking_reward",
    "success",
    *(f"fail_{name}" for name in OUTCOMES[1:]),
    "episodes",
    "episode_return_mean",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_fraction",
    "update_kl",
    "update_clip_fraction",
    "actor_grad_norm",
    "critic_grad_norm",
    "rollout_env_steps_per_s",
    "update_time_s",
    "snapshot_episodes",
    "snapshot_success",
    "actor_lr",
    "critic_lr",
    "ppo_epochs_run",
    "log_std_mean",
    "blend_weight",
    "held_out_success",
    "held_out_final_error_m",
    "held_out_time_s",
    "calibration_raw_rollout_steps_per_s",
)


class RolloutMonitor:
    """A pass-through wrapper of a :class:`MultiAgentVecEnv` that accumulates task statistics (module doc)."""

    def __init__(self, env: MultiAgentVecEnv) -> None:
        self.env = env
        self.obs_dim, self.priv_dim, self.act_dim = env.obs_dim, env.priv_dim, env.act_dim
        self.num_envs, self.num_agents = env.num_envs, env.num_agents
        self._track_sum = 0.0
        self._track_count = 0
        self._outcomes = np.zeros(len(OUTCOMES), dtype=np.int64)
        self._snapshot_episodes = 0
        self._snapshot_successes = 0

    def reset(self, seed: int | None = None) -> EnvOutput:
        return self.env.reset(seed=seed)

    def step(self, actions: np.ndarray) -> EnvOutput:
        output = self.env.step(actions)
        if "reward_track" in output.info:
            self._track_sum += float(np.sum(output.info["reward_track"]))
            self._track_count += output.info["reward_track"].size
        if output.done is not None and output.done.any() and "outcome" in output.info:
            from_snapshot = output.info.get("from_snapshot", np.zeros_like(output.done))
            home = output.done & ~from_snapshot
            codes = output.info["outcome"][home].astype(np.int64)
            self._outcomes += np.bincount(codes, minlength=len(OUTCOMES))[: len(OUTCOMES)]
            restored = output.done & from_snapshot
            self._snapshot_episodes += int(restored.sum())
            self._snapshot_successes += int((output.info["outcome"][restored] == OUTCOMES.index("success")).sum())
        return output

    def close(self) -> None:
        close = getattr(self.env, "close", None)
        if close is not None:
            close()

    def pop(self) -> dict[str, float]:
        """The statistics since the last call (NaN where nothing was measured), then start afresh."""
        episodes = int(self._outcomes.sum())
        stats = {
            "tracking_reward": self._track_sum / self._track_count if self._track_count else math.nan,
            "episodes": float(episodes),
            "snapshot_episodes": float(self._snapshot_episodes),
            "snapshot_success": (self._snapshot_successes / self._snapshot_episodes if self._snapshot_episodes
                                 else math.nan),
        }
        for code, name in enumerate(OUTCOMES):
            key = "success" if name == "success" else f"fail_{name}"
            stats[key] = self._outcomes[code] / episodes if episodes else math.nan
        self._track_sum, self._track_count = 0.0, 0
        self._outcomes[:] = 0
        self._snapshot_episodes = self._snapshot_successes = 0
        return stats


class TrainingLog:
    """One CSV file of :data:`LOG_COLUMNS` rows (or ``columns``), one row per iteration (or epoch)."""

    def __init__(self, path: Path, columns: tuple[str, ...], key: str) -> None:
        if key not in columns:
            raise ValueError(f"log key column {key!r} is not one of the columns")
        self.path = path
        self.columns = columns
        self.key = key

    def open(self, resume_after: int) -> None:
        """Keep only the complete rows with ``key <= resume_after`` (none when it is 0), then append after them."""
        rows = read_log(self.path) if self.path.is_file() else []
        # A row cut short by a kill in mid-write lacks its last fields (None): it is dropped with the later ones.
        kept = [row for row in rows if None not in row.values() and float(row[self.key]) <= resume_after]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        temporary = self.path.with_suffix(".csv.tmp")
        with open(temporary, "w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=self.columns, extrasaction="ignore")
            writer.writeheader()
            for row in kept:
                writer.writerow({column: row.get(column, "") for column in self.columns})
        os.replace(temporary, self.path)

    def append(self, row: dict[str, Any]) -> None:
        """Write one row (missing columns empty, unknown keys ignored) and flush it to disk."""
        with open(self.path, "a", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=self.columns, extrasaction="ignore")
            writer.writerow({column: _format(row.get(column, "")) for column in self.columns})


def _format(value: Any) -> Any:
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return int(value) if value.is_integer() else f"{value:.6g}"
    return value


def read_log(path: str | Path) -> list[dict[str, str]]:
    """The rows of a CSV log as dicts of strings."""
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


def column(rows: list[dict[str, str]], name: str) -> np.ndarray:
    """One column as floats (empty cells are NaN); ValueError if the log has no such column."""
    if rows and name not in rows[0]:
        raise ValueError(f"log has no column {name!r}; columns: {', '.join(rows[0])}")
    return np.array([float(row[name]) if row[name] != "" else math.nan for row in rows])
