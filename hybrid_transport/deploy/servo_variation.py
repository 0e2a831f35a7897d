"""Servo gain and joint damping variation: per-episode multiplicative randomization of the robots' actuators.

The base and arm joints of the HSR-like robot are driven by MuJoCo integrated-velocity servos
(``models/hsr/hsr.xml``): the command ``u`` is integrated into the activation ``a`` (the position setpoint) and
the servo's force on its joint is

    tau = kp (a - q) - kv qdot,        a' = u,

stored by MuJoCo as ``actuator_gainprm[0] = kp``, ``actuator_biasprm[1] = -kp``, ``actuator_biasprm[2] = -kv``.
Every robot joint (base, arm and fingers) also has viscous damping ``-d qdot`` (``dof_damping``). A real robot's
servos are neither tuned exactly like the model nor like each other, so per episode every servo of each robot
draws its own factors and every joint its own damping factor, uniformly over the scenario's ranges:

    kp_i = s_i kp_i^0,   kv_i = r_i kv_i^0,   d_j = c_j d_j^0,
    s_i ~ U[randomization.servo_kp],  r_i ~ U[randomization.servo_kv],  c_j ~ U[randomization.joint_damping],

``^0`` the MJCF's nominal values (the compiled scene's). The gripper is a torque motor on a tendon, not a servo,
and keeps its gain. The ranges default to ``[1, 1]``: no variation, and then nothing here runs. Writing the
fields needs no recompile and keeps the batch's models one size signature (see :mod:`hybrid_transport.sim.scene`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hybrid_transport.sim.scene import Scene

NO_VARIATION = (1.0, 1.0)


@dataclass(frozen=True)
class ServoScales:
    """One episode's factors: ``kp`` and ``kv`` (2, 6) per robot and servo (base x, y, yaw, arm_lift, arm_flex,
    wrist_flex), ``damping`` (2, 8) per robot and joint (those and the two fingers)."""

    kp: np.ndarray
    kv: np.ndarray
    damping: np.ndarray


class ServoVariation:
    """Draws :class:`ServoScales` over the ranges and writes them into a model of ``scene``."""

    def __init__(
        self,
        scene: Scene,
        servo_kp: tuple[float, float] = NO_VARIATION,
        servo_kv: tuple[float, float] = NO_VARIATION,
        joint_damping: tuple[float, float] = NO_VARIATION,
    ) -> None:
        for name, (low, high) in (("servo_kp", servo_kp), ("servo_kv", servo_kv), ("joint_damping", joint_damping)):
            if not 0.0 < low <= high:
                raise ValueError(f"range '{name}' must satisfy 0 < low <= high, got {(low, high)}")
        self.ranges = {"kp": servo_kp, "kv": servo_kv, "damping": joint_damping}
        model = scene.model
        self._actuators = np.stack([robot.velocity_actuators for robot in scene.robots])  # (2, 6)
        self._dofs = np.stack([robot.dof_adr for robot in scene.robots])  # (2, 8)
        self.nominal = ServoScales(
            kp=model.actuator_gainprm[self._actuators, 0].copy(),
            kv=-model.actuator_biasprm[self._actuators, 2].copy(),
            damping=model.dof_damping[self._dofs].copy(),
        )

    @property
    def varies(self) -> bool:
        """Whether any range is wider than the nominal point ``[1, 1]``."""
        return any(tuple(bounds) != NO_VARIATION for bounds in self.ranges.values())

    def sample(self, rng: np.random.Generator) -> ServoScales:
        """One episode's factors: kp, then kv, then damping, each uniform over its range."""
        return ServoScales(
            kp=rng.uniform(*self.ranges["kp"], size=self._actuators.shape),
            kv=rng.uniform(*self.ranges["kv"], size=self._actuators.shape),
            damping=rng.uniform(*self.ranges["damping"], size=self._dofs.shape),
        )

    def apply(self, model: mujoco.MjModel, scales: ServoScales) -> None:
        """Write the nominal gains and damping times ``scales`` into ``model`` (a copy of the scene's)."""
        kp = self.nominal.kp * scales.kp
        model.actuator_gainprm[self._actuators, 0] = kp
        model.actuator_biasprm[self._actuators, 1] = -kp
        model.actuator_biasprm[self._actuators, 2] = -self.nominal.kv * scales.kv
        model.dof_damping[self._dofs] = self.nominal.damping * scales.damping
