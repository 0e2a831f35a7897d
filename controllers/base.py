"""The controller interface shared by model-based controllers and trained policies.

A controller maps the batch of local observations (N, 2, 27) to commands (N, 2, 6) in [-1, 1]:
``[base vx, base vy, arm_lift rate, arm_flex rate, wrist_flex rate, gripper torque]``, the same
action the environment takes from a policy. It never touches the simulator.

Decentralized controllers are built from one :class:`RobotController` per robot per environment;
each of them is handed only its own robot's 27-D observation, so decentralization is structural,
not a convention.
"""

from __future__ import annotations

import abc

import numpy as np

from hybrid_transport.kinematics.robot_model import ACT_DIM
from hybrid_transport.task.env import NUM_AGENTS


def command_to_action(u: np.ndarray, grip: float, velocity_scale: np.ndarray) -> np.ndarray:
    """The 6-D action for a 5-D base/arm velocity command ``u`` and a gripper command in [-1, 1]."""
    action = np.empty(ACT_DIM)
    action[:5] = u / velocity_scale
    action[5] = grip
    return action


class Controller(abc.ABC):
    """Batched controller: ``reset`` at episode starts, ``act`` every control step.

    A controller that declares ``uses_previous_command = True`` is handed, before each ``act``,
    the command the environment applied at the last step (``set_previous_command``, float64
    (N, 2, 5), the safety filter's output, zero at an episode start): the same previous command
    the safety filter's acceleration limit is measured from, rather than its own float32
    previous action read back from the observation.
    """

    name: str = "controller"
    uses_previous_command: bool = False

    def set_previous_command(self, command: np.ndarray) -> None:  # noqa: B027 - optional hook, no-op by default
        """Receive the applied previous command (N, 2, 5) (only called where ``uses_previous_command``).

        An optional hook: the default does nothing, so a controller that does not use the previous
        command need not override it.
        """

    @abc.abstractmethod
    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        """Start episodes: all ``num_envs`` environments, or only those where ``mask`` is True."""

    @abc.abstractmethod
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Commands (N, 2, 6) in [-1, 1] for observations (N, 2, 27)."""


class RobotController(abc.ABC):
    """One robot's controller: sees its own observation only (and, where its batch uses it, the
    command its own robot applied at the last step, ``previous_command``; ``None`` until given)."""

    previous_command: np.ndarray | None = None

    @abc.abstractmethod
    def reset(self) -> None: ...

    @abc.abstractmethod
    def act(self, obs: np.ndarray) -> np.ndarray:
        """A (6,) command in [-1, 1] for one robot's (27,) observation."""


class DecentralizedController(Controller):
    """A batch of independent per-robot controllers (one per robot per environment)."""

    def __init__(self) -> None:
        self._robots: list[list[RobotController]] = []

    @abc.abstractmethod
    def make_robot_controller(self, agent: int) -> RobotController:
        """A fresh controller for robot ``agent`` (0 or 1) of one environment."""

    def reset(self, num_envs: int, mask: np.ndarray | None = None) -> None:
        if len(self._robots) != num_envs:
            self._robots = [[self.make_robot_controller(a) for a in range(NUM_AGENTS)] for _ in range(num_envs)]
        rows = range(num_envs) if mask is None else np.flatnonzero(mask)
        for k in rows:
            for robot in self._robots[k]:
                robot.reset()

    def set_previous_command(self, command: np.ndarray) -> None:
        command = np.asarray(command, dtype=float)
        if command.shape != (len(self._robots), NUM_AGENTS, 5):
            raise ValueError(f"previous command must be (num_envs={len(self._robots)}, 2, 5), got {command.shape}")
        for k, robots in enumerate(self._robots):
            for a, robot in enumerate(robots):
                robot.previous_command = command[k, a]

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.ndim != 3 or obs.shape[1] != NUM_AGENTS or obs.shape[0] != len(self._robots):
            raise ValueError(f"observations must be (num_envs={len(self._robots)}, 2, 27), got {obs.shape}")
        actions = np.zeros((obs.shape[0], NUM_AGENTS, ACT_DIM))
        for k, robots in enumerate(self._robots):
            for a, robot in enumerate(robots):
                actions[k, a] = robot.act(obs[k, a])
        return np.clip(actions, -1.0, 1.0)
