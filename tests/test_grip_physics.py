"""The physics can hold the task: grippers closed by their actuators keep a lifted object."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hybrid_transport.sim.analytic_grasp import drive, grasp_and_lift
from hybrid_transport.sim.scene import EpisodeParams


def _ee_midpoint(scene, data):
    return (data.site_xpos[scene.robots[0].ee_site] + data.site_xpos[scene.robots[1].ee_site]) / 2


@pytest.mark.parametrize("object_name", ["bar", "cylinder", "board"])
def test_two_robot_grip_holds_heavy_low_friction_object(full_scene, object_name):
    """1.0 kg at friction 0.5, 15 N per finger, lifted 0.3 m: it slips < 1 cm over a 5 s hold."""
    scene = full_scene
    model = scene.make_model()
    data = mujoco.MjData(model)
    scene.apply_episode(model, data, EpisodeParams(object_name, mass=1.0, friction=0.5, table_height=0.45))
    start = data.xpos[scene.object_body].copy()
    grasp_and_lift(scene, model, data, object_name, grip=0.75, lift_height=0.3)
    lifted = data.xpos[scene.object_body] - start
    assert lifted[2] > 0.28, f"object was not lifted: {lifted}"

    # Only finger pads touch the object: the grip is made by contacts, not welds.
    geoms = set(scene.shapes[object_name].geom_ids.tolist())
    touching = set()
    for contact in data.contact[: data.ncon]:
        if contact.geom1 in geoms or contact.geom2 in geoms:
            other = contact.geom2 if contact.geom1 in geoms else contact.geom1
            touching.add(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, other))
    assert touching == {"r0/hand_l_pad", "r0/hand_r_pad", "r1/hand_l_pad", "r1/hand_r_pad"}
    # No equality constraint (weld, connect) involves the object: only the fingers' mirror links.
    assert all(model.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT for e in range(model.neq))

    relative_start = data.xpos[scene.object_body] - _ee_midpoint(scene, data)
    hold = [data.act[model.actuator_actadr[r.velocity_actuators]].copy() for r in scene.robots]
    drive(scene, model, data, hold, grip=0.75, seconds=5.0)
    slip = np.linalg.norm(data.xpos[scene.object_body] - _ee_midpoint(scene, data) - relative_start)
    assert slip < 0.01, f"object slipped {slip * 1000:.1f} mm in 5 s"
