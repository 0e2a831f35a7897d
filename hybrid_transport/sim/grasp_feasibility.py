r"""Grasp feasibility: the friction an object's two-robot grasp needs, from its geometry and the grip force.

Each robot pinches its grasp point between two flat, vertical finger pads that close along the object
frame's y axis (hand pointing down). A pad spans :data:`PAD_HALF_HEIGHT` above and below the
end-effector site, which sits at the grasp point. The pad touches the object's cross-section at the
grasp point where it is widest within that band, and the contact's normal is

* horizontal where the widest point is a vertical face or a corner inside the band (the pad's own face
  is the contact surface), and
* the object face's normal where the band's edge cuts a sloped face (the pad's edge rests on the face),
  tilted by :math:`\theta` from the horizontal. :math:`\theta > 0` when the face narrows upwards (a
  triangle's flank, the upper half of a round bar): squeezing then pushes the object down.

With squeeze force :math:`F` per pad (the pad is driven along y) and Coulomb friction :math:`\mu =
\tan\varphi`, the largest upward force one pad can give is :math:`F \tan(\varphi - \theta)` (force balance
of the pad on the inclined contact, friction at its limit), so robot :math:`i`, carrying the share
:math:`W_i` of the weight, holds the object when

.. math::

    F \tan(\varphi - \theta_l) + F \tan(\varphi - \theta_r) \ge W_i,
    \qquad\text{for equal tilts}\quad \mu \ge \tan\bigl(\theta + \arctan\tfrac{W_i}{2F}\bigr).

The weight shares follow from the lever rule about the object's centre of mass :math:`x_c` (uniform
density over its pieces, as the simulation uses): :math:`W_0 = m g (x_1 - x_c)/(x_1 - x_0)`,
:math:`W_1 = m g - W_0`. A vertical acceleration :math:`a` of the lift scales both by :math:`1 + a/g`.
Torques about the grasp line (a centre of mass beside it) are resisted by the pads' normal-force
distribution and are not part of this test.

The grip force is the HSR's: its hand takes a grasp effort of at most 1 N m on the hand motor, which
``hsrb_interface`` converts to fingertip force through a 0.07 m moment arm, i.e. about 14.3 N
(:data:`HSR_MAX_GRIP_FORCE`, the gripper actuator's gear in ``models/hsr/hsr.xml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

from hybrid_transport.sim.object_catalog import ObjectSpec

GRAVITY = 9.81
#: N per pad: 1 N m of grasp effort over the 0.07 m moment arm of the HSR hand (hsrb_interface)
HSR_MAX_GRIP_FORCE = 1.0 / 0.07
#: m: the pads reach this far above and below the end-effector site (models/hsr/hsr.xml, hand_*_pad)
PAD_HALF_HEIGHT = 0.025
#: m: half the pads' length along the object's long axis
PAD_HALF_LENGTH = 0.015
#: the paper's ranges (mass kg, friction)
MASS_RANGE = (0.2, 1.0)
FRICTION_RANGE = (0.5, 1.0)


@dataclass(frozen=True)
class PadContact:
    """Where one pad touches the cross-section: ``y`` (m, signed, object frame), ``z`` (m), ``tilt`` (rad)."""

    y: float
    z: float
    tilt: float


def cross_section(spec: ObjectSpec, x: float) -> list[np.ndarray]:
    """The convex pieces' outlines (each (k, 2) in (y, z), counter-clockwise) that the pads meet at ``x``.

    A piece counts when its x-range overlaps the pad's length about ``x``; its outline is the convex hull
    of its points projected on the y-z plane (exact for the catalog's prisms and boxes, which are
    extruded along x).
    """
    outlines = []
    for piece in spec.pieces:
        points = piece.surface_points()
        if points[:, 0].max() < x - PAD_HALF_LENGTH or points[:, 0].min() > x + PAD_HALF_LENGTH:
            continue
        yz = points[:, 1:]
        hull = ConvexHull(yz)
        outlines.append(yz[hull.vertices])
    return outlines


def _extreme_y(outline: np.ndarray, z: np.ndarray, side: float) -> np.ndarray:
    """side * y of the outline's outermost point on the ``side`` (+1: +y) at each height ``z`` (-inf off it)."""
    best = np.full(z.shape, -np.inf)
    nxt = np.roll(outline, -1, axis=0)
    for (y0, z0), (y1, z1) in zip(outline, nxt):
        lo, hi = min(z0, z1), max(z0, z1)
        inside = (z >= lo) & (z <= hi)
        if hi - lo < 1e-12:
            y = np.where(inside, max(side * y0, side * y1), -np.inf)
        else:
            y = np.where(inside, side * (y0 + (y1 - y0) * (z - z0) / (z1 - z0)), -np.inf)
        best = np.maximum(best, y)
    return best


def pad_contacts(spec: ObjectSpec, grasp_point: np.ndarray, samples: int = 401) -> tuple[PadContact, PadContact]:
    """The contacts of the -y and the +y pad at ``grasp_point`` (object frame).

    Raises:
        ValueError: no piece of the object lies between the pads there.
    """
    x, _, zg = (float(v) for v in grasp_point)
    outlines = cross_section(spec, x)
    if not outlines:
        raise ValueError(f"object {spec.name!r}: nothing between the pads at x = {x}")
    z = np.linspace(zg - PAD_HALF_HEIGHT, zg + PAD_HALF_HEIGHT, samples)
    dz = z[1] - z[0]
    contacts = []
    for side in (-1.0, 1.0):
        reach = np.max([_extreme_y(outline, z, side) for outline in outlines], axis=0)
        k = int(np.argmax(reach))
        if not np.isfinite(reach[k]):
            raise ValueError(f"object {spec.name!r}: the pads' band at z = {zg} misses the object at x = {x}")
        tilt = 0.0
        if k == 0 and np.isfinite(reach[1]) and reach[1] < reach[0] - 1e-12:
            tilt = math.atan((reach[0] - reach[1]) / dz)  # narrows upwards from the band's bottom edge
        elif k == samples - 1 and np.isfinite(reach[-2]) and reach[-2] < reach[-1] - 1e-12:
            tilt = -math.atan((reach[-1] - reach[-2]) / dz)  # still widening at the band's top edge
        contacts.append(PadContact(y=side * float(reach[k]), z=float(z[k]), tilt=tilt))
    return contacts[0], contacts[1]


