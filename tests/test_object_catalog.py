"""The object catalog: every entry compiles and rests on the table; bad entries are refused by name."""

from __future__ import annotations

import copy
import tomllib

import mujoco
import numpy as np
import pytest

from hybrid_transport.paths import models_dir
from hybrid_transport.sim.object_catalog import (
    GRIPPER_OPENING,
    PAD_CLEARANCE,
    CatalogError,
    geometry_violations,
    grasp_geometry,
    load_catalog,
    parse_catalog,
    parse_object,
)
from hybrid_transport.sim.scene import EpisodeParams, RandomizationRanges, sample_episode_params

PAPER_SHAPES = {
    "seen": {"bar", "cylinder", "board"},
    "unseen": {"hexagon", "triangle", "l_bar", "thick_bar", "octagon", "semi_ellipse"},
    "real": {"real_board", "frame"},
}


def test_catalog_has_the_papers_shapes(catalog):
    for split, names in PAPER_SHAPES.items():
        assert {n for n, o in catalog.items() if o.split == split} == names


def test_grasp_points_fit_the_gripper(catalog):
    """Every shipped object meets the grasp rules; the measured widths are the objects' own."""
    for obj in catalog.values():
        assert obj.grasp_points.shape == (2, 3)
        assert geometry_violations(obj) == [], obj.name
        for grasp in grasp_geometry(obj):
            assert grasp.inside_hull and grasp.pinched, obj.name
            assert grasp.width <= GRIPPER_OPENING and grasp.height_above_lowest >= PAD_CLEARANCE - 1e-9, obj.name
    assert grasp_geometry(catalog["bar"])[0].width == pytest.approx(0.04)
    assert grasp_geometry(catalog["frame"])[0].width == pytest.approx(0.11)  # both rails, pinched between them


def _bar(grasp: list, size: tuple = (0.6, 0.04, 0.04)) -> dict:
    return {"split": "unseen", "grasp_points": grasp, "pieces": [{"type": "box", "size": list(size)}]}


@pytest.mark.parametrize(
    "entry, message",
    [
        (_bar([[-0.25, 0, 0.008], [0.45, 0, 0.008]]), "grasp_points[1] = [0.45, 0.0, 0.008] is outside the object"),
        (_bar([[-0.25, 0, 0.03], [0.25, 0, 0.008]]), "grasp_points[0] = [-0.25, 0.0, 0.03] is outside the object"),
        (_bar([[-0.25, 0.03, 0.008], [0.25, 0, 0.008]]), "grasp_points[0] = [-0.25, 0.03, 0.008] is outside"),
        (_bar([[-0.25, 0, 0.01], [0.25, 0, 0.01]], (0.6, 0.2, 0.04)), "0.2000 m wide along y between the pads"),
        (_bar([[-0.25, 0, 0.005], [0.25, 0, 0.005]]), "0.0250 m above the object's lowest point: allowed at least"),
        (_bar([[0.25, 0, 0.008], [-0.25, 0, 0.008]]), "allowed grasp_points[0] x < 0 < grasp_points[1] x"),
    ],
)
def test_grasp_rules_refuse_an_object_the_robots_cannot_grasp(entry, message):
    with pytest.raises(CatalogError) as error:
        parse_object("stub", entry)
    assert "catalog object 'stub', field 'grasp_points'" in str(error.value) and message in str(error.value)


def test_width_counts_what_the_pads_span_not_just_the_grasp_height():
    """A thin plate on a wide foot: 4 cm at the grasp height, but the pads reach down to the 20 cm foot."""
    entry = {
        "split": "unseen",
        "grasp_points": [[-0.25, 0.0, 0.02], [0.25, 0.0, 0.02]],
        "pieces": [
            {"type": "box", "size": [0.6, 0.04, 0.06], "pos": [0.0, 0.0, 0.04]},
            {"type": "box", "size": [0.6, 0.2, 0.02], "pos": [0.0, 0.0, 0.0]},
        ],
    }
    with pytest.raises(CatalogError, match="0.2000 m wide along y"):
        parse_object("footed", entry)
    entry["grasp_points"] = [[-0.25, 0.0, 0.05], [0.25, 0.0, 0.05]]  # pads above the foot: only the plate
    assert grasp_geometry(parse_object("footed", entry))[0].width == pytest.approx(0.04)


def test_catalog_file_errors_name_the_file(tmp_path):
    path = tmp_path / "objects.toml"
    path.write_text('[objects.stub]\nsplit = "seen"\ngrasp_points = [[-0.25, 0, 0.008], [0.45, 0, 0.008]]\n'
                    'pieces = [{ type = "box", size = [0.6, 0.04, 0.04] }]\n')
    with pytest.raises(CatalogError) as error:
        load_catalog(path)
    assert str(path) in str(error.value) and "is outside the object" in str(error.value)


