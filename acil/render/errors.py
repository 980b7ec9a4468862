"""The error of :mod:`acil.render`."""

from __future__ import annotations

from acgym.errors import ACILError


class RenderError(ACILError, ValueError):
    """Bad input to :func:`~acil.render.episodes.render_policies` or
    :func:`~acil.render.video.write_video`, or no way to render."""
