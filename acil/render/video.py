"""Frames to files: the labelled panels side by side, and the GIF or MP4 they are written to.

A :class:`Panel` is one column of the video; :func:`compose` labels each panel with its name
and running return and puts them side by side, and :func:`write_video` writes the frames as a
GIF (Pillow) or an MP4 (imageio-ffmpeg). :func:`check_video_path` and :func:`parse_size` check
the command line's ``--out`` and ``--size`` before any rendering starts.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from acil.render.errors import RenderError

VIDEO_SUFFIXES = (".gif", ".mp4")


@dataclass
class Panel:
    """One column of the video: its label, frames ``(H, W, 3)`` and the running return at
    each frame."""

    label: str
    frames: list[np.ndarray] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)

    def add(self, frame: np.ndarray, ret: float) -> None:
        self.frames.append(frame)
        self.returns.append(float(ret))


def check_video_path(path: str | os.PathLike) -> Path:
    """``path`` as a Path if :func:`write_video` can write it: a ``.gif``, or an ``.mp4``
    where imageio-ffmpeg is installed; else :class:`RenderError`."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise RenderError(f"--out {path}: the video must end in .gif or .mp4, got "
                          f"{path.suffix or 'no suffix'!r}")
    if path.suffix.lower() == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise RenderError(f"--out {path}: writing .mp4 needs imageio-ffmpeg (pip install "
                          "imageio-ffmpeg, or pip install 'acil[video]'); or write a .gif")
    return path


def parse_size(text: str) -> tuple[int, int]:
    """``"WxH"`` -> ``(W, H)``, each between 16 and 2048 pixels."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise RenderError(f"--size {text!r}: give WIDTHxHEIGHT in pixels, e.g. 160x160") from None
    if not (16 <= width <= 2048 and 16 <= height <= 2048):
        raise RenderError(f"--size {text!r}: width and height must be 16 to 2048 pixels")
    return width, height


def _font(height: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=max(8, height // 14))
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        return ImageFont.load_default()


def _label(frames: np.ndarray, text: list[str], font) -> np.ndarray:
    """Write ``text[t]`` in the top-left corner of ``frames[t]`` (``(T, H, W, 3)``)."""
    from PIL import Image, ImageDraw

    out = np.empty_like(frames)
    for t, frame in enumerate(frames):
        image = Image.fromarray(frame)
        ImageDraw.Draw(image).multiline_text((3, 2), text[t], font=font, fill=(255, 255, 255),
                                             stroke_width=1, stroke_fill=(0, 0, 0), spacing=1)
        out[t] = np.asarray(image)
    return out


def compose(panels: Sequence[Panel]) -> np.ndarray:
    """The panels side by side, each labelled with its name and running return.

    Returns:
        ``(T, H, W * k, 3)`` uint8 (``T`` frames per panel, all the same).
    """
    if importlib.util.find_spec("PIL") is None:  # no Pillow: the panels without text
        return np.concatenate([np.stack(p.frames) for p in panels], axis=2)
    columns = []
    for k, panel in enumerate(panels):
        frames = np.stack(panel.frames)
        text = [f"{panel.label}\nreturn {r:.1f}" for r in panel.returns]
        frames = _label(frames, text, _font(frames.shape[1]))
        if k:
            frames[:, :, 0] = 40  # a dark line between panels
        columns.append(frames)
    return np.concatenate(columns, axis=2)


def write_video(frames: np.ndarray, path: str | os.PathLike, fps: float = 20.0) -> Path:
    """Write ``frames`` ``(T, H, W, 3)`` uint8 as a looping GIF (``.gif``) or an H.264 MP4
    (``.mp4``, needs imageio-ffmpeg), atomically.

    Raises:
        RenderError: another suffix, bad frames, or an MP4 without imageio-ffmpeg.
    """
    from acgym.io_utils import atomic_path

    path = check_video_path(path)
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or not len(frames):
        raise RenderError(f"frames must be (T, H, W, 3) uint8 with T >= 1, got "
                          f"{frames.shape} {frames.dtype}")
    if not fps > 0:
        raise RenderError(f"--fps must be > 0, got {fps}")
    if path.suffix.lower() == ".gif":
        import imageio.v3 as iio

        with atomic_path(path, suffix=".gif") as tmp:
            iio.imwrite(tmp, frames, extension=".gif", duration=1000.0 / fps, loop=0)
        return path
    import imageio.v2 as imageio

    even = np.pad(frames, ((0, 0), (0, frames.shape[1] % 2), (0, frames.shape[2] % 2), (0, 0)))
    with atomic_path(path, suffix=".mp4") as tmp:
        imageio.mimwrite(tmp, list(even), format="FFMPEG", fps=fps, codec="libx264",
                         macro_block_size=1, pixelformat="yuv420p")
    return path
