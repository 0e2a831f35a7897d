"""A procedural object family for training: parametric members drawn per episode, never an evaluation object.

Three training shapes are three points: no mapping from geometry to "where and how to hold it" can be learned from
them. The family replaces them with a continuous set of objects, built from boxes and round bars so that every
instance is a resize of a few primitive geoms (:mod:`hybrid_transport.sim.scene` keeps a fixed set of *slot* geoms
in the object body and writes each instance's sizes, poses and inertia at reset, as it writes mass and friction;
meshes cannot be resized after compilation, so a section that narrows upwards is built from two leaning boxes).

Members (lengths in m; the object frame as the catalog's: x along the long axis, z up, the main bar centred at the
origin). Each draws its parameters uniformly from :class:`FamilySettings`' ranges:

==================  ===========================================================================================
``bar``             box ``length x width x height`` (the paper's bar, the short and thick bars' kin)
``round_bar``       cylinder along x, ``length``, ``radius`` (the paper's cylinder)
``handled_board``   a body ``body_length x body_width x thickness`` wider than the gripper opens, with a
                    ``handle_length x handle_width`` handle of the same thickness at each end (the paper's board)
``l_shape``         a bar with a leg ``leg_length`` long (along +y, from the bar's side) and ``leg_width`` wide
                    (along x), flush with the bar's end on ``side`` (-1: the -x end, +1: the +x end)
``t_shape``         a bar with a cross-piece ``cross_width`` long (along y, centred) and ``cross_thickness`` wide,
                    flush with one end (``ends = 1``, on ``side``) or both (``ends = 2``: a flanged bar)
``tapered_bar``     two walls ``length x wall x height`` leaning together (an A-frame), each turned
                    ``flank_deg`` about x so that their centre lines meet at the top: a section that narrows
                    upwards, whose outer flanks stand ``flank_deg`` from vertical (the prisms' tilted flanks)
==================  ===========================================================================================

Every member may carry a ballast: a share ``ballast`` of the mass as a point at ``ballast_x`` times the main bar's
half length along x, which moves the centre of mass off the geometric centre (an object's contents, a tool's
head); its inertia is the shell's (uniform density over the pieces) plus the point's.

Grasp points, by the catalog's rules (:func:`hybrid_transport.sim.object_catalog.geometry_violations`): on the
centre line (y = 0), :data:`GRASP_INSET` inside the graspable section's end on each side (the bar's end, or the
inner face of a leg or a cross-piece; a board's handle at its centre), at height ``max(0, lowest +`` 
:data:`GRASP_HEIGHT_ABOVE_LOWEST` ``)`` so that the pads clear the table by 1 mm more than the catalog's minimum.
A tapered bar rests on its walls' inner bottom edges, and its flanks begin at the outer ones,
``wall sin(flank)`` higher: its grasp height puts the pads' lower edge :data:`TAPER_FLANK_MARGIN` above them, so
that the pads meet the tilted flanks (as they meet a triangle's) rather than the walls' bottom corners.
An instance is used only if it passes the catalog's rules and :func:`grasp_feasibility` holds it over the
scenario's (mass, friction) box in at least :data:`MIN_FEASIBLE_SHARE` of it at the HSR's grip force, as every
shipped object does.

Exclusion of the evaluation objects. No instance may be an evaluation object (the paper's unseen six, the
real-robot two, any object of the scenario's ``exclude`` list). Whether two objects are "the same" is measured on a
type-agnostic description of their geometry, :func:`shape_signature`, computed from the pieces alone (so that a
round bar is compared with the octagon and a plain bar with the L bar)::

    s = (length, width and height of the section at each grasp point, the section's fill (its area over
         width x height: 1 for a rectangle, pi/4 for a circle, 3/4 for a hexagon), each grasp point's |x|,
         the object's y-extent and the y-centre of its bounding box)

An instance is excluded when ``max_k |s_k - s_k(e)| / scale_k <= margin`` for some evaluation object e
(:data:`SIGNATURE_SCALES`, ``margin`` from the settings, default 1): within 5 cm in length and grasp offsets, 1 cm
in section, 0.1 in fill and 2 cm in y-extent and asymmetry of it all at once. Draws are rejected and redrawn.

The paper's three seen shapes are members: their pieces are reproduced exactly (the cylinder's grasp height is
2 mm lower than the catalog's, by the rule above), see :data:`SEEN_AS_MEMBERS`.

Instances are drawn into a pool when the environment is built (``pool_size`` instances from the scenario's seed,
each passing the checks above, which take milliseconds), and each episode picks one from the pool with its
environment's generator, as it draws mass and friction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType

import mujoco
import numpy as np

from hybrid_transport.sim.grasp_feasibility import FRICTION_RANGE, MASS_RANGE, cross_section, grasp_feasibility
from hybrid_transport.sim.object_catalog import (
    PAD_CLEARANCE,
    PAD_HALF_HEIGHT,
    CatalogError,
    ObjectSpec,
    Piece,
    parse_object,
)
from hybrid_transport.sim.quaternions import quat_to_matrix

#: m: each grasp point lies this far inside the end of the section it holds (the catalog's bar and cylinder)
GRASP_INSET = 0.05
#: m: a grasp point's height above the object's lowest point (the catalog's 0.027 plus 1 mm)
GRASP_HEIGHT_ABOVE_LOWEST = PAD_CLEARANCE + 0.001
#: an instance must be liftable in at least this share of the (mass, friction) box (as every catalog object)
MIN_FEASIBLE_SHARE = 0.95
#: m: a tapered bar's pads reach this far above the bottom of its flanks (module doc)
TAPER_FLANK_MARGIN = 0.002
#: the largest number of box and of cylinder pieces a member has: the scene's slot geoms
MAX_BOX_PIECES = 5
MAX_CYLINDER_PIECES = 1

#: parameter ranges of each member (m, or as named); ``side`` and ``ends`` are drawn as integers
DEFAULT_RANGES: MappingProxyType[str, MappingProxyType[str, tuple[float, float]]] = MappingProxyType({
    "bar": MappingProxyType({"length": (0.24, 0.80), "width": (0.03, 0.10), "height": (0.03, 0.08)}),
    "round_bar": MappingProxyType({"length": (0.24, 0.80), "radius": (0.016, 0.04)}),
    "handled_board": MappingProxyType({
        "body_length": (0.30, 0.70), "body_width": (0.15, 0.30), "thickness": (0.03, 0.06),
        "handle_length": (0.08, 0.14), "handle_width": (0.04, 0.10),
    }),
    "l_shape": MappingProxyType({
        "length": (0.40, 0.80), "width": (0.03, 0.06), "height": (0.03, 0.06),
        "leg_length": (0.10, 0.25), "leg_width": (0.03, 0.08), "side": (-1, 1),
    }),
    "t_shape": MappingProxyType({
        "length": (0.40, 0.80), "width": (0.03, 0.06), "height": (0.03, 0.06),
        "cross_width": (0.15, 0.30), "cross_thickness": (0.03, 0.08), "ends": (1, 2), "side": (-1, 1),
    }),
    "tapered_bar": MappingProxyType({
        "length": (0.30, 0.80), "wall": (0.015, 0.03), "height": (0.05, 0.08), "flank_deg": (5.0, 20.0),
    }),
})
MEMBERS = tuple(DEFAULT_RANGES)
#: the ballast every member may carry: share of the mass, position along x in units of the main half length
DEFAULT_BALLAST = MappingProxyType({"ballast": (0.0, 0.3), "ballast_x": (-0.8, 0.8)})
_INTEGER_PARAMETERS = ("side", "ends")
#: the pool's random stream beside its seed
_POOL_STREAM = 7919

#: scales of :func:`shape_signature`'s components (module doc)
SIGNATURE_SCALES = np.array([0.05, 0.01, 0.01, 0.01, 0.01, 0.1, 0.1, 0.05, 0.05, 0.02, 0.02])
SIGNATURE_NAMES = ("length", "width_0", "width_1", "height_0", "height_1", "fill_0", "fill_1",
                   "grasp_x_0", "grasp_x_1", "y_extent", "y_centre")

#: the paper's seen shapes as members (member, parameters without ballast)
SEEN_AS_MEMBERS = MappingProxyType({
    "bar": ("bar", {"length": 0.6, "width": 0.04, "height": 0.04}),
    "cylinder": ("round_bar", {"length": 0.40, "radius": 0.022}),
    "board": ("handled_board", {"body_length": 0.6, "body_width": 0.16, "thickness": 0.04,
                                "handle_length": 0.1, "handle_width": 0.06}),
})


@dataclass(frozen=True)
class FamilySettings:
    """What the family draws from: member weights, parameter ranges, the exclusion, the pool."""

    #: relative weight of each member (0 leaves it out)
    weights: tuple[tuple[str, float], ...] = tuple((name, 1.0) for name in MEMBERS)
    #: per member, ranges that replace :data:`DEFAULT_RANGES`' (same keys)
    ranges: tuple[tuple[str, tuple[tuple[str, tuple[float, float]], ...]], ...] = ()
    #: the ballast's ranges (share of the mass, position in units of the main half length)
    ballast: tuple[float, float] = DEFAULT_BALLAST["ballast"]
    ballast_x: tuple[float, float] = DEFAULT_BALLAST["ballast_x"]
    #: the exclusion margin, in units of :data:`SIGNATURE_SCALES`
    margin: float = 1.0
    #: instances drawn when an environment is built; each episode picks one
    pool_size: int = 512
    #: the (mass, friction) box the feasibility check holds each instance to
    mass_range: tuple[float, float] = MASS_RANGE
    friction_range: tuple[float, float] = FRICTION_RANGE

    def __post_init__(self) -> None:
        names = [name for name, _ in self.weights]
        unknown = sorted(set(names) - set(MEMBERS))
        if unknown:
            raise ValueError(f"family weights name unknown member '{unknown[0]}'; allowed: {', '.join(MEMBERS)}")
        if any(weight < 0 or not math.isfinite(weight) for _, weight in self.weights) or \
                sum(weight for _, weight in self.weights) <= 0:
            raise ValueError(f"family weights must be finite, >= 0 and not all 0, got {dict(self.weights)}")
        for member, table in self.ranges:
            if member not in DEFAULT_RANGES:
                raise ValueError(f"family ranges name unknown member '{member}'; allowed: {', '.join(MEMBERS)}")
            for key, (low, high) in table:
                if key not in DEFAULT_RANGES[member]:
                    raise ValueError(f"family ranges.{member}: unknown parameter '{key}'; allowed: "
                                     f"{', '.join(DEFAULT_RANGES[member])}")
                if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                    raise ValueError(f"family ranges.{member}.{key} must be finite with low <= high, "
                                     f"got {(low, high)}")
        if not 0.0 <= self.ballast[0] <= self.ballast[1] < 1.0:
            raise ValueError(f"family ballast must satisfy 0 <= low <= high < 1, got {self.ballast}")
        if not -1.0 <= self.ballast_x[0] <= self.ballast_x[1] <= 1.0:
            raise ValueError(f"family ballast_x must lie in [-1, 1] with low <= high, got {self.ballast_x}")
        if not self.margin >= 0.0:
            raise ValueError(f"family margin must be >= 0, got {self.margin}")
        if self.pool_size < 1:
            raise ValueError(f"family pool_size must be >= 1, got {self.pool_size}")

    def member_ranges(self, member: str) -> dict[str, tuple[float, float]]:
        ranges = dict(DEFAULT_RANGES[member])
        ranges.update(dict(dict(self.ranges).get(member, ())))
        return ranges


@dataclass(frozen=True)
class FamilyInstance:
    """One drawn object: its member, parameters, catalog-style spec and unit-mass inertia (principal axes)."""

    member: str
    params: dict[str, float]
    spec: ObjectSpec
    unit_inertia: np.ndarray
    inertial_pos: np.ndarray
    inertial_quat: np.ndarray
    signature: np.ndarray = field(repr=False)


def _box(size: tuple[float, float, float], pos: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> dict:
    return {"type": "box", "size": [float(v) for v in size], "pos": [float(v) for v in pos]}


def _grasp_height(height: float) -> float:
    """The rule of the module doc for a section ``height`` tall centred on z = 0."""
    return max(0.0, -height / 2 + GRASP_HEIGHT_ABOVE_LOWEST)


def member_table(member: str, p: dict[str, float]) -> dict:
    """The catalog entry (as :func:`parse_object` reads it) of ``member`` with parameters ``p`` (module doc)."""
    if member == "bar":
        half = p["length"] / 2
        pieces = [_box((p["length"], p["width"], p["height"]))]
        grasp_x, z = (half - GRASP_INSET, half - GRASP_INSET), _grasp_height(p["height"])
    elif member == "round_bar":
        half = p["length"] / 2
        pieces = [{"type": "cylinder", "radius": float(p["radius"]), "length": float(p["length"]), "axis": "x"}]
        grasp_x, z = (half - GRASP_INSET, half - GRASP_INSET), _grasp_height(2 * p["radius"])
    elif member == "handled_board":
        body_half, handle = p["body_length"] / 2, p["handle_length"]
        centre = body_half + handle / 2
        size = (handle, p["handle_width"], p["thickness"])
        pieces = [_box((p["body_length"], p["body_width"], p["thickness"])),
                  _box(size, (-centre, 0.0, 0.0)), _box(size, (centre, 0.0, 0.0))]
        grasp_x, z = (centre, centre), _grasp_height(p["thickness"])
    elif member in ("l_shape", "t_shape"):
        half, side = p["length"] / 2, int(p["side"])
        pieces = [_box((p["length"], p["width"], p["height"]))]
        if member == "l_shape":
            thickness = p["leg_width"]
            leg_y = p["width"] / 2 + p["leg_length"] / 2
            pieces.append(_box((thickness, p["leg_length"], p["height"]), (side * (half - thickness / 2), leg_y, 0.0)))
            sides = (side,)
        else:
            thickness = p["cross_thickness"]
            sides = (side,) if int(p["ends"]) == 1 else (-1, 1)
            # the cross-piece's middle part overlaps the bar: it is split into two wings beside it (disjoint pieces)
            wing = (p["cross_width"] - p["width"]) / 2
            for s in sides:
                for y_sign in (-1.0, 1.0):
                    pieces.append(_box((thickness, wing, p["height"]),
                                       (s * (half - thickness / 2), y_sign * (p["width"] / 2 + wing / 2), 0.0)))
        # on a side with a leg or cross-piece, the grasp goes inside its inner face
        reach = {s: half - (thickness if s in sides else 0.0) - GRASP_INSET for s in (-1, 1)}
        grasp_x, z = (reach[-1], reach[1]), _grasp_height(p["height"])
    elif member == "tapered_bar":
        half, wall, height = p["length"] / 2, p["wall"], p["height"]
        flank = math.radians(p["flank_deg"])
        # a wall on side s turned by s * flank about x leans its top towards y = 0; its centre line's top
        # (local (0, height / 2)) lands on the centre plane; the whole section is symmetric about z = 0
        centre_y = height / 2 * math.sin(flank)
        pieces = [dict(_box((p["length"], wall, height), (0.0, s * centre_y, 0.0)), euler=[s * flank, 0.0, 0.0])
                  for s in (-1.0, 1.0)]
        outer_bottom_z = wall / 2 * math.sin(flank) - height / 2 * math.cos(flank)
        grasp_x = (half - GRASP_INSET, half - GRASP_INSET)
        z = outer_bottom_z + PAD_HALF_HEIGHT + TAPER_FLANK_MARGIN
    else:
        raise ValueError(f"unknown family member '{member}'; allowed: {', '.join(MEMBERS)}")
    return {
        "split": "extra",
        "description": f"procedural {member}",
        "grasp_points": [[-grasp_x[0], 0.0, z], [grasp_x[1], 0.0, z]],
        "pieces": pieces,
    }


def _piece_inertia(piece: Piece, density_mass: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre and inertia tensor about the centre (object frame) of one piece of the given mass."""
    rot = quat_to_matrix(piece.quat)
    if piece.kind == "box":
        a, b, c = 2 * piece.mujoco_size
        local = density_mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    elif piece.kind == "cylinder":
        radius, half_length = piece.mujoco_size[:2]
        length = 2 * half_length
        lateral = density_mass * (3 * radius * radius + length * length) / 12
        local = np.diag([lateral, lateral, density_mass * radius * radius / 2])  # about its own z axis
    else:
        raise ValueError(f"family pieces are boxes and cylinders, got a {piece.kind}")
    return density_mass, piece.pos.copy(), rot @ local @ rot.T


