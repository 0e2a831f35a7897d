"""Stop and slow-down zones and a latched emergency stop, after the command filters (nav2 ``collision_monitor``).

Where this sits
---------------
::

    controller --> command filters --> zones and emergency stop --> safety-filter QP --> actuators

Like nav2's collision monitor, the zones act on the velocity command the robot is about to execute, from the
robot's own view of its surroundings (here the simulator's exact poses): inside a *slow-down* zone a command
that moves towards the obstacle is multiplied by ``slowdown_ratio`` (nav2's name), inside a *stop* zone it is
zeroed. A command that moves away is left alone, so a robot that stopped at a table can still back off.

The zones (metres; each zone is optional; the stop zone lies inside the slow-down zone)
---------------------------------------------------------------------------------------
``table``        gap between a base's footprint (a circle of ``BASE_RADIUS``) and the table top's rectangle;
                 acts on the base velocity ``(vx, vy)`` when it points towards the table.
``bases``        gap between the two bases' footprints; acts on each base's ``(vx, vy)`` when it points
                 towards the partner.
``grasp_drift``  while both robots grasp (in the environment: both grippers squeeze the object), the growth
                 of the end-effectors' distance over its value when the team grasp began: beyond ``slow``
                 both robots' commands (all five components) are multiplied by ``slowdown_ratio``; beyond
                 ``stop`` the *emergency stop* latches: both robots of that environment get a zero command
                 until the episode is reset; ``estop_reason`` holds the code (``ESTOP_GRASP_DRIFT``, text in
                 ``ESTOP_REASONS``) and ``estop_message`` the measured why (e.g. ``"end-effectors drifted
                 0.061 m apart while both grasp (stop at 0.05 m)"``).

Order of operations per step (per environment): (1) the grasp-drift check may latch the emergency stop;
(2) the drift slow-down scales every component; (3) per robot, the table and partner zones each give a factor
for the base velocity (1, ``slowdown_ratio`` or 0 where the command approaches; the smallest wins); (4) a
latched emergency stop zeroes everything. ``zone`` reports, per robot, 0 (free), 1 (slowed) or 2 (stopped).
The zeroed command goes to the safety-filter QP, which brakes within its acceleration limit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybrid_transport.config.schema import ScenarioError, bounded, parse_table

#: radius of a robot's base footprint (m, models/hsr/hsr.xml ``base_body``)
BASE_RADIUS = 0.215

ZONE_FREE, ZONE_SLOW, ZONE_STOP = 0, 1, 2

ESTOP_NONE, ESTOP_GRASP_DRIFT = 0, 1
#: what each ``estop_reason`` code means (info arrays stay numeric; ``ZoneMonitor.estop_message`` has the numbers)
ESTOP_REASONS = ("", "end-effectors drifted apart while both grasp")


@dataclass(frozen=True)
class Zone:
    """One zone's limits: a slow-down zone within ``slow`` metres, a stop zone within ``stop`` metres."""

    slow: float = field(metadata=bounded(0.0, 5.0))
    stop: float = field(metadata=bounded(0.0, 5.0))
    slowdown_ratio: float = field(default=0.5, metadata=bounded(0.0, 1.0))


ZONE_NAMES = ("table", "bases", "grasp_drift")


def parse_zones(config: Any, path: str = "command_filters.zones") -> dict[str, Zone]:
    """The zones of a scenario table, checked: known names, numbers in range, the stop zone inside the
    slow-down zone (``stop <= slow`` for the distances; ``slow <= stop`` for the drift, which grows)."""
    if not isinstance(config, Mapping):
        raise ScenarioError(f"scenario key '{path}' must be a table, got {config!r}")
    zones = {}
    for name, table in config.items():
        if name not in ZONE_NAMES:
            raise ScenarioError(f"unknown scenario key '{path}.{name}'; allowed in [{path}]: {', '.join(ZONE_NAMES)}")
        for key in ("slow", "stop"):
            if isinstance(table, Mapping) and key not in table:
                raise ScenarioError(f"scenario key '{path}.{name}' needs '{key}' (metres)")
        zone = parse_table(Zone, dict(table) if isinstance(table, Mapping) else table, f"{path}.{name}")
        if name == "grasp_drift" and zone.stop < zone.slow:
            raise ScenarioError(
                f"scenario key '{path}.{name}.stop' = {zone.stop} would stop before the slow-down: a drift "
                f"grows, so allowed [{zone.slow}, 5.0] (slow = {zone.slow})"
            )
        if name != "grasp_drift" and zone.stop > zone.slow:
            raise ScenarioError(
                f"scenario key '{path}.{name}.stop' = {zone.stop} is beyond its slow-down zone: allowed "
                f"[0, {zone.slow}] (slow = {zone.slow})"
            )
        zones[name] = zone
    return zones


