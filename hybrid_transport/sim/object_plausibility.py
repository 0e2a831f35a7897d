"""Whether a catalog object is something two HSRs could ever carry: the physical bounds of an object's geometry.

:mod:`hybrid_transport.sim.object_catalog` holds an object to the grasp rules (the grasp points inside it, the
width between the pads within the gripper's opening, the pads above the table); this module holds it to the
physics the rules take for granted, so that no run is spent on an object MuJoCo would simulate as something
else or no team could lift:

* its pieces are *connected*: the overlap graph of the pieces' axis-aligned bounding boxes (in the object frame,
  widened by :data:`CONNECTION_TOLERANCE`) is connected. MuJoCo welds every piece of a body together whatever the
  gap, so pieces 0.3 m apart would be carried as one rigid object with nothing between them. Touching boxes
  (the procedural family's adjacent pieces) count as connected; the test is on bounding boxes, so it refuses
  pieces apart along an axis, not every pair of rotated pieces whose boxes overlap without the pieces touching.
* every piece is at least :data:`MIN_THICKNESS` thick (its smallest own dimension): a thinner piece is a sheet
  the 0.05 m tall finger pads (``PAD_HALF_HEIGHT``) cannot squeeze by its edge and whose contact MuJoCo resolves
  poorly; the thinnest shipped piece (the frame's rails) is 0.025 m, the family's thinnest 0.03 m.
* the object is at most :data:`MAX_LENGTH` long and :data:`MAX_CROSS_SECTION` wide and tall (its bounding box):
  the robots' bases stand ``robots.standoff`` (at least 0.55 m, default 0.78 m) either side of the table centre,
  and an object longer than the 1.1 m between the base centres at the smallest standoff would reach into a base;
  it rests on the 0.7 x 0.5 m table, whose 0.5 m width bounds what lies across it. The longest shipped object is
  0.8 m, the family's 0.8 m.

The mass bounds live with the randomization ranges (``randomization.mass`` in
:mod:`hybrid_transport.config.scenario`): the mass is drawn per episode, not given per object.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np


class ObjectSpec(Protocol):
    """What the checks read of a catalog object (:class:`hybrid_transport.sim.object_catalog.ObjectSpec`, which
    imports this module: a protocol keeps the import one-way)."""

    pieces: Sequence[Any]

    def extents(self) -> np.ndarray: ...

#: pieces this close (m) count as touching: above rounding in modelled contacts, below any gap a team would feel
CONNECTION_TOLERANCE = 1e-3
#: the thinnest piece (m) an object may have (module doc)
MIN_THICKNESS = 0.01
#: the longest object (m): the distance between the robots' base centres at the smallest standoff (module doc)
MAX_LENGTH = 1.1
#: the widest and tallest object (m): the table's width (module doc)
MAX_CROSS_SECTION = 0.5


def plausibility_violations(spec: ObjectSpec) -> list[tuple[str, str]]:
    """Every physical bound ``spec`` breaks, as (field, sentence saying what is allowed); empty if none."""
    violations = []
    for index, piece in enumerate(spec.pieces):
        thickness = float(piece.local_extents().min())
        if thickness < MIN_THICKNESS:
            violations.append((f"pieces[{index}]", f"is {thickness:.3g} m thick: allowed at least {MIN_THICKNESS} m "
                                                   "(a thinner sheet is no piece the finger pads can squeeze)"))
    extents = spec.extents()
    if extents[0] > MAX_LENGTH:
        violations.append(("pieces", f"the object is {extents[0]:.3g} m long along x: allowed at most {MAX_LENGTH} m "
                                     "(it must fit between the two robots' bases)"))
    for axis, name in ((1, "wide along y"), (2, "tall along z")):
        if extents[axis] > MAX_CROSS_SECTION:
            violations.append(("pieces", f"the object is {extents[axis]:.3g} m {name}: allowed at most "
                                         f"{MAX_CROSS_SECTION} m (the table's width)"))
    apart = _unconnected(spec)
    if apart:
        violations.append(("pieces", f"pieces {apart} touch no other piece of the object: allowed only pieces "
                                     f"that touch or overlap (within {CONNECTION_TOLERANCE} m), as one rigid body's"))
    return violations


def _unconnected(spec: ObjectSpec) -> list[int]:
    """The pieces not reached from piece 0 through bounding boxes that overlap or touch; empty if all are."""
    boxes = [(points.min(axis=0), points.max(axis=0)) for points in (p.surface_points() for p in spec.pieces)]

    def touching(a: int, b: int) -> bool:
        (lo_a, hi_a), (lo_b, hi_b) = boxes[a], boxes[b]
        return bool(np.all(lo_a <= hi_b + CONNECTION_TOLERANCE) and np.all(lo_b <= hi_a + CONNECTION_TOLERANCE))

    reached, frontier = {0}, [0]
    while frontier:
        current = frontier.pop()
        for other in range(len(boxes)):
            if other not in reached and touching(current, other):
                reached.add(other)
                frontier.append(other)
    return [k for k in range(len(boxes)) if k not in reached]
