"""The procedural object family: valid instances, no evaluation object, determinism, and a scene that holds them
exactly as it would hold the same object compiled from the catalog."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hybrid_transport.sim.grasp_feasibility import grasp_feasibility
from hybrid_transport.sim.object_catalog import geometry_violations, parse_object
from hybrid_transport.sim.object_family import (
    DEFAULT_RANGES,
    MEMBERS,
    MIN_FEASIBLE_SHARE,
    SEEN_AS_MEMBERS,
    FamilySettings,
    ObjectFamily,
    build_instance,
    mass_properties,
    member_table,
    shape_signature,
    signature_distance,
)
from hybrid_transport.sim.scene import EpisodeParams, SceneConfig, build_scene, unit_mass_properties


@pytest.fixture(scope="module")
def evaluation_objects(catalog):
    return {name: spec for name, spec in catalog.items() if spec.split in ("unseen", "real")}


@pytest.fixture(scope="module")
def family(evaluation_objects):
    return ObjectFamily(FamilySettings(), evaluation_objects)


@pytest.fixture(scope="module")
def drawn(family):
    return family.pool(np.random.default_rng(7)) + [family.draw(np.random.default_rng(s)) for s in range(100)]


def test_every_drawn_instance_passes_the_catalog_rules_and_is_liftable(drawn):
    assert {instance.member for instance in drawn} == set(MEMBERS)
    for instance in drawn:
        assert geometry_violations(instance.spec) == [], instance.params
        share = grasp_feasibility(instance.spec, float(instance.inertial_pos[0])).feasible_share
        assert share >= MIN_FEASIBLE_SHARE, instance.params


def test_no_evaluation_object_can_be_drawn(drawn, family, evaluation_objects):
    # the signature sees an evaluation object as itself, and the family's ranges do reach the thick bar, the
    # L bar and the real board: without the exclusion they could be drawn
    for spec in evaluation_objects.values():
        assert signature_distance(shape_signature(spec), shape_signature(spec)) == 0.0
    thick = build_instance("bar", {"length": 0.28, "width": 0.07, "height": 0.07})
    assert family.nearest_excluded(thick) == ("thick_bar", pytest.approx(0.0, abs=1e-9))
    assert family.rejection(thick).startswith("within 0.00 of evaluation object 'thick_bar'")
    l_bar = build_instance("l_shape", {"length": 0.6, "width": 0.04, "height": 0.04, "leg_length": 0.16,
                                       "leg_width": 0.04, "side": 1})
    assert family.nearest_excluded(l_bar)[0] == "l_bar" and family.rejection(l_bar) is not None
    for instance in drawn:
        name, distance = family.nearest_excluded(instance)
        assert distance > family.settings.margin, (name, instance.params)


def test_the_same_seed_draws_the_same_instances(family):
    first = family.pool(np.random.default_rng(3))
    again = family.pool(np.random.default_rng(3))
    other = family.pool(np.random.default_rng(4))
    assert [(i.member, i.params) for i in first] == [(i.member, i.params) for i in again]
    assert [(i.member, i.params) for i in first] != [(i.member, i.params) for i in other]


def test_the_papers_seen_shapes_are_members(catalog):
    for name, (member, params) in SEEN_AS_MEMBERS.items():
        instance = build_instance(member, params)
        shipped = catalog[name]
        assert len(instance.spec.pieces) == len(shipped.pieces)
        for ours, theirs in zip(instance.spec.pieces, shipped.pieces):
            assert ours.kind == theirs.kind
            np.testing.assert_allclose(ours.mujoco_size, theirs.mujoco_size, atol=1e-12)
            np.testing.assert_allclose(ours.pos, theirs.pos, atol=1e-12)
        # grasp points by the family's rule: the catalog's x, the height within 2 mm
        np.testing.assert_allclose(instance.spec.grasp_points[:, :2], shipped.grasp_points[:, :2], atol=1e-12)
        np.testing.assert_allclose(instance.spec.grasp_points[:, 2], shipped.grasp_points[:, 2], atol=0.0021)


@pytest.mark.parametrize("flank_deg", [5.0, 12.0, 20.0])
def test_a_tapered_bars_pads_meet_flanks_tilted_by_its_flank_angle(flank_deg):
    # two 0.02 x 0.06 walls leaning together: the section narrows upwards, and the pads' lower edges land on the
    # outer flanks (not the walls' bottom corners), which stand flank_deg from vertical
    instance = build_instance("tapered_bar", {"length": 0.6, "wall": 0.02, "height": 0.06, "flank_deg": flank_deg})
    flank = np.radians(flank_deg)
    lowest, highest = instance.spec.bounds()
    np.testing.assert_allclose(lowest[2], -highest[2], atol=1e-12)
    np.testing.assert_allclose(highest[2], 0.01 * np.sin(flank) + 0.03 * np.cos(flank), atol=1e-12)
    for pair in grasp_feasibility(instance.spec, 0.0).contacts:
        for contact in pair:
            assert contact.tilt == pytest.approx(flank, abs=0.01)
            # the outer flank at the contact's height: y = wall cos + height sin at the bottom corner, inwards
            # by tan(flank) per metre up
            corner_z = 0.01 * np.sin(flank) - 0.03 * np.cos(flank)
            expected = 0.02 * np.cos(flank) / 2 + 0.06 * np.sin(flank) / 2 + 0.03 * np.sin(flank) \
                - (contact.z - corner_z) * np.tan(flank)
            assert abs(contact.y) == pytest.approx(expected, abs=2e-4)


def _tensor(inertia, quat):
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    rot = rot.reshape(3, 3)
    return rot @ np.diag(inertia) @ rot.T


def test_analytic_mass_properties_agree_with_mujocos_compiler(drawn):
    for instance in drawn[:60]:
        if instance.params["ballast"] > 0:  # MuJoCo's compiler knows no ballast: compare the shell alone
            inertia, centre, quat = mass_properties(instance.spec)
        else:
            inertia, centre, quat = instance.unit_inertia, instance.inertial_pos, instance.inertial_quat
        mj_inertia, mj_centre, mj_quat = unit_mass_properties(instance.spec)
        np.testing.assert_allclose(centre, mj_centre, atol=1e-9)
        np.testing.assert_allclose(_tensor(inertia, quat), _tensor(mj_inertia, mj_quat), atol=1e-9)


def test_the_ballast_moves_the_centre_of_mass_by_its_lever():
    params = {"length": 0.6, "width": 0.04, "height": 0.04, "ballast": 0.25, "ballast_x": 0.5}
    instance = build_instance("bar", params)
    # 0.25 kg of a 1 kg bar at 0.5 x 0.3 m: the centre moves 0.25 * 0.15 = 0.0375 m towards it
    np.testing.assert_allclose(instance.inertial_pos, [0.0375, 0.0, 0.0], atol=1e-12)


def test_bad_family_settings_are_refused_naming_the_key():
    with pytest.raises(ValueError, match="unknown member 'sphere'"):
        FamilySettings(weights=(("sphere", 1.0),))
    with pytest.raises(ValueError, match=r"ranges.bar: unknown parameter 'radius'"):
        FamilySettings(ranges=(("bar", (("radius", (0.01, 0.02)),)),))
    with pytest.raises(ValueError, match="not all 0"):
        FamilySettings(weights=tuple((name, 0.0) for name in MEMBERS))
    with pytest.raises(ValueError, match="ballast must satisfy"):
        FamilySettings(ballast=(0.0, 1.0))
    with pytest.raises(ValueError, match="unknown family member"):
        member_table("sphere", {})
    assert set(DEFAULT_RANGES) == set(MEMBERS)


def _settle(scene, model, params, steps=400):
    data = mujoco.MjData(model)
    scene.apply_episode(model, data, params)
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return data


def test_a_scene_holds_an_instance_as_it_holds_the_same_object_compiled(drawn, catalog):
    """Resized slots against the same pieces compiled as a catalog object: the object settles on the table the
    same way, to the float noise of the inertia's principal-axes order."""
    slotted = build_scene(SceneConfig(objects=("bar",), family_slots=True), catalog)
    for instance in drawn[:6]:
        shell = build_instance(instance.member, {**instance.params, "ballast": 0.0})
        compiled_catalog = {**catalog, "probe": parse_object("probe", member_table(shell.member, shell.params))}
        compiled = build_scene(SceneConfig(objects=("probe",)), compiled_catalog)
        ours = EpisodeParams(f"family/{shell.member}", 0.6, 0.7, 0.45, instance=shell)
        data_slotted = _settle(slotted, slotted.make_model(), ours)
        data_compiled = _settle(compiled, compiled.make_model(), EpisodeParams("probe", 0.6, 0.7, 0.45))
        obj = slotted.object_qpos_adr
        np.testing.assert_allclose(data_slotted.qpos[obj:obj + 7], data_compiled.qpos[obj:obj + 7], atol=1e-6)
        assert data_slotted.ncon == data_compiled.ncon > 0
        # it rests on the table top (the table at 0.45 m): neither sunk nor floating
        lowest = shell.spec.lowest_point()
        assert data_slotted.qpos[obj + 2] + lowest == pytest.approx(0.45, abs=2e-3)
