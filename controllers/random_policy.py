"""A random policy: temporally smoothed uniform actions (an exploration baseline)."""

from __future__ import annotations

import numpy as np

from controllers.base import ACT_DIM, NUM_AGENTS, Controller


class RandomController(Controller):
    """``a_t = (1 - beta) a_{t-1} + beta u_t``, ``u_t ~ U[-1, 1]^6`` per robot, seeded."""

    name = "random"

    def __init__(self, smoothing: float = 0.2, seed: int = 0) -> None:
        if not 0.0 < smoothing <= 1.0:
            raise ValueError(f"smoothing must be in (0, 1], got {smoothing}")
        self.smoothing = smoothing
        self._rng = np.random.default_rng(seed)
        self._action = np.zeros((0, NUM_AGENTS, ACT_DIM))

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        if self._action.shape[0] != num_envs:
            self._action = np.zeros((num_envs, NUM_AGENTS, ACT_DIM))
        self._action[slice(None) if mask is None else mask] = 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        noise = self._rng.uniform(-1.0, 1.0, self._action.shape)
        self._action = (1 - self.smoothing) * self._action + self.smoothing * noise
        return self._action.copy()