def _gap_to_rectangle(points: np.ndarray, half_extents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from 2-D ``points`` (..., 2) to an origin-centred rectangle, and the unit direction to it."""
    nearest = np.clip(points, -half_extents, half_extents)
    offset = nearest - points
    distance = np.linalg.norm(offset, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(distance[..., None] > 0.0, offset / distance[..., None], 0.0)
    return distance, direction


class ZoneMonitor:
    """The zones and the latched emergency stop for ``num_envs`` two-robot environments (see the module)."""

    def __init__(self, zones: Mapping[str, Zone], num_envs: int) -> None:
        self.zones = dict(zones)
        self.num_envs = int(num_envs)
        self.estop = np.zeros(self.num_envs, dtype=bool)
        self.estop_reason = np.zeros(self.num_envs, dtype=np.int64)
        self.estop_message = [""] * self.num_envs
        self.zone = np.zeros((self.num_envs, 2), dtype=np.int64)
        self._grasping = np.zeros(self.num_envs, dtype=bool)
        self._grasp_distance = np.zeros(self.num_envs)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the latched stop and the grasp reference where ``mask`` (N,) is True (everywhere if None)."""
        rows = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self.estop[rows] = False
        self.estop_reason[rows] = ESTOP_NONE
        for k in np.flatnonzero(rows):
            self.estop_message[k] = ""
        self.zone[rows] = ZONE_FREE
        self._grasping[rows] = False

    def __call__(
        self,
        command: np.ndarray,
        base_xy: np.ndarray,
        base_yaw: np.ndarray,
        ee_pos: np.ndarray,
        both_grasp: np.ndarray,
        table_half_extents: np.ndarray,
    ) -> np.ndarray:
        """The command (N, 2, 5) after the zones, from world base positions (N, 2, 2) and yaws (N, 2),
        end-effector positions (N, 2, 3), the team grasp flag (N,) and the table top's half extents (2,)."""
        out = np.array(command, dtype=np.float64, copy=True)
        factor = np.ones((self.num_envs, 2))
        stopped = np.zeros((self.num_envs, 2), dtype=bool)
        drift_zone = self.zones.get("grasp_drift")
        if drift_zone is not None:
            distance = np.linalg.norm(ee_pos[:, 0] - ee_pos[:, 1], axis=-1)
            started = both_grasp & ~self._grasping
            self._grasp_distance[started] = distance[started]
            self._grasping = np.asarray(both_grasp, dtype=bool).copy()
            drift = np.where(self._grasping, distance - self._grasp_distance, 0.0)
            latch = self._grasping & (drift > drift_zone.stop) & ~self.estop
            for k in np.flatnonzero(latch):
                self.estop_reason[k] = ESTOP_GRASP_DRIFT
                self.estop_message[k] = (
                    f"end-effectors drifted {drift[k]:.3f} m apart while both grasp (stop at {drift_zone.stop:g} m)"
                )
            self.estop |= latch
            slow = self._grasping & (drift > drift_zone.slow)
            out[slow] *= drift_zone.slowdown_ratio
            factor[slow] = drift_zone.slowdown_ratio
        # base velocity in the world frame: the command's (vx, vy) is in each base's own frame
        c, s = np.cos(base_yaw), np.sin(base_yaw)
        velocity = np.stack([c * out[..., 0] - s * out[..., 1], s * out[..., 0] + c * out[..., 1]], axis=-1)
        base_factor = np.ones((self.num_envs, 2))
        obstacles = []
        if "table" in self.zones:
            gap, direction = _gap_to_rectangle(base_xy, np.asarray(table_half_extents, dtype=float))
            obstacles.append((self.zones["table"], gap - BASE_RADIUS, direction))
        if "bases" in self.zones:
            offset = base_xy[:, ::-1] - base_xy
            distance = np.linalg.norm(offset, axis=-1)
            with np.errstate(invalid="ignore", divide="ignore"):
                direction = np.where(distance[..., None] > 0.0, offset / distance[..., None], 0.0)
            obstacles.append((self.zones["bases"], distance - 2.0 * BASE_RADIUS, direction))
        for zone, gap, direction in obstacles:
            approaching = (np.sum(velocity * direction, axis=-1) > 0.0) | ~(np.abs(direction).sum(axis=-1) > 0.0)
            zone_factor = np.where(gap <= zone.stop, 0.0, np.where(gap <= zone.slow, zone.slowdown_ratio, 1.0))
            base_factor = np.minimum(base_factor, np.where(approaching, zone_factor, 1.0))
        out[..., :2] *= base_factor[..., None]
        stopped |= base_factor == 0.0
        factor = np.minimum(factor, base_factor)
        out[self.estop] = 0.0
        stopped[self.estop] = True
        self.zone = np.where(stopped, ZONE_STOP, np.where(factor < 1.0, ZONE_SLOW, ZONE_FREE))
        return out
