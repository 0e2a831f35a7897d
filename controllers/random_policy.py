"""A random policy: temporally smoothed uniform actions (an exploration baseline)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from controllers.base import Controller
from hybrid_transport.config.schema import bounded
from hybrid_transport.kinematics.robot_model import ACT_DIM
from hybrid_transport.task.env import NUM_AGENTS


@dataclass(frozen=True)
class RandomOptions:
    """Options of the ``random`` controller, as a scenario's ``[controller] options`` gives them."""

    #: beta: the share of fresh noise in each action
    smoothing: float = field(default=0.2, metadata=bounded(0.0, 1.0, lo_open=True))
    seed: int = field(default=0, metadata=bounded(0, 2**32 - 1))


class RandomController(Controller):
    """``a_t = (1 - beta) a_{t-1} + beta u_t``, ``u_t ~ U[-1, 1]^6`` per robot, seeded; ``options`` are
    :class:`RandomOptions`."""

    name = "random"
    Options = RandomOptions

    def __init__(self, **options) -> None:
        options = RandomOptions(**options)
        if not 0.0 < options.smoothing <= 1.0:
            raise ValueError(f"smoothing must be in (0, 1], got {options.smoothing}")
        self.smoothing = options.smoothing
        self._rng = np.random.default_rng(options.seed)
        self._action = np.zeros((0, NUM_AGENTS, ACT_DIM))

    @classmethod
    def from_scenario(cls, scenario: object, options: RandomOptions) -> RandomController:
        """The controller with validated ``options`` (the scenario sets nothing else)."""
        return cls(**dataclasses.asdict(options))

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        if self._action.shape[0] != num_envs:
            self._action = np.zeros((num_envs, NUM_AGENTS, ACT_DIM))
        self._action[slice(None) if mask is None else mask] = 0.0

    def act(self, obs: np.ndarray) -> np.ndarray:
        noise = self._rng.uniform(-1.0, 1.0, self._action.shape)
        self._action = (1 - self.smoothing) * self._action + self.smoothing * noise
        return self._action.copy()
