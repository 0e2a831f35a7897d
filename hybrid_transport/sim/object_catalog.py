"""The object catalog: transportable objects described as data (``models/objects.toml``).

An object is a union of convex pieces in its own frame (x along the long axis, z up,
origin at the geometric centre) plus the two grasp points the robots go for. Concave
objects (the L bar, the frame) are unions of several convex pieces. Prism-like pieces
are turned into convex meshes at load time, so a user adds an object by writing a TOML
table, never code. See the header of ``models/objects.toml`` for the piece types.

Every piece's local frame is the centre of its bounding box. For the extruded pieces
(``regular_prism``, ``semi_ellipse``, ``polygon_prism``) the cross-section lies in the
local y-z plane and the extrusion runs along local x from ``-length/2`` to ``+length/2``.

Every object is held to the grasp geometry the robots need (:func:`geometry_violations`, checked by
:func:`parse_object`, so for the shipped catalog, another catalog file and a scenario's inline objects
alike): each grasp point lies inside the object, the object's width along y (the fingers' closing axis)
between the finger pads at each grasp point fits the gripper's opening, and each grasp point is high enough
above the object's lowest point that the pads clear the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull

from hybrid_transport.config.schema import check_name, read_toml
from hybrid_transport.paths import models_dir
from hybrid_transport.sim.object_plausibility import plausibility_violations
from hybrid_transport.sim.quaternions import euler_xyz_to_quat, quat_multiply, quat_to_matrix

#: what an object is for: the paper's training shapes (``seen``), its held-out shapes (``unseen``), its real-robot
#: objects (``real``), and shapes outside the paper that widen a training set beyond its three (``extra``; never
#: part of Table I's seen or unseen averages)
SPLITS = ("seen", "unseen", "real", "extra")
PIECE_TYPES = ("box", "cylinder", "regular_prism", "semi_ellipse", "polygon_prism")
_PIECE_FIELDS = {
    "box": {"size"},
    "cylinder": {"radius", "length", "axis"},
    "regular_prism": {"sides", "circumradius", "length"},
    "semi_ellipse": {"semi_axes", "length", "segments"},
    "polygon_prism": {"points", "length"},
}
_PLACEMENT_FIELDS = {"type", "pos", "euler"}
_OBJECT_FIELDS = {"split", "description", "grasp_points", "pieces"}

#: the gripper's widest opening between the finger pads (m): each finger slides 0.065 m out and its pad's
#: inner face sits 0.002 m beyond the finger's travel (models/hsr/hsr.xml), 2 x 0.067
GRIPPER_OPENING = 0.134
#: half the height of a finger pad (m): a top-down grasp's pads span grasp z +- this (models/hsr/hsr.xml)
PAD_HALF_HEIGHT = 0.025
#: a grasp point at least this far above the object's lowest point keeps the pads 2 mm above the table (m):
#: half the pad height plus 0.002
PAD_CLEARANCE = 0.027
#: slack of the geometry checks (m), far below any dimension of an object
_GEOMETRY_TOLERANCE = 1e-9


class CatalogError(ValueError):
    """A catalog entry is malformed; the message names the entry and the field."""


@dataclass(frozen=True)
class Piece:
    """One convex piece of an object.

    ``kind`` is one of :data:`PIECE_TYPES`. Primitive pieces (box, cylinder) keep their
    MuJoCo geom ``size``; extruded pieces carry ``vertices`` (local frame, (n, 3)) that
    MuJoCo turns into a convex mesh.
    """

    kind: str
    pos: np.ndarray
    quat: np.ndarray  # (w, x, y, z)
    mujoco_size: np.ndarray | None = None
    vertices: np.ndarray | None = None
    cylinder_axis: np.ndarray | None = None  # unit axis in the piece frame (cylinders only)

    def surface_points(self) -> np.ndarray:
        """Points on the piece's hull in the object frame (exact corners; 64 per rim for cylinders)."""
        rot = quat_to_matrix(self.quat)
        if self.kind == "box":
            local = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * self.mujoco_size
        elif self.kind == "cylinder":
            radius, half_length = self.mujoco_size[:2]
            angles = np.linspace(0, 2 * math.pi, 64, endpoint=False)
            rim = np.column_stack([radius * np.cos(angles), radius * np.sin(angles)])
            local = np.vstack([np.column_stack([rim, np.full(64, z)]) for z in (-half_length, half_length)])
        else:
            local = self.vertices
        return local @ rot.T + self.pos

    def local_extents(self) -> np.ndarray:
        """The piece's own dimensions (its bounding box in its local frame): a box's size, a cylinder's diameter
        twice and length, an extruded piece's length and its section's width and height."""
        if self.kind == "box":
            return 2 * self.mujoco_size
        if self.kind == "cylinder":
            radius, half_length = self.mujoco_size[:2]
            return np.array([2 * radius, 2 * radius, 2 * half_length])
        return np.ptp(self.vertices, axis=0)

    def lowest_point(self) -> float:
        """Lowest z of the piece in the object frame (exact for every piece type)."""
        rot = quat_to_matrix(self.quat)
        if self.kind == "box":
            corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
            points = corners * self.mujoco_size
            return float((points @ rot.T)[:, 2].min() + self.pos[2])
        if self.kind == "cylinder":
            radius, half_length = self.mujoco_size[:2]
            axis_world = rot @ self.cylinder_axis
            az = abs(axis_world[2])
            return float(self.pos[2] - half_length * az - radius * math.sqrt(max(0.0, 1 - az * az)))
        return float((self.vertices @ rot.T)[:, 2].min() + self.pos[2])