def _piece_volume(piece: Piece) -> float:
    if piece.kind == "box":
        return float(np.prod(2 * piece.mujoco_size))
    radius, half_length = piece.mujoco_size[:2]
    return float(math.pi * radius * radius * 2 * half_length)


def mass_properties(spec: ObjectSpec, ballast: float = 0.0, ballast_pos: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Principal inertia, centre of mass and principal-axes quaternion of a 1 kg instance.

    The shell (mass :math:`1 - \beta`) is spread uniformly over the pieces by volume (as MuJoCo does when it
    compiles geoms of one density); the ballast (mass :math:`\beta`) is a point at ``ballast_pos``. About the
    centre of mass :math:`c = \sum_k m_k c_k`, :math:`I = \sum_k R_k I_k R_k^T + m_k (|r_k|^2 E - r_k r_k^T)` with
    :math:`r_k = c_k - c` (the point adds only the second term); :math:`I = Q \operatorname{diag}(\lambda) Q^T`
    gives ``body_inertia`` :math:`\lambda` and ``body_iquat`` :math:`Q` (a right-handed frame)."""
    volumes = np.array([_piece_volume(piece) for piece in spec.pieces])
    masses = (1.0 - ballast) * volumes / volumes.sum()
    parts = [_piece_inertia(piece, m) for piece, m in zip(spec.pieces, masses)]
    if ballast > 0.0:
        parts.append((ballast, np.asarray(ballast_pos, dtype=float), np.zeros((3, 3))))
    centre = sum(m * c for m, c, _ in parts)
    inertia = np.zeros((3, 3))
    for m, c, tensor in parts:
        r = c - centre
        inertia += tensor + m * (r @ r * np.eye(3) - np.outer(r, r))
    values, vectors = np.linalg.eigh(inertia)
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, vectors.ravel())
    return values, centre, quat


def shape_signature(spec: ObjectSpec) -> np.ndarray:
    """The type-agnostic description of the module doc, in the order of :data:`SIGNATURE_NAMES`."""
    lowest, highest = spec.bounds()
    widths, heights, fills = [], [], []
    for point in spec.grasp_points:
        outlines = cross_section(spec, float(point[0]))
        points = np.vstack(outlines)
        width = float(np.ptp(points[:, 0]))
        height = float(np.ptp(points[:, 1]))
        area = sum(_polygon_area(outline) for outline in outlines)
        widths.append(width)
        heights.append(height)
        fills.append(area / (width * height) if width * height > 0 else 0.0)
    return np.array([
        highest[0] - lowest[0], *widths, *heights, *fills,
        abs(float(spec.grasp_points[0, 0])), abs(float(spec.grasp_points[1, 0])),
        highest[1] - lowest[1], (highest[1] + lowest[1]) / 2,
    ])


def _polygon_area(outline: np.ndarray) -> float:
    y, z = outline[:, 0], outline[:, 1]
    return float(abs(np.dot(y, np.roll(z, -1)) - np.dot(z, np.roll(y, -1))) / 2)


def signature_distance(a: np.ndarray, b: np.ndarray) -> float:
    """``max_k |a_k - b_k| / scale_k``: below the margin, two objects count as the same (module doc)."""
    return float(np.max(np.abs(a - b) / SIGNATURE_SCALES))


def build_instance(member: str, params: dict[str, float], name: str = "family") -> FamilyInstance:
    """The instance of ``member`` with ``params`` (ballast keys optional); CatalogError if a grasp rule breaks."""
    table = member_table(member, params)
    spec = parse_object(name, table)
    ballast = float(params.get("ballast", 0.0))
    half = float(spec.pieces[0].mujoco_size[0] if spec.pieces[0].kind == "box" else spec.pieces[0].mujoco_size[1])
    ballast_pos = np.array([float(params.get("ballast_x", 0.0)) * half, 0.0, 0.0])
    inertia, centre, quat = mass_properties(spec, ballast, ballast_pos)
    return FamilyInstance(member, dict(params), spec, inertia, centre, quat, shape_signature(spec))


class ObjectFamily:
    """Draws valid, non-excluded instances (module doc) for the given evaluation objects."""

    def __init__(self, settings: FamilySettings, excluded: dict[str, ObjectSpec]) -> None:
        self.settings = settings
        self.excluded = {name: shape_signature(spec) for name, spec in excluded.items()}
        names = [name for name, weight in settings.weights if weight > 0]
        weights = np.array([weight for _, weight in settings.weights if weight > 0])
        self._members = names
        self._probabilities = weights / weights.sum()

    def nearest_excluded(self, instance: FamilyInstance) -> tuple[str, float]:
        """The evaluation object nearest to ``instance`` and its :func:`signature_distance`."""
        if not self.excluded:
            return "", math.inf
        distances = {name: signature_distance(instance.signature, s) for name, s in self.excluded.items()}
        name = min(distances, key=distances.__getitem__)
        return name, distances[name]

    def rejection(self, instance: FamilyInstance) -> str | None:
        """Why ``instance`` may not be used (excluded, or not liftable), or None."""
        name, distance = self.nearest_excluded(instance)
        if distance <= self.settings.margin:
            return f"within {distance:.2f} of evaluation object '{name}'"
        feasibility = grasp_feasibility(instance.spec, float(instance.inertial_pos[0]),
                                        mass_range=self.settings.mass_range,
                                        friction_range=self.settings.friction_range)
        if feasibility.feasible_share < MIN_FEASIBLE_SHARE:
            return f"liftable in {feasibility.feasible_share:.2f} of the (mass, friction) box"
        return None

    def draw_params(self, rng: np.random.Generator) -> tuple[str, dict[str, float]]:
        member = self._members[int(rng.choice(len(self._members), p=self._probabilities))]
        params: dict[str, float] = {}
        for key, (low, high) in self.settings.member_ranges(member).items():
            if key in _INTEGER_PARAMETERS:
                choices = [v for v in range(int(low), int(high) + 1) if not (key == "side" and v == 0)]
                params[key] = float(choices[int(rng.integers(len(choices)))])
            else:
                params[key] = float(rng.uniform(low, high))
        params["ballast"] = float(rng.uniform(*self.settings.ballast))
        params["ballast_x"] = float(rng.uniform(*self.settings.ballast_x))
        return member, params

    def draw(self, rng: np.random.Generator, max_tries: int = 1000) -> FamilyInstance:
        """One instance that passes every check; RuntimeError after ``max_tries`` rejected draws."""
        rejected = {"grasp rules": 0, "excluded or not liftable": 0}
        for _ in range(max_tries):
            member, params = self.draw_params(rng)
            try:
                instance = build_instance(member, params)
            except CatalogError:
                rejected["grasp rules"] += 1
                continue
            if self.rejection(instance) is None:
                return instance
            rejected["excluded or not liftable"] += 1
        raise RuntimeError(f"the object family drew no usable instance in {max_tries} tries (rejected: {rejected}); "
                           "widen its ranges or lower its margin")

    def pool(self, rng: np.random.Generator) -> list[FamilyInstance]:
        """``settings.pool_size`` instances (the environment's pool, module doc)."""
        return [self.draw(rng) for _ in range(self.settings.pool_size)]


_POOLS: dict[tuple, tuple[FamilyInstance, ...]] = {}


def family_pool(settings: FamilySettings, excluded: dict[str, ObjectSpec], seed: int) -> tuple[FamilyInstance, ...]:
    """The pool of ``settings`` drawn from ``seed`` (:meth:`ObjectFamily.pool`), kept per process: the training
    environment, the expert-start recording and the evaluations of one run share it instead of drawing it again."""
    family = ObjectFamily(settings, excluded)
    key = (settings, seed, tuple((name, signature.tobytes()) for name, signature in sorted(family.excluded.items())))
    if key not in _POOLS:
        _POOLS[key] = tuple(family.pool(np.random.default_rng([seed, _POOL_STREAM])))
    return _POOLS[key]
