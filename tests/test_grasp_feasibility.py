"""Grasp feasibility: the friction a grasp needs, from geometry and grip force, against MuJoCo lifts."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from hybrid_transport.sim.analytic_grasp import drive, joint_targets
from hybrid_transport.sim.grasp_feasibility import (
    HSR_MAX_GRIP_FORCE,
    grasp_feasibility,
    pad_contacts,
    required_friction,
)
from hybrid_transport.sim.object_catalog import parse_object
from hybrid_transport.sim.scene import EpisodeParams, SceneConfig, build_scene, unit_mass_properties


def _lifts(scene, name: str, mass: float, friction: float, grip: float) -> bool:
    """Both robots grasp, lift 0.1 m gently (servo gain 1/s) and hold 1 s: is the object still up?"""
    model = scene.make_model()
    data = mujoco.MjData(model)
    scene.apply_episode(model, data, EpisodeParams(name, mass=mass, friction=friction, table_height=0.45))
    rest = data.xpos[scene.object_body][2]
    grasp = scene.grasp_points_world(data, name)
    targets = [[joint_targets(scene, k, grasp[k] + (0.0, 0.0, dz)) for k in range(2)] for dz in (0.08, 0.0, 0.1)]
    drive(scene, model, data, targets[0], grip=-1.0, seconds=2.5)
    drive(scene, model, data, targets[1], grip=-1.0, seconds=1.5)
    drive(scene, model, data, targets[1], grip=grip, seconds=0.8)
    drive(scene, model, data, targets[2], grip=grip, seconds=4.0, gain=1.0)
    drive(scene, model, data, targets[2], grip=grip, seconds=1.0)
    return data.xpos[scene.object_body][2] - rest > 0.08


@pytest.mark.parametrize("name, grip", [("bar", 0.3), ("triangle", 0.5)])
def test_predicted_friction_threshold_matches_mujoco_lift(catalog, name, grip):
    """Bisect the friction at which two robots lift a 1 kg object: within 0.05 of the prediction."""
    spec = catalog[name]
    predicted = grasp_feasibility(
        spec, unit_mass_properties(spec)[1][0], grip * HSR_MAX_GRIP_FORCE, mass_range=(1.0, 1.0), samples=1
    ).mu_min[0]
    scene = build_scene(SceneConfig(objects=(name,)), catalog)
    low, high = 0.3, 1.1
    assert _lifts(scene, name, 1.0, high, grip) and not _lifts(scene, name, 1.0, low, grip)
    for _ in range(5):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if _lifts(scene, name, 1.0, mid, grip) else (mid, high)
    measured = 0.5 * (low + high)
    assert abs(measured - predicted) < 0.05, f"{name}: predicted mu {predicted:.3f}, measured {measured:.3f}"


def test_box_needs_weight_over_twice_the_grip():
    """Vertical pads on a box: mu >= W / (2 F), the textbook pinch."""
    assert required_friction(10.0, 10.0, (0.0, 0.0)) == pytest.approx(0.5, abs=1e-9)


def test_wedge_formula_for_equal_tilts():
    """mu >= tan(theta + atan(W / 2F)) for a flank tilted by theta."""
    theta = math.radians(20.0)
    expected = math.tan(theta + math.atan(6.0 / (2 * 8.0)))
    assert required_friction(6.0, 8.0, (theta, theta)) == pytest.approx(expected, rel=1e-9)


def test_flank_tilt_of_a_triangle_and_none_on_a_box(catalog):
    left, right = pad_contacts(catalog["triangle"], catalog["triangle"].grasp_points[0])
    assert math.degrees(left.tilt) == pytest.approx(math.degrees(math.atan(0.02 / 0.07)), abs=0.5)
    assert left.tilt == pytest.approx(right.tilt) and left.y < 0 < right.y
    box_left, box_right = pad_contacts(catalog["bar"], catalog["bar"].grasp_points[0])
    assert box_left.tilt == 0.0 and box_right.tilt == 0.0 and box_right.y == pytest.approx(0.02)


def test_the_old_triangle_was_infeasible_in_a_third_of_the_box():
    """The equilateral triangle (flanks 30 degrees from vertical) the issue measured: share about 0.6 at 20 N."""
    old = parse_object("old_triangle", {
        "split": "unseen", "grasp_points": [[-0.25, 0.0, 0.005], [0.25, 0.0, 0.005]],
        "pieces": [{"type": "regular_prism", "sides": 3, "circumradius": 0.035, "length": 0.6}],
    })
    share = grasp_feasibility(old, 0.0, 20.0).feasible_share
    assert 0.5 < share < 0.7


def test_every_shipped_object_is_feasible_in_95_percent_of_the_box(catalog):
    for name, spec in catalog.items():
        share = grasp_feasibility(spec, unit_mass_properties(spec)[1][0]).feasible_share
        assert share >= 0.95, f"{name}: feasible share {share:.2f}"


def test_off_centre_mass_loads_the_nearer_robot(catalog):
    spec = catalog["l_bar"]
    com_x = unit_mass_properties(spec)[1][0]
    result = grasp_feasibility(spec, com_x)
    assert com_x > 0.03 and result.weight_shares[1] > 0.6
    assert np.isclose(sum(result.weight_shares), 1.0)


def test_catalog_command_reports_every_object_and_fails_below_the_share(capsys):
    from hybrid_transport.cli.main import main

    assert main(["catalog", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"bar", "triangle", "semi_ellipse", "frame"} <= set(report["objects"])
    assert all(0.0 <= o["mu_min"] < 1.0 and o["feasible_share"] >= 0.95 for o in report["objects"].values())
    assert all(g["inside"] and 0.0 < g["width_m"] <= 0.134 for o in report["objects"].values() for g in o["geometry"])
    assert main(["catalog", "--json", "--grip-force", "3.0"]) == 1  # a weak gripper cannot lift 1 kg at mu 0.5
