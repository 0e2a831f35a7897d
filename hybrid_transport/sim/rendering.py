"""Offscreen rendering to PNG and MP4, on machines without a GPU.

MuJoCo renders through OSMesa when ``MUJOCO_GL=osmesa`` (Debian's ``libosmesa6`` plus
PyOpenGL); importing :mod:`hybrid_transport` makes that the default (see its docstring).
OSMesa renders on the CPU, where shadows cost most of a frame (measured here at 1280x720: about
350 ms a frame with shadows, 55 ms without), so frames are rendered without shadows unless asked.

Videos are 1280x720 by default. :func:`framing_camera` gives a free camera that keeps a set of
points (both robots and the object) in view; :func:`draw_overlay` writes text lines onto a frame;
:class:`VideoWriter` streams frames into an MP4 without holding the episode in memory.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

_HIDDEN_GROUP = 4
VIDEO_WIDTH, VIDEO_HEIGHT = 1280, 720
#: the view direction of the framing camera (degrees), the overview camera's: from the front right, above
VIEW_AZIMUTH, VIEW_ELEVATION = 131.0, -26.0


def framing_camera(
    points: np.ndarray,
    fovy_deg: float,
    *,
    padding: float = 0.25,
    azimuth: float = VIEW_AZIMUTH,
    elevation: float = VIEW_ELEVATION,
) -> mujoco.MjvCamera:
    """A free camera that sees every one of ``points`` (k, 3).

    It looks at the centre c of the points' bounding box from (``azimuth``, ``elevation``), at the distance
    where a sphere of radius r = max |p - c| + ``padding`` (m; the bodies' extent around their origins) fills
    the vertical field of view: ``d = r / sin(fovy / 2)``. The horizontal field of a landscape frame is wider,
    so the sphere, and every point in it, is in view.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    radius = float(np.linalg.norm(points - centre, axis=1).max()) + padding
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = centre
    camera.distance = radius / np.sin(np.radians(fovy_deg) / 2)
    camera.azimuth = azimuth
    camera.elevation = elevation
    return camera


class FrameRenderer:
    """Renders RGB frames of a scene from a named camera or a given free camera; hidden catalog shapes stay hidden."""

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = VIDEO_WIDTH,
        height: int = VIDEO_HEIGHT,
        camera: str = "overview",
        *,
        shadows: bool = False,
    ) -> None:
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._camera = camera
        self._shadows = shadows
        self._option = mujoco.MjvOption()
        self._option.geomgroup[_HIDDEN_GROUP] = 0
        self.fovy = float(model.vis.global_.fovy)

    def render(self, data: mujoco.MjData, camera: mujoco.MjvCamera | str | None = None) -> np.ndarray:
        """An (height, width, 3) uint8 image of the current state, from ``camera`` (default: the renderer's)."""
        self._renderer.update_scene(data, camera=self._camera if camera is None else camera, scene_option=self._option)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self._shadows
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def draw_overlay(image: np.ndarray, lines: list[str]) -> np.ndarray:
    """``image`` with ``lines`` of white text on a dark translucent panel in its top-left corner."""
    height = image.shape[0]
    font = ImageFont.load_default(size=max(12, height // 30))
    canvas = Image.fromarray(image).convert("RGBA")
    panel = Image.new("RGBA", canvas.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(panel)
    margin = height // 60
    spacing = int(font.size * 1.35)
    width = max(int(draw.textlength(line, font=font)) for line in lines) if lines else 0
    draw.rectangle((margin, margin, 3 * margin + width, 2 * margin + spacing * len(lines)), fill=(0, 0, 0, 150))
    for i, line in enumerate(lines):
        draw.text((2 * margin, int(1.5 * margin) + i * spacing), line, font=font, fill=(255, 255, 255, 255))
    return np.asarray(Image.alpha_composite(canvas, panel).convert("RGB"))


class VideoWriter:
    """Streams frames into an H.264 MP4 (imageio-ffmpeg ships its own ffmpeg binary)."""

    def __init__(self, path: str | Path, fps: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = imageio.get_writer(self.path, fps=fps, macro_block_size=8)

    def append(self, frame: np.ndarray) -> None:
        self._writer.append_data(frame)

    def close(self) -> Path:
        self._writer.close()
        return self.path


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