@dataclass(frozen=True)
class ObjectSpec:
    """A catalog object: pieces, grasp points (robot 0 takes row 0, robot 1 row 1)."""

    name: str
    split: str
    description: str
    grasp_points: np.ndarray  # (2, 3) in the object frame
    pieces: tuple[Piece, ...] = field(default_factory=tuple)

    def lowest_point(self) -> float:
        """Lowest z over all pieces in the object frame: the object rests at ``table - lowest``."""
        return min(piece.lowest_point() for piece in self.pieces)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box in the object frame: its lowest and highest corner (x, y, z)."""
        points = np.vstack([piece.surface_points() for piece in self.pieces])
        return points.min(axis=0), points.max(axis=0)

    def extents(self) -> np.ndarray:
        """Axis-aligned bounding-box size (x, y, z) in the object frame."""
        lowest, highest = self.bounds()
        return highest - lowest


@dataclass(frozen=True)
class GraspGeometry:
    """What the grasp rules measure at one grasp point (the object frame, metres)."""

    index: int
    point: np.ndarray
    #: the point lies inside the object's convex hull (not beyond an end, above or below it)
    inside_hull: bool
    #: the fingers' closing line (along y through the point) meets the object on both sides of the point
    pinched: bool
    #: y-extent of the object between the pads (x = the point's x, z within the pads' span); 0 if none
    width: float
    #: the point's height above the object's lowest point
    height_above_lowest: float


def grasp_geometry(spec: ObjectSpec) -> list[GraspGeometry]:
    """Measure each grasp point of ``spec`` against the grasp rules (see :func:`geometry_violations`).

    Pieces are taken as the convex hulls of their surface points (a cylinder as a 64-sided prism), so the
    measures are exact for polygonal pieces and at most 0.1 % short for cylinders. The width is the largest
    y-extent over 101 heights spread over the pads' span, of the union of every piece the pads' plane cuts.
    """
    halfspaces = [ConvexHull(piece.surface_points()).equations for piece in spec.pieces]
    hull = ConvexHull(np.vstack([piece.surface_points() for piece in spec.pieces])).equations
    lowest = spec.lowest_point()
    measured = []
    for index, point in enumerate(spec.grasp_points):
        inside_hull = bool(np.all(hull[:, :3] @ point + hull[:, 3] <= _GEOMETRY_TOLERANCE))
        at_grasp = [c for h in halfspaces if (c := _y_chords(h, point[0], point[2:3])) is not None]
        pinched = any(lo <= point[1] for lo, _ in at_grasp) and any(hi >= point[1] for _, hi in at_grasp)
        heights = np.linspace(point[2] - PAD_HALF_HEIGHT, point[2] + PAD_HALF_HEIGHT, 101)
        chords = [c for h in halfspaces if (c := _y_chords(h, point[0], heights)) is not None]
        width = max(hi for _, hi in chords) - min(lo for lo, _ in chords) if chords else 0.0
        measured.append(
            GraspGeometry(index, point, inside_hull, pinched, float(width), float(point[2] - lowest))
        )
    return measured


def _y_chords(halfspaces: np.ndarray, x: float, heights: np.ndarray) -> tuple[float, float] | None:
    """Lowest and highest y of a convex piece (``A p + b <= 0``) on the lines (x, y, z) for z in ``heights``."""
    a_y = halfspaces[:, 1]
    rest = -(halfspaces[:, 3][:, None] + halfspaces[:, 0][:, None] * x + halfspaces[:, 2][:, None] * heights)
    flat = np.abs(a_y) < 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        limit = rest / a_y[:, None]
    upper = np.where(a_y[:, None] > 1e-12, limit, np.inf).min(axis=0)
    lower = np.where(a_y[:, None] < -1e-12, limit, -np.inf).max(axis=0)
    blocked = np.any(flat[:, None] & (rest < -_GEOMETRY_TOLERANCE), axis=0)
    hit = (upper >= lower) & ~blocked
    if not np.any(hit):
        return None
    return float(lower[hit].min()), float(upper[hit].max())


def geometry_violations(spec: ObjectSpec) -> list[str]:
    """Every grasp rule ``spec`` breaks, one sentence each naming the grasp point; empty if it is graspable.

    The rules (the header of ``models/objects.toml``): robot 0 (on the -x side) takes ``grasp_points[0]`` at
    negative x and robot 1 ``grasp_points[1]`` at positive x; each grasp point lies inside the object (inside its
    convex hull, with the object on both sides of it along y, as between a frame's rails); the
    object's y-extent between the pads there is at most :data:`GRIPPER_OPENING`; and each grasp point is at
    least :data:`PAD_CLEARANCE` above the object's lowest point, so the pads clear the table.
    """
    violations = []
    if not spec.grasp_points[0, 0] < 0.0 < spec.grasp_points[1, 0]:
        violations.append(
            f"grasp_points x = {spec.grasp_points[0, 0]:g}, {spec.grasp_points[1, 0]:g}: robot 0 takes "
            "grasp_points[0] from the -x side and robot 1 grasp_points[1] from the +x side: "
            "allowed grasp_points[0] x < 0 < grasp_points[1] x"
        )
    for grasp in grasp_geometry(spec):
        where = f"grasp_points[{grasp.index}] = {[round(float(v), 6) for v in grasp.point]}"
        if not (grasp.inside_hull and grasp.pinched):
            violations.append(
                f"{where} is outside the object: allowed only points inside it, with the object on both sides "
                "of the point along y for the fingers to close on"
            )
        if grasp.width > GRIPPER_OPENING + _GEOMETRY_TOLERANCE:
            violations.append(
                f"{where}: the object is {grasp.width:.4f} m wide along y between the pads: allowed at most the "
                f"gripper's opening, {GRIPPER_OPENING} m"
            )
        if grasp.height_above_lowest < PAD_CLEARANCE - _GEOMETRY_TOLERANCE:
            violations.append(
                f"{where} is {grasp.height_above_lowest:.4f} m above the object's lowest point: allowed at least "
                f"{PAD_CLEARANCE} m, so the {2 * PAD_HALF_HEIGHT} m pads clear the table"
            )
    return violations


def _extrude(section_yz: np.ndarray, length: float) -> np.ndarray:
    """Vertices of a cross-section (m, 2) in the y-z plane extruded along x, centred on its bounding box."""
    lo, hi = section_yz.min(axis=0), section_yz.max(axis=0)
    section = section_yz - (lo + hi) / 2
    half = length / 2
    front = np.column_stack([np.full(len(section), -half), section])
    back = np.column_stack([np.full(len(section), half), section])
    return np.vstack([front, back])


def _regular_polygon(sides: int, circumradius: float) -> np.ndarray:
    """Regular polygon in the y-z plane with one flat edge at the bottom."""
    # Vertex k at angle -pi/2 + pi/sides + 2 pi k / sides: the bottom edge is horizontal.
    angles = -math.pi / 2 + math.pi / sides + 2 * math.pi * np.arange(sides) / sides
    return circumradius * np.column_stack([np.cos(angles), np.sin(angles)])


def _half_ellipse(a_y: float, b_z: float, segments: int) -> np.ndarray:
    """Upper half of the ellipse (y/a)^2 + (z/b)^2 = 1, flat face on z = 0."""
    angles = np.linspace(0.0, math.pi, segments + 1)
    return np.column_stack([a_y * np.cos(angles), b_z * np.sin(angles)])


def _is_convex_polygon(points: np.ndarray) -> bool:
    """True if the closed polygon is convex and simple: it turns consistently one way (with non-zero area) and
    its turns add up to one full turn. A star (a pentagram's points in drawing order) turns one way too, but twice
    round: it crosses itself, and MuJoCo would simulate its convex hull, another object."""
    d1 = np.roll(points, -1, axis=0) - points
    d2 = np.roll(d1, -1, axis=0)
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    if not (np.all(cross > 1e-12) or np.all(cross < -1e-12)):
        return False
    dot = np.einsum("ij,ij->i", d1, d2)
    return bool(abs(abs(np.arctan2(cross, dot).sum()) - 2 * math.pi) < 1e-6)


class _EntryReader:
    """Reads typed fields from one catalog entry, raising :class:`CatalogError` that names them."""

    def __init__(self, object_name: str) -> None:
        self.object_name = object_name

    def fail(self, field_name: str, message: str) -> CatalogError:
        return CatalogError(f"catalog object '{self.object_name}', field '{field_name}': {message}")

    def positive(self, table: dict[str, Any], key: str, where: str) -> float:
        if key not in table:
            raise self.fail(f"{where}.{key}", "missing")
        value = table[key]
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
            raise self.fail(f"{where}.{key}", f"must be a positive number, got {value!r}")
        return float(value)

    def vector(self, table: dict[str, Any], key: str, where: str, length: int, positive: bool = False) -> np.ndarray:
        if key not in table:
            raise self.fail(f"{where}.{key}", "missing")
        value = table[key]
        ok = isinstance(value, list) and len(value) == length
        ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            raise self.fail(f"{where}.{key}", f"must be a list of {length} numbers, got {value!r}")
        array = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(array)):
            raise self.fail(f"{where}.{key}", f"must be finite, got {value!r}")
        if positive and np.any(array <= 0):
            raise self.fail(f"{where}.{key}", f"every entry must be positive, got {value!r}")
        return array

    def integer(self, table: dict[str, Any], key: str, where: str, minimum: int) -> int:
        if key not in table:
            raise self.fail(f"{where}.{key}", "missing")
        value = table[key]
        if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
            raise self.fail(f"{where}.{key}", f"must be an integer >= {minimum}, got {value!r}")
        return value


def _parse_piece(reader: _EntryReader, table: Any, where: str) -> Piece:
    if not isinstance(table, dict):
        raise reader.fail(where, f"must be a table, got {table!r}")
    kind = table.get("type")
    if kind not in PIECE_TYPES:
        raise reader.fail(f"{where}.type", f"unknown geometry type {kind!r}; allowed: {', '.join(PIECE_TYPES)}")
    unknown = set(table) - _PIECE_FIELDS[kind] - _PLACEMENT_FIELDS
    if unknown:
        allowed = sorted(_PIECE_FIELDS[kind] | _PLACEMENT_FIELDS)
        raise reader.fail(f"{where}.{sorted(unknown)[0]}", f"unknown field for a {kind}; allowed: {', '.join(allowed)}")
    pos = reader.vector(table, "pos", where, 3) if "pos" in table else np.zeros(3)
    euler = reader.vector(table, "euler", where, 3) if "euler" in table else np.zeros(3)
    quat = euler_xyz_to_quat(euler)

    if kind == "box":
        size = reader.vector(table, "size", where, 3, positive=True)
        return Piece(kind, pos, quat, mujoco_size=size / 2)
    if kind == "cylinder":
        radius = reader.positive(table, "radius", where)
        length = reader.positive(table, "length", where)
        axis_name = table.get("axis", "z")
        if axis_name not in ("x", "y", "z"):
            raise reader.fail(f"{where}.axis", f"must be 'x', 'y' or 'z', got {axis_name!r}")
        # MuJoCo cylinders run along their local z; rotate z onto the requested axis.
        if axis_name == "x":
            align = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])
        elif axis_name == "y":
            align = np.array([math.cos(math.pi / 4), -math.sin(math.pi / 4), 0.0, 0.0])
        else:
            align = np.array([1.0, 0.0, 0.0, 0.0])
        return Piece(
            kind,
            pos,
            quat_multiply(quat, align),
            mujoco_size=np.array([radius, length / 2, 0.0]),
            cylinder_axis=np.array([0.0, 0.0, 1.0]),
        )

    length = reader.positive(table, "length", where)
    if kind == "regular_prism":
        sides = reader.integer(table, "sides", where, minimum=3)
        section = _regular_polygon(sides, reader.positive(table, "circumradius", where))
    elif kind == "semi_ellipse":
        semi_axes = reader.vector(table, "semi_axes", where, 2, positive=True)
        segments = reader.integer(table, "segments", where, minimum=4)
        section = _half_ellipse(semi_axes[0], semi_axes[1], segments)
    else:
        points = table.get("points")
        if not isinstance(points, list) or len(points) < 3:
            raise reader.fail(f"{where}.points", "must be a list of at least 3 [y, z] pairs")
        section = np.array([reader.vector({"p": p}, "p", f"{where}.points", 2) for p in points])
        if not _is_convex_polygon(section):
            raise reader.fail(f"{where}.points", "must form a convex, simple polygon (its points in order round "
                                                 "it once; split concave shapes into pieces)")
    return Piece(kind, pos, quat, vertices=_extrude(section, length))


def parse_object(name: str, table: Any) -> ObjectSpec:
    """Validate one catalog entry (fields, the physical bounds of
    :func:`~hybrid_transport.sim.object_plausibility.plausibility_violations`, then :func:`geometry_violations`)
    and build its :class:`ObjectSpec`."""
    check_name(name, "catalog object name", CatalogError)
    reader = _EntryReader(name)
    if not isinstance(table, dict):
        raise reader.fail("<entry>", f"must be a table, got {table!r}")
    unknown = set(table) - _OBJECT_FIELDS
    if unknown:
        raise reader.fail(sorted(unknown)[0], f"unknown field; allowed: {', '.join(sorted(_OBJECT_FIELDS))}")
    split = table.get("split")
    if split not in SPLITS:
        raise reader.fail("split", f"must be one of {', '.join(SPLITS)}, got {split!r}")
    grasp = table.get("grasp_points")
    if grasp is None:
        raise reader.fail("grasp_points", "missing: give the two grasp locations [[x, y, z], [x, y, z]]")
    if not isinstance(grasp, list) or len(grasp) != 2:
        raise reader.fail("grasp_points", f"must hold exactly two [x, y, z] points, got {grasp!r}")
    grasp_points = np.array([reader.vector({"p": g}, "p", f"grasp_points[{k}]", 3) for k, g in enumerate(grasp)])
    pieces = table.get("pieces")
    if not isinstance(pieces, list) or not pieces:
        raise reader.fail("pieces", "must be a non-empty list of piece tables")
    parsed = tuple(_parse_piece(reader, piece, f"pieces[{k}]") for k, piece in enumerate(pieces))
    spec = ObjectSpec(
        name=name,
        split=split,
        description=str(table.get("description", "")),
        grasp_points=grasp_points,
        pieces=parsed,
    )
    implausible = plausibility_violations(spec)
    if implausible:
        raise reader.fail(*implausible[0])
    violations = geometry_violations(spec)
    if violations:
        raise reader.fail("grasp_points", violations[0])
    return spec


def parse_catalog(document: dict[str, Any]) -> dict[str, ObjectSpec]:
    """Validate a whole catalog document (the parsed TOML) into ``{name: ObjectSpec}``."""
    objects = document.get("objects")
    if not isinstance(objects, dict) or not objects:
        raise CatalogError("catalog: expected a non-empty [objects] table")
    return {name: parse_object(name, entry) for name, entry in objects.items()}


def load_catalog(path: str | Path | None = None) -> dict[str, ObjectSpec]:
    """Load and validate a catalog file (default: the shipped ``models/objects.toml``)."""
    path = Path(path) if path is not None else models_dir() / "objects.toml"
    document = read_toml(path, CatalogError, "catalog")
    try:
        return parse_catalog(document)
    except CatalogError as error:
        raise CatalogError(f"catalog {path}: {error}") from error
