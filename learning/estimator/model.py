"""The description estimator: an LSTM over one robot's observations, read out to its grasp description.

For robot i at step t, with :math:`o_{i,1..t}` its own 27-D observations (:mod:`hybrid_transport.task.observations`)::

    x_t = (o_t - mu_o) / sigma_o
    h_t, c_t = LSTM(x_t, (h_{t-1}, c_{t-1}))          h_0 = c_0 = 0 at the episode start
    d_t = mu_d + sigma_d * (W h_t + b)

:math:`d_t` is the :class:`~controllers.oracle.GraspDescription` vector (grasp point, load, friction, pad tilts,
:data:`~controllers.oracle.DESCRIPTION_NAMES`). :math:`\\mu_o, \\sigma_o` and :math:`\\mu_d, \\sigma_d` are the
training data's observation and label statistics; :math:`\\mu_d` is the *training prior*, the estimate before any
contact (what the regressor learns to output while nothing has been sensed, and what :meth:`LearnedEstimator.prior`
returns). Trained to minimize :math:`\\sum_t \\lVert (d_t - d^\\ast)/\\sigma_d \\rVert^2` against the episode's true
description :math:`d^\\ast` (:func:`controllers.oracle.describe`), it regresses the conditional mean of the
description given the history. The rows of a batch are independent robots: robot i's estimate never reads another
robot's observations.

A checkpoint (:func:`save_estimator`, :func:`load_estimator`) is a :func:`learning.runs.checkpoints.save_checkpoint`
dict: ``kind`` = :data:`CHECKPOINT_KIND`, ``hidden``, ``obs_dim``, ``names``, ``model`` (the state dict, statistics
included) and ``training`` (what produced it), loadable with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from controllers.oracle import DESCRIPTION_DIM, DESCRIPTION_NAMES
from hybrid_transport.task.env import NUM_AGENTS
from hybrid_transport.task.observations import OBS_DIM
from learning.runs.checkpoints import load_checkpoint, save_checkpoint

CHECKPOINT_KIND = "grasp_description_estimator"


class DescriptionLSTM(nn.Module):
    """The regressor of the module doc; statistics are buffers (saved with the weights)."""

    def __init__(self, hidden: int = 64, obs_dim: int = OBS_DIM) -> None:
        super().__init__()
        self.hidden, self.obs_dim = hidden, obs_dim
        self.lstm = nn.LSTM(obs_dim, hidden, batch_first=True)
        self.head = nn.Linear(hidden, DESCRIPTION_DIM)
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_std", torch.ones(obs_dim))
        self.register_buffer("target_mean", torch.zeros(DESCRIPTION_DIM))
        self.register_buffer("target_std", torch.ones(DESCRIPTION_DIM))

    def set_statistics(self, obs: np.ndarray, targets: np.ndarray, floor: float = 1e-3) -> None:
        """Observation and label statistics from training data: obs (..., obs_dim), targets (..., D)."""
        obs = obs.reshape(-1, self.obs_dim)
        targets = targets.reshape(-1, DESCRIPTION_DIM)
        self.obs_mean.copy_(torch.as_tensor(obs.mean(axis=0)))
        self.obs_std.copy_(torch.as_tensor(np.maximum(obs.std(axis=0), floor)))
        self.target_mean.copy_(torch.as_tensor(targets.mean(axis=0)))
        self.target_std.copy_(torch.as_tensor(np.maximum(targets.std(axis=0), floor)))

    def standardized(self, obs: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
                     ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Standardized estimates (B, T, D) for observations (B, T, obs_dim), and the final LSTM state."""
        features, state = self.lstm((obs - self.obs_mean) / self.obs_std, state)
        return self.head(features), state

    def forward(self, obs: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
                ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Estimates (B, T, D) in physical units, and the final LSTM state."""
        z, state = self.standardized(obs, state)
        return self.target_mean + self.target_std * z, state


class LearnedEstimator:
    """A :class:`controllers.estimated.DescriptionEstimator` running a :class:`DescriptionLSTM`, one state per robot
    of every environment, reset to zero at each of its episodes' starts."""

    def __init__(self, model: DescriptionLSTM) -> None:
        self.model = model.eval()
        self._state = self._zeros(0)

    def _zeros(self, num_envs: int) -> tuple[torch.Tensor, torch.Tensor]:
        shape = (1, num_envs * NUM_AGENTS, self.model.hidden)
        return torch.zeros(shape), torch.zeros(shape)

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        if mask is None or self._state[0].shape[1] != num_envs * NUM_AGENTS:
            self._state = self._zeros(num_envs)
            return
        rows = torch.as_tensor(np.repeat(np.asarray(mask, dtype=bool), NUM_AGENTS))
        for tensor in self._state:
            tensor[:, rows] = 0.0

    def prior(self, num_envs: int) -> np.ndarray:
        """The training prior :math:`\\mu_d` for every robot (N, 2, D)."""
        mean = self.model.target_mean.numpy().astype(float)
        return np.broadcast_to(mean, (num_envs, NUM_AGENTS, DESCRIPTION_DIM)).copy()

    @torch.no_grad()
    def update(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        n = self._state[0].shape[1] // NUM_AGENTS
        if obs.shape != (n, NUM_AGENTS, self.model.obs_dim):
            raise ValueError(f"observations must be (num_envs={n}, 2, {self.model.obs_dim}), got {obs.shape}")
        estimate, self._state = self.model(torch.from_numpy(obs.reshape(n * NUM_AGENTS, 1, -1)), self._state)
        return estimate.reshape(n, NUM_AGENTS, DESCRIPTION_DIM).numpy().astype(float)


def save_estimator(path: str | Path, model: DescriptionLSTM, training: dict[str, Any]) -> Path:
    """Write ``model`` and its ``training`` record (plain data) as an estimator checkpoint."""
    return save_checkpoint(path, {
        "kind": CHECKPOINT_KIND, "hidden": model.hidden, "obs_dim": model.obs_dim, "names": list(DESCRIPTION_NAMES),
        "model": model.state_dict(), "training": training,
    })


def load_estimator(path: str | Path) -> tuple[DescriptionLSTM, dict[str, Any]]:
    """The model and training record of the estimator checkpoint at ``path``; ValueError, in one line, for a
    missing file, another kind of checkpoint or weights of other shapes."""
    state = load_checkpoint(path)
    if state.get("kind") != CHECKPOINT_KIND:
        raise ValueError(f"checkpoint {path} is not a grasp-description estimator (kind {state.get('kind')!r}, "
                         f"expected {CHECKPOINT_KIND!r})")
    if list(state.get("names", ())) != list(DESCRIPTION_NAMES) or state.get("obs_dim") != OBS_DIM:
        raise ValueError(f"checkpoint {path} estimates {state.get('names')!r} from {state.get('obs_dim')}-D "
                         f"observations; this code needs {list(DESCRIPTION_NAMES)} from {OBS_DIM}-D ones")
    try:
        model = DescriptionLSTM(hidden=int(state["hidden"]), obs_dim=OBS_DIM)
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        detail = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ValueError(f"checkpoint {path}: its weights do not fit an estimator of hidden size "
                         f"{state.get('hidden')!r} ({type(error).__name__}: {detail})") from None
    return model, dict(state.get("training", {}))
