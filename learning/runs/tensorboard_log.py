"""TensorBoard event files beside the CSV logs: ``<run>/tensorboard/<stage>/``, one folder per stage.

Every numeric entry of a stage's per-iteration statistics is written as the scalar ``<group>/<name>`` at
global step = the stage's environment steps (``train/`` for rollout statistics: rewards, success, failure
types; ``loss/`` for the policy and value losses and the entropy; ``ppo/`` for the approximate KL (per minibatch and of
the whole update), the clip fraction, the learning rates, gradient norms and the log-std; ``speed/`` for env-steps/s and
timings; ``held_out/`` for the evaluations during training, ``held_out/success_<object>`` each object's
success). Stage 2 writes its epochs at global step = epoch.

Resuming: a writer opened with ``purge_after=S`` makes TensorBoard drop the events of steps > S written
before the kill (``purge_step``), so that every step appears once, as in the CSV log. Each stage has its own
folder because a purge applies to every tag of its folder.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from torch.utils.tensorboard import SummaryWriter

TENSORBOARD_DIR = "tensorboard"

_GROUPS = {
    "train": ("mean_reward", "tracking_reward", "success", "fail_grasp_lift", "fail_drop", "fail_transport",
              "episodes", "episode_return_mean", "snapshot_episodes", "snapshot_success"),
    "loss": ("policy_loss", "value_loss", "entropy", "train_loss", "validation_loss"),
    "ppo": ("approx_kl", "clip_fraction", "update_kl", "update_clip_fraction", "actor_lr", "critic_lr",
            "actor_grad_norm", "critic_grad_norm", "log_std_mean", "ppo_epochs_run", "blend_weight"),
    "speed": ("env_steps_per_s", "rollout_env_steps_per_s", "update_time_s", "rollout_time_s", "wall_time_s",
              "held_out_time_s"),
}
_GROUP_OF = {name: group for group, names in _GROUPS.items() for name in names}


def tag(name: str) -> str:
    """The TensorBoard tag of a statistic (``held_out_*`` go to ``held_out/``; unknown ones to ``other/``)."""
    if name in _GROUP_OF:
        return f"{_GROUP_OF[name]}/{name}"
    if name.startswith("held_out_"):
        return f"held_out/{name.removeprefix('held_out_')}"
    return f"other/{name}"


class ScalarLog:
    """One stage's TensorBoard scalars (module doc)."""

    def __init__(self, run_dir: Path, stage: str, purge_after: int = 0) -> None:
        self.path = run_dir / TENSORBOARD_DIR / stage
        self.writer = SummaryWriter(str(self.path), purge_step=purge_after + 1 if purge_after > 0 else None)

    def write(self, stats: dict[str, Any], step: int, skip: tuple[str, ...] = ("iteration", "env_steps",
                                                                             "total_env_steps", "epoch")) -> None:
        for name, value in stats.items():
            if name in skip or not isinstance(value, (int, float)) or isinstance(value, bool):
                continue
            if math.isfinite(value):
                self.writer.add_scalar(tag(name), float(value), global_step=step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
