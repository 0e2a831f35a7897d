"""The foundation demo (``hybrid-transport demo``): the rendered scene, a random-policy episode and an analytic
grasp, before any controller exists.

It shows what the foundation provides: the composed scene (two robots, table, object, goal) with per-episode
randomization, the robots' actuators (integrated-velocity servos and the gripper motor), offscreen rendering, and
physics that can hold the object: an open-loop analytic grasp lifts it with both grippers.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from hybrid_transport.sim.analytic_grasp import grasp_and_lift
from hybrid_transport.sim.rendering import FrameRenderer, save_png, save_video
from hybrid_transport.sim.scene import (
    RandomizationRanges,
    Scene,
    SceneConfig,
    build_scene,
    sample_episode_params,
)

CONTROL_PERIOD = 0.05
VIDEO_FPS = 20


def _random_policy_episode(scene: Scene, model, data, rng, seconds: float, renderer,
                           progress: bool = True) -> list[np.ndarray]:
    """Smoothed uniform random actions in [-1, 1]^6 per robot, scaled to the actuator ranges."""
    substeps = int(round(CONTROL_PERIOD / model.opt.timestep))
    frames = []
    action = np.zeros((2, 6))
    for _ in tqdm(range(int(seconds / CONTROL_PERIOD)), desc="random policy", unit="step", leave=False,
                  disable=not progress):
        action = 0.8 * action + 0.2 * rng.uniform(-1, 1, size=(2, 6))
        for robot, act in zip(scene.robots, action):
            # Action layout: base vx, vy (robot frame), arm_lift, arm_flex, wrist_flex rates, gripper.
            velocity_ids = robot.velocity_actuators[[0, 1, 3, 4, 5]]
            hi = model.actuator_ctrlrange[velocity_ids, 1]
            data.ctrl[velocity_ids] = act[:5] * hi
            data.ctrl[robot.velocity_actuators[2]] = 0.0  # the paper's action has no base yaw
            data.ctrl[robot.gripper_actuator] = act[5]
        mujoco.mj_step(model, data, nstep=substeps)
        if renderer is not None:
            frames.append(renderer.render(data))
    return frames


def run_demo(object_name: str, seed: int, seconds: float, out_dir: str | Path, video: bool = True,
             progress: bool = True) -> dict:
    """Write ``scene.png``, ``random_policy.mp4`` and ``analytic_grasp.mp4`` (with ``video``) and a
    ``summary.json`` into ``out_dir``; return the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scene = build_scene(SceneConfig(objects=(object_name,)))
    model = scene.make_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    params = sample_episode_params(rng, (object_name,), RandomizationRanges())
    scene.apply_episode(model, data, params)

    summary: dict = {"episode": params.__dict__, "outputs": {}}
    with FrameRenderer(model, width=640, height=480) as renderer:
        summary["outputs"]["scene_png"] = str(save_png(renderer.render(data), out / "scene.png"))

        rest = data.xpos[scene.object_body].copy()
        frames = _random_policy_episode(scene, model, data, rng, seconds, renderer if video else None, progress)
        summary["random_policy"] = {
            "seconds": seconds,
            "object_displacement_m": float(np.linalg.norm(data.xpos[scene.object_body] - rest)),
            "finite_state": bool(np.all(np.isfinite(data.qpos))),
        }
        if video:
            summary["outputs"]["random_policy_mp4"] = str(save_video(frames, out / "random_policy.mp4", VIDEO_FPS))

        scene.apply_episode(model, data, params)
        start = data.xpos[scene.object_body].copy()
        grasp_frames: list[np.ndarray] = []
        every = int(round(1.0 / (VIDEO_FPS * model.opt.timestep)))
        step = {"k": 0}

        def record(m, d):
            step["k"] += 1
            if video and step["k"] % every == 0:
                grasp_frames.append(renderer.render(d))

        grasp_and_lift(scene, model, data, object_name, grip=0.75, lift_height=0.3, record=record)
        summary["analytic_grasp"] = {"object_lift_m": float(data.xpos[scene.object_body][2] - start[2])}
        if video:
            summary["outputs"]["analytic_grasp_mp4"] = str(
                save_video(grasp_frames, out / "analytic_grasp.mp4", VIDEO_FPS)
            )

    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