@pytest.mark.parametrize("name", sorted(set().union(*PAPER_SHAPES.values())))
def test_object_rests_stably_and_has_sampled_properties(full_scene, name):
    model = full_scene.make_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    params = sample_episode_params(rng, (name,), RandomizationRanges())
    full_scene.apply_episode(model, data, params)
    start = data.xpos[full_scene.object_body].copy()
    for _ in range(int(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(data.xpos[full_scene.object_body] - start) < 5e-3
    # The mass and friction in the compiled model are the sampled ones ...
    assert model.body_mass[full_scene.object_body] == pytest.approx(params.mass, rel=1e-12)
    geoms = full_scene.shapes[name].geom_ids
    np.testing.assert_allclose(model.geom_friction[geoms, 0], params.friction)
    # ... and the friction that acts in the object's contacts with the table is the object's.
    object_contacts = [c for c in data.contact[: data.ncon] if c.geom1 in geoms or c.geom2 in geoms]
    assert object_contacts, "object does not touch the table"
    for contact in object_contacts:
        assert contact.friction[0] == pytest.approx(params.friction, rel=1e-9)
    # The table top is at the sampled height.
    top = data.geom_xpos[full_scene.table_geom][2] + model.geom_size[full_scene.table_geom][2]
    assert top == pytest.approx(params.table_height, abs=1e-12)


def _slide_distance(scene, friction: float, push_over_weight: float) -> float:
    """Push the resting bar sideways with a constant force of ``push_over_weight * m g`` for 0.5 s."""
    model = scene.make_model()
    data = mujoco.MjData(model)
    scene.apply_episode(model, data, EpisodeParams("bar", 0.6, friction, 0.45))
    start = data.xpos[scene.object_body].copy()
    force = push_over_weight * 0.6 * 9.81
    for _ in range(250):
        data.xfrc_applied[scene.object_body, 1] = force
        mujoco.mj_step(model, data)
    return float(np.linalg.norm(data.xpos[scene.object_body][:2] - start[:2]))


def test_sampled_friction_governs_sliding(full_scene):
    """A push of 0.75 m g slides the bar at friction 0.5 and not at friction 1.0."""
    assert _slide_distance(full_scene, 0.5, 0.75) > 0.05
    assert _slide_distance(full_scene, 1.0, 0.75) < 1e-3


def _shipped_document():
    with open(models_dir() / "objects.toml", "rb") as handle:
        return tomllib.load(handle)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda e: e["pieces"][0].update(type="sphere"), "pieces[0].type"),
        (lambda e: e["pieces"][0].update(size=[0.6, -0.04, 0.04]), "pieces[0].size"),
        (lambda e: e.pop("grasp_points"), "grasp_points"),
        (lambda e: e.update(grasp_points=[[0.0, 0.0, 0.0]]), "grasp_points"),
        (lambda e: e.update(split="training"), "split"),
        (lambda e: e.update(colour="red"), "colour"),
        (lambda e: e["pieces"][0].update(radius=0.1), "pieces[0].radius"),
    ],
)
def test_malformed_entry_is_refused_naming_entry_and_field(mutate, field):
    entry = copy.deepcopy(_shipped_document()["objects"]["bar"])
    mutate(entry)
    with pytest.raises(CatalogError) as error:
        parse_object("bar", entry)
    assert "'bar'" in str(error.value) and f"'{field}'" in str(error.value)


def test_concave_polygon_is_refused():
    entry = {
        "split": "seen",
        "grasp_points": [[-0.2, 0, 0], [0.2, 0, 0]],
        "pieces": [{"type": "polygon_prism", "length": 0.5, "points": [[0, 0], [1, 0], [0.2, 0.2], [0, 1]]}],
    }
    with pytest.raises(CatalogError, match="convex"):
        parse_object("arrow", entry)


def test_user_object_from_data_only():
    """A new object is a TOML table: here a triangular polygon prism, no code."""
    document = {
        "objects": {
            "wedge": {
                "split": "unseen",
                "grasp_points": [[-0.2, 0.0, 0.01], [0.2, 0.0, 0.01]],
                "pieces": [{"type": "polygon_prism", "length": 0.5, "points": [[-0.03, 0], [0.03, 0], [0, 0.05]]}],
            }
        }
    }
    wedge = parse_catalog(document)["wedge"]
    assert wedge.lowest_point() == pytest.approx(-0.025)
    assert wedge.pieces[0].vertices.shape == (6, 3)
