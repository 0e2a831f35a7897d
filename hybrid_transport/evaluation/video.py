"""Record evaluation episodes of a batched :class:`~hybrid_transport.task.env.TransportEnv` as annotated MP4s.

:class:`EpisodeRecorder` records the first ``episodes`` episodes that the batch runs: environments
``0 .. episodes - 1`` from their first episode on (all start together), and, while fewer than ``episodes``
recordings have started, the next episode of an environment whose recorded episode ended; or, given ``select``,
exactly the episodes it names as pairs (environment, its episode number from 0), as an evaluation record names
them (``env_index``, ``episode_index``): replaying an evaluation records its failed episodes that way. Each frame is
rendered at 1280x720 by default from a camera that keeps both robots and the object in view
(:func:`~hybrid_transport.sim.rendering.framing_camera`), with an overlay: the controller and whether the
safety filter is on, the object (and its split), mass and friction, the episode time and the outcome
(``running`` until the end; the last frame, the episode's final state, is held for one second with the
outcome and the object's final distance to the goal). One video is written per episode:
``path`` itself when one episode is recorded, else ``STEM_1.mp4``, ``STEM_2.mp4``, ... beside it. An evaluation
that stops before its episodes end (Ctrl-C) removes the videos still recording (:meth:`EpisodeRecorder.abort`), so
that no MP4 without its index is left.
"""

from __future__ import annotations

import contextlib
from collections.abc import Collection
from pathlib import Path

import mujoco
import numpy as np

from hybrid_transport.sim.rendering import (
    VIDEO_HEIGHT,
    VIDEO_WIDTH,
    FrameRenderer,
    VideoWriter,
    draw_overlay,
    framing_camera,
)
from hybrid_transport.sim.scene import EpisodeParams
from hybrid_transport.task.env import TransportEnv
from hybrid_transport.task.env_api import FINAL_STATE_KEY, EnvOutput
from hybrid_transport.task.env_rendering import framed_bodies
from hybrid_transport.task.rewards import OUTCOMES

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
HOLD_SECONDS = 1.0


class EpisodeRecorder:
    """Renders and writes the first ``episodes`` episodes of ``env`` (module docstring)."""

    def __init__(
        self,
        env: TransportEnv,
        path: str | Path,
        episodes: int = 1,
        *,
        select: Collection[tuple[int, int]] | None = None,
        label: str = "",
        width: int = VIDEO_WIDTH,
        height: int = VIDEO_HEIGHT,
    ) -> None:
        self.select = None if select is None else frozenset(select)
        if self.select is not None:
            episodes = len(self.select)
        if episodes < 1:
            raise ValueError(f"video episodes must be >= 1, got {episodes}")
        self.env = env
        self.path = Path(path)
        self.episodes = episodes
        self._episode_index = [0] * env.num_envs  # each environment's current episode, from 0
        self.label = label
        self.fps = max(1, int(round(1.0 / env.control_period)))
        self._size = (width, height)
        self._data = mujoco.MjData(env.models[0])  # every environment's model has the same sizes
        self._bodies = framed_bodies(env)
        # one renderer per recorded environment: each has its own model (object shape, table height)
        self._renderers: dict[int, FrameRenderer] = {}
        self._writers: dict[int, VideoWriter] = {}
        self._params: dict[int, EpisodeParams] = {}
        self._start_time: dict[int, float] = {}
        self._started = 0
        self.written: list[Path] = []

    def start(self) -> None:
        """Call right after ``env.reset``: start recording the first episodes and render their first frames."""
        for k in range(self.env.num_envs) if self.select is not None else range(min(self.episodes, self.env.num_envs)):
            if self._wanted(k, 0):
                self._open(k)

    def capture(self, out: EnvOutput) -> None:
        """Call after each ``env.step``: a frame of each recorded episode; close the ones that ended."""
        for k in list(self._writers):
            if out.done[k]:
                goal_distance = float(out.info["goal_distance"][k])
                outcome = f"{OUTCOMES[int(out.info['outcome'][k])]} ({goal_distance:.2f} m from the goal)"
                frame = self._frame(k, out.info[FINAL_STATE_KEY][k], outcome)
                for _ in range(int(round(HOLD_SECONDS * self.fps))):
                    self._writers[k].append(frame)
                self.written.append(self._writers.pop(k).close())
            else:
                self._writers[k].append(self._frame(k, self.env._state[k], "running"))
        for k in np.flatnonzero(out.done):
            self._episode_index[k] += 1
            if self._started < self.episodes and self._wanted(int(k), self._episode_index[k]):
                self._open(int(k))

    def _wanted(self, k: int, episode: int) -> bool:
        """Whether environment ``k``'s episode number ``episode`` is recorded: one of ``select``, else (the first
        episodes) any episode while fewer than ``episodes`` recordings have started."""
        return (k, episode) in self.select if self.select is not None else self._started < self.episodes

    def finish(self) -> list[Path]:
        """Close what is still recording (an episode the evaluation did not need to finish) and the renderer."""
        for k in list(self._writers):
            self.written.append(self._writers.pop(k).close())
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
        return self.written

    def abort(self) -> None:
        """Remove what is still recording and close the renderers: for a run interrupted mid-episode. An
        interrupt inside the writer leaves imageio's encoder broken, so the open file cannot be finalised and would
        stay an MP4 without its index; the episodes already closed are complete and stay."""
        for k in list(self._writers):
            writer = self._writers.pop(k)
            with contextlib.suppress(Exception):  # the encoder may already be dead
                writer.close()
            writer.path.unlink(missing_ok=True)
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    def _open(self, k: int) -> None:
        self._started += 1
        path = self.path if self.episodes == 1 else self.path.with_name(f"{self.path.stem}_{self._started}.mp4")
        self._writers[k] = VideoWriter(path, fps=self.fps)
        self._params[k] = self.env.episode_params[k]
        self._start_time[k] = float(self.env._state[k, 0])
        if k not in self._renderers:
            self._renderers[k] = FrameRenderer(self.env.models[k], width=self._size[0], height=self._size[1])
        self._writers[k].append(self._frame(k, self.env._state[k], "running"))

    def _frame(self, k: int, state: np.ndarray, outcome: str) -> np.ndarray:
        """Environment ``k`` rendered in ``state`` (full physics; its first entry is the simulation time)."""
        model = self.env.models[k]
        mujoco.mj_setState(model, self._data, state, _STATE_SPEC)
        mujoco.mj_forward(model, self._data)
        renderer = self._renderers[k]
        image = renderer.render(self._data, framing_camera(self._data.xpos[self._bodies], renderer.fovy))
        params = self._params[k]
        split = "family" if params.instance is not None else self.env.scenario.catalog[params.object_name].split
        elapsed = float(state[0]) - self._start_time[k]
        filter_state = "on" if self.env.safety_filter_enabled else "off"
        lines = [
            f"controller: {self.label or 'unnamed'}   safety filter: {filter_state}",
            f"object: {params.object_name} ({split})   mass {params.mass:.2f} kg   friction {params.friction:.2f}",
            f"t = {elapsed:5.2f} s / {self.env.episode_steps * self.env.control_period:.1f} s",
            f"outcome: {outcome}",
        ]
        return draw_overlay(image, lines)
