"""Local observations, privileged information and the ternary force signal, computed for a batch.

Robot i's local observation (27-D, the paper's order)::

    [ a_{t-1} (6) | arm joints (3) | fingers closed (2) | goal vector (3) | object pose in ee frame (7) | force (6) ]

* ``a_{t-1}``: the previous action as the controller sent it, in [-1, 1].
* arm joints: ``arm_lift`` (m), ``arm_flex``, ``wrist_flex`` (rad).
* fingers closed: 1 where a finger's opening is below ``finger_closed_below``, else 0.
* goal vector: ``goal - object position``, expressed in the robot's base frame (base yaw), so that
  the two robots, which face each other, see the task in the same way and can share a policy.
* object pose: position of the object frame in the end-effector frame, ``R_ee^T (p_obj - p_ee)``, and
  the relative orientation ``q_ee^{-1} * q_obj,i`` as a unit quaternion (w, x, y, z). ``q_obj,i`` is the
  object frame turned about its z axis by robot i's placement yaw (0 for robot 0, pi for robot 1), so
  that both robots see their own end of the object the same way. A quaternion and its negative are
  the same rotation; the sign is chosen in the hemisphere of the relative orientation at the home
  pose (hand straight down over a level object), which keeps the observation continuous in the
  whole working range (a flip would need a 90 degree turn away from it).
* force: the ternary signal of each fingertip's 3-axis force sensor (left finger, then right), see
  :func:`ternary_force`.

Privileged information p (for the critic, and the teacher's actor), one vector per robot, in one of two modes
(the scenario's ``objects.privileged``):

* ``one_hot`` (the paper's, Table I's): the object's shape one-hot over the training shapes (all zeros for a
  shape outside them), its mass (kg), friction coefficient and bounding-box extents (m); the same for both robots.
* ``descriptor``: what the object is where robot i holds it, in robot i's own view of the object frame (robot 1's
  turned by pi about z, as its observation turns the object: x -> -x, y -> -y), :data:`DESCRIPTOR_NAMES`::

      [ own grasp point (x, y, z) | partner's grasp x | section width, height, fill at the own grasp |
        length | centre of mass (x, y) | mass | friction ]

  (m, kg; the fill is the section's area over width x height: 1 for a rectangle, pi/4 for a round bar,
  :func:`hybrid_transport.sim.object_family.shape_signature`). It is continuous and physical, so that a
  geometry between the training ones has a p between theirs (the procedural family's point).
"""

from __future__ import annotations

import numpy as np

from hybrid_transport.sim.quaternions import quat_conjugate, quat_multiply, quat_to_matrix

OBS_DIM = 27
DESCRIPTOR_NAMES = ("grasp_x", "grasp_y", "grasp_z", "partner_grasp_x", "section_width", "section_height",
                    "section_fill", "length", "com_x", "com_y", "mass", "friction")
DESCRIPTOR_DIM = len(DESCRIPTOR_NAMES)
#: robot i's view of the object frame turns x and y by its placement yaw (0, pi)
_VIEW_SIGN = np.array([1.0, -1.0])
OBS_SLICES = {
    "prev_action": slice(0, 6),
    "arm_joints": slice(6, 9),
    "fingers_closed": slice(9, 11),
    "goal_vector": slice(11, 14),
    "object_pos_in_ee": slice(14, 17),
    "object_quat_in_ee": slice(17, 21),
    "force_ternary": slice(21, 27),
}


def ternary_force(force: np.ndarray, previous: np.ndarray, threshold: float) -> np.ndarray:
    """Discretize the change of force between consecutive control steps into {-1, 0, +1}.

    ``s = sign(f_t - f_{t-1})`` where ``|f_t - f_{t-1}| > threshold``, else 0, per axis.
    The force is the one a fingertip's sensor reports: the force the environment exerts on the
    pad, in the fingertip site's frame (y is the finger's closing axis, pointing to the left
    finger). Pressing an object onto the left pad therefore raises its y force: +1, then -1 on release.
    """
    delta = force - previous
    return np.where(np.abs(delta) > threshold, np.sign(delta), 0.0)


def relative_pose(
    ee_pos: np.ndarray, ee_quat: np.ndarray, obj_pos: np.ndarray, obj_quat: np.ndarray, hemisphere: np.ndarray
) -> np.ndarray:
    """Object pose in the end-effector frame: position (3) and quaternion (4), batched.

    The quaternion's sign is chosen so that its dot product with ``hemisphere`` is >= 0.
    """
    rot = quat_to_matrix(ee_quat)
    pos = np.einsum("...ji,...j->...i", rot, obj_pos - ee_pos)
    quat = quat_multiply(quat_conjugate(ee_quat), obj_quat)
    quat /= np.sqrt(np.add.reduce(quat * quat, axis=-1, keepdims=True))  # np.linalg.norm's arithmetic
    quat = np.where(np.sum(quat * hemisphere, axis=-1, keepdims=True) < 0, -quat, quat)
    return np.concatenate([pos, quat], axis=-1)


def yaw_rotate_into(vectors: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Express world vectors (..., 3) in frames rotated by ``yaw`` about z: ``R_z(yaw)^T v``."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    out = np.empty(np.broadcast_shapes(vectors.shape, (*np.shape(yaw), 3)))
    out[..., 0] = c * x + s * y
    out[..., 1] = -s * x + c * y
    out[..., 2] = z
    return out


def object_descriptor(grasp_points: np.ndarray, signature: np.ndarray, center_of_mass: np.ndarray, mass: float,
                      friction: float) -> np.ndarray:
    """The ``descriptor`` p of both robots (2, :data:`DESCRIPTOR_DIM`), module doc.

    ``grasp_points`` (2, 3) in the object frame (robot 0's row 0); ``signature`` the object's
    :func:`~hybrid_transport.sim.object_family.shape_signature` (widths, heights and fills at the two grasp
    points, the length); ``center_of_mass`` (3) in the object frame."""
    p = np.empty((2, DESCRIPTOR_DIM))
    for robot, sign in enumerate(_VIEW_SIGN):
        partner = 1 - robot
        own = grasp_points[robot]
        p[robot] = (
            sign * own[0], sign * own[1], own[2], sign * grasp_points[partner, 0],
            signature[1 + robot], signature[3 + robot], signature[5 + robot], signature[0],
            sign * center_of_mass[0], sign * center_of_mass[1], mass, friction,
        )
    return p
