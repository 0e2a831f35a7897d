"""Offscreen rendering to PNG and MP4, on machines without a GPU.

MuJoCo renders through OSMesa when ``MUJOCO_GL=osmesa`` (Debian's ``libosmesa6`` plus
PyOpenGL); importing :mod:`hybrid_transport` makes that the default (see its docstring).
"""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np

_HIDDEN_GROUP = 4


class FrameRenderer:
    """Renders RGB frames of a scene from a named camera; hidden catalog shapes stay hidden."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480, camera: str = "overview") -> None:
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._camera = camera
        self._option = mujoco.MjvOption()
        self._option.geomgroup[_HIDDEN_GROUP] = 0

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """An (height, width, 3) uint8 image of the current state."""
        self._renderer.update_scene(data, camera=self._camera, scene_option=self._option)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> "FrameRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def save_png(image: np.ndarray, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(path, image)
    return path


def save_video(frames: list[np.ndarray], path: str | Path, fps: int) -> Path:
    """Write frames as H.264 MP4 (imageio-ffmpeg ships its own ffmpeg binary)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.mimwrite(path, frames, fps=fps, macro_block_size=8)
    return path