def weight_shares(spec: ObjectSpec, center_of_mass_x: float) -> np.ndarray:
    """Fractions of the weight robot 0 and robot 1 carry (lever rule about the centre of mass)."""
    x0, x1 = spec.grasp_points[0, 0], spec.grasp_points[1, 0]
    share0 = (x1 - center_of_mass_x) / (x1 - x0)
    return np.array([share0, 1.0 - share0])


def required_friction(load: float, grip_force: float, tilts: tuple[float, float]) -> float:
    r"""Least :math:`\mu` with :math:`F\tan(\varphi-\theta_l) + F\tan(\varphi-\theta_r) \ge W` (``inf`` if none
    below :math:`\varphi = 89^\circ`; 0 if the geometry alone holds the load): in closed form for equal tilts,
    by bisection on :math:`\varphi` otherwise."""
    if load <= 0.0:
        return 0.0
    if tilts[0] == tilts[1]:  # equal tilts (every symmetric section): the module doc's closed form
        phi = tilts[0] + math.atan(load / (2.0 * grip_force))
        if phi > math.radians(89.0):
            return math.inf
        return math.tan(phi) if phi > 0.0 else 0.0

    def lift(phi: float) -> float:
        return grip_force * sum(math.tan(phi - t) for t in tilts) - load

    lo, hi = -math.pi / 2 + max(tilts) + 1e-9, math.radians(89.0)
    hi = min(hi, min(tilts) + math.pi / 2 - 1e-9)
    if lift(hi) < 0.0:
        return math.inf
    if lift(max(lo, 0.0)) >= 0.0:
        return 0.0
    lo = max(lo, 0.0)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if lift(mid) < 0.0 else (lo, mid)
    return math.tan(hi)


def required_grip_force(load: float, friction: float, tilts: tuple[float, float]) -> float:
    r"""Least squeeze :math:`F` per pad with :math:`F\tan(\varphi-\theta_l) + F\tan(\varphi-\theta_r) \ge W`
    (``inf`` when friction cannot hold the load at any force: a flank steeper than the friction angle)."""
    phi = math.atan(friction)
    lift_per_newton = sum(math.tan(phi - t) for t in tilts)
    if load <= 0.0:
        return 0.0
    return load / lift_per_newton if lift_per_newton > 0.0 else math.inf


@dataclass(frozen=True)
class GraspFeasibility:
    """One object's grasp over the paper's (mass, friction) box at one grip force."""

    name: str
    grip_force: float
    weight_shares: tuple[float, float]
    contacts: tuple[tuple[PadContact, PadContact], tuple[PadContact, PadContact]]
    masses: np.ndarray
    mu_min: np.ndarray  # (len(masses),): friction the harder-loaded robot needs at each mass
    feasible_share: float

    def as_dict(self) -> dict:
        return {
            "grip_force_n": self.grip_force,
            "mu_min": float(self.mu_min.max()),
            "mu_min_by_mass": {f"{m:.2f}": float(mu) for m, mu in zip(self.masses, self.mu_min)},
            "feasible_share": self.feasible_share,
            "weight_shares": list(self.weight_shares),
            "pad_tilt_deg": [[math.degrees(c.tilt) for c in pair] for pair in self.contacts],
        }


def grasp_feasibility(
    spec: ObjectSpec,
    center_of_mass_x: float,
    grip_force: float = HSR_MAX_GRIP_FORCE,
    *,
    mass_range: tuple[float, float] = MASS_RANGE,
    friction_range: tuple[float, float] = FRICTION_RANGE,
    lift_acceleration: float = 0.0,
    samples: int = 81,
) -> GraspFeasibility:
    """The friction ``spec``'s grasp needs over ``mass_range`` and the share of the uniform (mass, friction)
    box in which both robots hold it (see the module docstring)."""
    if not grip_force > 0.0:
        raise ValueError(f"grip_force must be > 0, got {grip_force}")
    contacts = tuple(pad_contacts(spec, point) for point in spec.grasp_points)
    shares = weight_shares(spec, center_of_mass_x)
    masses = np.linspace(*mass_range, samples)
    g = GRAVITY + lift_acceleration
    mu_min = np.array([
        max(required_friction(m * g * share, grip_force, (pair[0].tilt, pair[1].tilt))
            for share, pair in zip(shares, contacts))
        for m in masses
    ])
    lo, hi = friction_range
    held = np.clip((hi - np.maximum(mu_min, lo)) / (hi - lo), 0.0, 1.0) if hi > lo else (mu_min <= lo).astype(float)
    return GraspFeasibility(
        name=spec.name,
        grip_force=float(grip_force),
        weight_shares=(float(shares[0]), float(shares[1])),
        contacts=contacts,  # type: ignore[arg-type]
        masses=masses,
        mu_min=mu_min,
        feasible_share=float(np.mean(held)),
    )
