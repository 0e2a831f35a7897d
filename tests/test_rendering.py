"""Offscreen rendering works without a GPU and shows the whole scene."""

from __future__ import annotations

import mujoco
import numpy as np

from hybrid_transport.sim.rendering import FrameRenderer, draw_overlay, framing_camera, save_png, save_video
from hybrid_transport.sim.scene import EpisodeParams


def test_frame_shows_both_robots_table_and_object(full_scene, tmp_path):
    model = full_scene.make_model()
    data = mujoco.MjData(model)
    full_scene.apply_episode(model, data, EpisodeParams("l_bar", 0.5, 0.7, 0.5))
    with FrameRenderer(model, width=320, height=240) as renderer:
        image = renderer.render(data)
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert image.reshape(-1, 3).std(axis=0).min() > 10, "frame is (nearly) uniform"
    path = save_png(image, tmp_path / "frame.png")
    assert path.stat().st_size > 1000

    # Segmentation: which geoms are visible in the frame.
    seg = mujoco.Renderer(model, height=240, width=320)
    seg.enable_segmentation_rendering()
    option = mujoco.MjvOption()
    option.geomgroup[4] = 0
    seg.update_scene(data, camera="overview", scene_option=option)
    ids = seg.render()[..., 0]
    seg.close()
    visible = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(i)) or "" for i in np.unique(ids) if i >= 0}
    assert any(name.startswith("r0/") for name in visible)
    assert any(name.startswith("r1/") for name in visible)
    assert "table_top" in visible
    assert any(name.startswith("object/l_bar/") for name in visible)
    assert not any(name.startswith("object/bar/") for name in visible), "an inactive shape is visible"


def test_video_is_written(full_scene, tmp_path):
    model = full_scene.make_model()
    data = mujoco.MjData(model)
    full_scene.apply_episode(model, data, EpisodeParams("bar", 0.5, 0.7, 0.4))
    frames = []
    with FrameRenderer(model, width=160, height=120) as renderer:
        for _ in range(5):
            mujoco.mj_step(model, data)
            frames.append(renderer.render(data))
    path = save_video(frames, tmp_path / "clip.mp4", fps=10)
    assert path.stat().st_size > 500


def _visible_geoms(model, data, camera, width, height):
    """Per pixel, the geom id a segmentation render sees from ``camera`` (-1: none)."""
    seg = mujoco.Renderer(model, height=height, width=width)
    seg.enable_segmentation_rendering()
    option = mujoco.MjvOption()
    option.geomgroup[4] = 0
    seg.update_scene(data, camera=camera, scene_option=option)
    rendered = seg.render().astype(int)
    seg.close()
    return np.where(rendered[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), rendered[..., 0], -1)


def test_framing_camera_keeps_both_robots_and_the_object_in_view(full_scene):
    model = full_scene.make_model()
    data = mujoco.MjData(model)
    full_scene.apply_episode(model, data, EpisodeParams("board", 0.5, 0.7, 0.45))
    # Drive robot 0 3 m sideways along its base slide: the fixed overview camera loses it.
    data.qpos[full_scene.robots[0].qpos_adr[1]] = -3.0
    mujoco.mj_forward(model, data)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(model.nbody)]
    bodies = [b for b, name in enumerate(names) if name.startswith(("r0/", "r1/"))] + [full_scene.object_body]
    camera = framing_camera(data.xpos[bodies], float(model.vis.global_.fovy))

    def sees(ids, prefix):
        return any((mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(i)) or "").startswith(prefix)
                   for i in np.unique(ids) if i >= 0)

    overview = _visible_geoms(model, data, "overview", 320, 180)
    framed = _visible_geoms(model, data, camera, 320, 180)
    assert not sees(overview, "r0/"), "the test's robot 0 should have left the overview camera's view"
    for prefix in ("r0/", "r1/", "object/board/"):
        assert sees(framed, prefix), f"{prefix} is out of the framing camera's view"


def test_overlay_frame_is_not_uniform_and_shows_the_object(full_scene):
    model = full_scene.make_model()
    data = mujoco.MjData(model)
    full_scene.apply_episode(model, data, EpisodeParams("hexagon", 0.5, 0.7, 0.5))
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(model.nbody)]
    bodies = [b for b, name in enumerate(names) if name.startswith(("r0/", "r1/"))] + [full_scene.object_body]
    camera = framing_camera(data.xpos[bodies], float(model.vis.global_.fovy))
    width, height = 640, 360
    with FrameRenderer(model, width=width, height=height) as renderer:
        raw = renderer.render(data, camera)
    lines = ["controller: scripted   safety filter: on", "object: hexagon (unseen)   mass 0.50 kg   friction 0.70",
             "t =  0.00 s / 12.0 s", "outcome: running"]
    frame = draw_overlay(raw, lines)
    assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
    assert frame.reshape(-1, 3).std(axis=0).min() > 10, "frame is (nearly) uniform"
    changed = np.any(frame != raw, axis=-1)
    rows, cols = np.nonzero(changed)
    assert changed.sum() > 2000 and rows.max() < height // 2 and cols.max() < width * 3 // 4, "no overlay panel"
    ids = _visible_geoms(model, data, camera, width, height)
    object_geoms = {int(g) for g in full_scene.shapes["hexagon"].geom_ids}
    on_object = np.isin(ids, list(object_geoms))
    assert on_object.sum() > 200, "the object is (nearly) invisible"
    # The overlay leaves the object's pixels as rendered, and they differ from the scene behind them.
    assert (on_object & ~changed).sum() > 0.9 * on_object.sum()
