"""When a robot's own sensing can tell the training objects apart: its hand closing or touching at the object.

Before any contact the 27-D observation of the object-adaptive task is the same for every object (its pose,
never its shape). The first event that differs between objects is the hand acting where some object could be:
fingers that close fully on air where a longer object would have been held (the cylinder, grasped at the bar's
point), pads that land on a surface instead of closing round it (the board's top), pads that squeeze. This
module names that event, so that a teacher can be given the object's identity when, and only when, a student
could have sensed it (:mod:`learning.dereco.delayed_privilege`, ``reveal = "contact"``).

Robot ``a``'s hand *probes the object* at a step when

* its end-effector (the grasp centre between the pads), written in the object's frame,
  ``x = R^T (p_ee - p_obj)``, lies inside the *information box*: the axis-aligned box that bounds every training
  object in its own frame, ``[min_k lo_k - m, max_k hi_k + m]`` over the scenario's objects ``k`` with margin
  ``m`` (a pad's reach past the grasp centre), so that what happens there can depend on which object it is; and
* the hand acts there: a finger has closed past the closed threshold (the observation's finger bit), or a pad
  feels more than ``contact_force`` newtons.

The box depends on the scenario's objects, not on the episode's, so the event itself carries no knowledge of the
object, only the place and the hand's action.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from hybrid_transport.sim.object_catalog import ObjectSpec

#: how far past the grasp centre a pad still touches (m): about a finger pad's half length plus clearance
INFORMATION_BOX_MARGIN = 0.03


def information_box(specs: Iterable[ObjectSpec], margin: float = INFORMATION_BOX_MARGIN) -> np.ndarray:
    """(2, 3): the lowest and highest corner, in the object frame, of the box bounding every object of ``specs``,
    grown by ``margin`` on every side (module doc)."""
    bounds = [spec.bounds() for spec in specs]
    if not bounds:
        raise ValueError("the information box needs at least one object")
    lowest = np.min([lo for lo, _ in bounds], axis=0) - margin
    highest = np.max([hi for _, hi in bounds], axis=0) + margin
    return np.stack([lowest, highest])


def in_object_frame(points: np.ndarray, obj_pos: np.ndarray, obj_rot: np.ndarray) -> np.ndarray:
    """``R^T (p - p_obj)``: world points (N, A, 3) in the frame of the object at ``obj_pos`` (N, 3), ``obj_rot``
    (N, 3, 3)."""
    return np.einsum("nji,nkj->nki", obj_rot, points - obj_pos[:, None, :])


def hand_probes_object(
    ee_local: np.ndarray,
    box: np.ndarray,
    finger_closed: np.ndarray,
    pad_force: np.ndarray,
    contact_force: float,
) -> np.ndarray:
    """(N, 2) bool: robot's hand probes the object (module doc).

    ``ee_local`` (N, 2, 3) the end-effectors in the object's frame (:func:`in_object_frame`); ``box`` from
    :func:`information_box`; ``finger_closed`` (N, 2, 2) the finger bits; ``pad_force`` (N, 2, 2, 3) each pad's
    force (N).
    """
    inside = np.all((ee_local >= box[0]) & (ee_local <= box[1]), axis=-1)
    touching = np.linalg.norm(pad_force, axis=-1).max(axis=-1) > contact_force
    return inside & (finger_closed.any(axis=-1) | touching)
