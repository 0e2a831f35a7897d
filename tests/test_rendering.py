"""Offscreen rendering works without a GPU and shows the whole scene."""

from __future__ import annotations

import mujoco
import numpy as np

from hybrid_transport.rendering import FrameRenderer, save_png, save_video
from hybrid_transport.scene import EpisodeParams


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
