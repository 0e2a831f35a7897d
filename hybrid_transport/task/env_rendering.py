"""Show one environment of a :class:`~hybrid_transport.task.env.TransportEnv`: offscreen frames and a live viewer.

What ``render_mode`` does in the PettingZoo and Gymnasium adapters (:mod:`hybrid_transport.task.marl_api`) and what
``hybrid-transport view`` shows. :class:`EnvironmentFrames` renders RGB frames offscreen with the video path's
renderer and camera (:class:`~hybrid_transport.sim.rendering.FrameRenderer`, a
:func:`~hybrid_transport.sim.rendering.framing_camera` that keeps both robots and the object in view, no overlay);
:class:`EnvironmentViewer` shows the environment in MuJoCo's interactive viewer
(``mujoco.viewer.launch_passive``), which needs a display (:func:`display_problem`).

Each keeps its own copy of the environment's model, refreshed by :meth:`EnvironmentScene.new_episode`: the
environment rewrites its model (object, table height, mass, servo gains) when an episode ends and the next begins,
so an episode's final state is drawn with the model it ran in, not the next episode's.
"""

from __future__ import annotations

import os
import threading
import time
import warnings

import mujoco
import numpy as np

from hybrid_transport.config.schema import InputError
from hybrid_transport.sim.rendering import VIDEO_HEIGHT, VIDEO_WIDTH, FrameRenderer, framing_camera
from hybrid_transport.sim.scene import copy_model
from hybrid_transport.task.env import TransportEnv

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def framed_bodies(env: TransportEnv) -> list[int]:
    """The bodies a frame keeps in view: every body of both robots, and the object."""
    model = env.models[0]
    prefixes = tuple(robot.prefix for robot in env.scene.robots)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(model.nbody)]
    return [b for b, name in enumerate(names) if name.startswith(prefixes)] + [env.scene.object_body]


def display_problem() -> str | None:
    """Why MuJoCo's viewer cannot open a window here (None when it can): no ``DISPLAY`` (nor ``WAYLAND_DISPLAY``),
    or GLFW cannot open the one named. Checked before the viewer starts, since a viewer that fails to open its
    window ends the whole process."""
    shown = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if not shown:
        return "DISPLAY is not set"
    import glfw

    with warnings.catch_warnings():  # glfw reports the failure as a warning too
        warnings.simplefilter("ignore")
        opened = glfw.init()
    if not opened:
        return f"GLFW cannot open the display {shown!r}"
    glfw.terminate()
    return None


def require_display(what: str) -> None:
    """Refuse (:class:`InputError`, one line) when :func:`display_problem` finds one; ``what`` names the caller."""
    problem = display_problem()
    if problem is not None:
        raise InputError(f"{what} needs a display ({problem}): record offscreen MP4s instead with "
                         "'hybrid-transport run SCENARIO --video'")


class EnvironmentScene:
    """Environment ``k`` of ``env`` with its own model copy (module docstring) and an MjData to pose it in."""

    def __init__(self, env: TransportEnv, k: int = 0) -> None:
        if not 0 <= k < env.num_envs:
            raise ValueError(f"environment {k} is not one of the {env.num_envs} environments")
        self.env = env
        self.k = k
        self.model = copy_model(env.models[k])
        self.data = mujoco.MjData(self.model)
        self._arrays = [name for name in dir(self.model)
                        if not name.startswith("_") and isinstance(getattr(self.model, name), np.ndarray)]
        self._bodies = framed_bodies(env)

    def new_episode(self) -> None:
        """Take the environment's model as its current episode has it (call when an episode starts)."""
        source = self.env.models[self.k]
        for name in self._arrays:
            np.copyto(getattr(self.model, name), getattr(source, name))

    def pose(self, state: np.ndarray | None = None) -> None:
        """Put the data in ``state`` (full physics), by default the environment's current state."""
        mujoco.mj_setState(self.model, self.data, self.env._state[self.k] if state is None else state, _STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)

    def framing(self, fovy_deg: float) -> mujoco.MjvCamera:
        """A camera that keeps both robots and the object of the posed data in view."""
        return framing_camera(self.data.xpos[self._bodies], fovy_deg)


class EnvironmentFrames(EnvironmentScene):
    """(height, width, 3) uint8 frames of environment ``k``, rendered offscreen as the videos are."""

    def __init__(self, env: TransportEnv, k: int = 0, *, width: int = VIDEO_WIDTH, height: int = VIDEO_HEIGHT) -> None:
        super().__init__(env, k)
        self._renderer = FrameRenderer(self.model, width=width, height=height)

    def render(self, state: np.ndarray | None = None) -> np.ndarray:
        """A frame of ``state`` (default: the environment's current state)."""
        self.pose(state)
        return self._renderer.render(self.data, self.framing(self._renderer.fovy))

    def close(self) -> None:
        self._renderer.close()


class EnvironmentViewer(EnvironmentScene):
    """Environment ``k`` in MuJoCo's passive viewer; :meth:`show` updates the window. Refused (:class:`InputError`)
    without a display; ``what`` names the caller in that message."""

    def __init__(self, env: TransportEnv, k: int = 0, *, what: str = "the viewer") -> None:
        require_display(what)
        import mujoco.viewer

        super().__init__(env, k)
        self.pose()
        before = set(threading.enumerate())
        self._handle = mujoco.viewer.launch_passive(self.model, self.data, show_left_ui=False, show_right_ui=False)
        self._threads = [thread for thread in threading.enumerate() if thread not in before]
        self._shown_at: float | None = None
        self.frame_camera()

    def is_running(self) -> bool:
        """Whether the window is still open (the user may close it)."""
        return self._handle.is_running()

    def new_episode(self) -> None:
        with self._handle.lock():
            super().new_episode()

    def frame_camera(self) -> None:
        """Point the viewer's camera at both robots and the object (the user may move it afterwards)."""
        camera = self.framing(float(self.model.vis.global_.fovy))
        with self._handle.lock():
            view = self._handle.cam
            view.type = camera.type
            view.lookat[:] = camera.lookat
            view.distance, view.azimuth, view.elevation = camera.distance, camera.azimuth, camera.elevation

    def show(self, state: np.ndarray | None = None, *, text: tuple[str, str] | None = None,
             real_time: bool = True) -> None:
        """Show ``state`` (default: the environment's current state), with ``text`` (two columns: labels, values)
        in the top-left corner; with ``real_time``, first wait until one control period has passed since the last
        call, so that the episode plays at its own speed."""
        if real_time and self._shown_at is not None:
            time.sleep(max(0.0, self._shown_at + self.env.control_period - time.perf_counter()))
        with self._handle.lock():
            self.pose(state)
        if text is not None:
            self._handle.set_texts((None, None, *text))
        self._handle.sync()
        self._shown_at = time.perf_counter()

    def close(self) -> None:
        """Close the window and wait for the viewer's thread to end (a process that exits while the viewer is still
        tearing its window down crashes)."""
        self._handle.close()
        for thread in self._threads:
            thread.join(timeout=10.0)
