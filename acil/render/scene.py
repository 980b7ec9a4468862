"""Offscreen MuJoCo frames of the envs: the GL backend, the cameras and the renderer.

:func:`scene_view` says what to draw an env from (Hopper and HalfCheetah: their tracking
camera, Wipe: robosuite's ``sideview`` camera, Maze2d: straight above); an
:class:`OffscreenRenderer` draws it as ``(H, W, 3)`` uint8.

Headless rendering: on Linux, importing this module (which ``import acil.render`` does) sets
``MUJOCO_GL`` to ``egl`` where a GPU device is visible and to ``osmesa`` otherwise (Debian:
``apt-get install libosmesa6``), unless it is set already or a display is present. Nothing
here imports mujoco at import time, so the choice is made before mujoco reads it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acil.render.errors import RenderError


def _default_gl_backend() -> None:
    """On Linux, choose a headless OpenGL backend for MuJoCo unless one is chosen or a display
    exists (macOS and Windows need none)."""
    if not sys.platform.startswith("linux") or os.environ.get("MUJOCO_GL") or os.environ.get(
            "DISPLAY"):
        return
    gpu = Path("/dev/nvidia0").exists() or any(Path("/dev/dri").glob("renderD*"))
    os.environ["MUJOCO_GL"] = "egl" if gpu else "osmesa"


_default_gl_backend()

#: robosuite camera of the Wipe panels.
WIPE_CAMERA = "sideview"


@dataclass
class _View:
    """What one frame is drawn from: a MuJoCo model, its data and a camera."""

    model: Any
    data: Any
    camera: Any  # mujoco.MjvCamera
    trail: np.ndarray | None = None
    """``(3,)`` a point to leave a trail of (the maze's ball), or None."""


def _camera(model, name: str | None = None, **free) -> Any:
    import mujoco

    cam = mujoco.MjvCamera()
    if name is not None:
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        return cam
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = free.get("lookat", model.stat.center)
    cam.distance = free.get("distance", 1.5 * model.stat.extent)
    cam.elevation = free.get("elevation", -20.0)
    cam.azimuth = free.get("azimuth", 90.0)
    return cam


def scene_view(env) -> _View:
    """The model, data and camera to draw ``env`` (any wrapping) from now.

    Raises:
        RenderError: not a MuJoCo-based env this module knows.
    """
    from gymnasium.envs.mujoco import MujocoEnv

    from acgym.envs.maze import Maze2dEnv
    from acgym.envs.wipe import WipeEnv

    base = env.unwrapped
    if isinstance(base, Maze2dEnv):
        maze = base._maze_env
        maze.update_target_site_pos()  # the goal marker where the observation puts the goal
        model = maze.point_env.model
        half = max(base.geometry.extent[1], base.geometry.extent[3]) * 1.05
        fovy = np.radians(model.vis.global_.fovy)
        top = _camera(model, lookat=(0.0, 0.0, 0.0), distance=half / np.tan(fovy / 2),
                      elevation=-90.0, azimuth=90.0)
        ball = np.array([*maze.point_env.data.qpos[:2], 0.05])
        return _View(model, maze.point_env.data, top, trail=ball)
    if isinstance(base, WipeEnv):  # robosuite may rebuild its model on reset: read it now
        sim = base.rs_env.sim
        return _View(sim.model._model, sim.data._data, _camera(sim.model._model, WIPE_CAMERA))
    if isinstance(base, MujocoEnv):
        import mujoco

        tracked = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0
        return _View(base.model, base.data, _camera(base.model, "track" if tracked else None))
    raise RenderError(f"cannot render {type(base).__name__}: acil render draws the MuJoCo-based "
                      "envs (Maze2d, Hopper, HalfCheetah, Wipe and gymnasium MujocoEnv)")


def _gl_context(width: int, height: int) -> Any:
    backend = os.environ.get("MUJOCO_GL", "glfw").lower()
    try:
        if backend == "osmesa":
            from mujoco.osmesa import GLContext
        elif backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.glfw import GLContext
        return GLContext(width, height)
    except Exception as exc:  # noqa: BLE001 - a missing GL library surfaces in many ways
        hint = ("install OSMesa (Debian: apt-get install -y libosmesa6)" if backend == "osmesa"
                else "set MUJOCO_GL=osmesa on a machine without a GPU or display")
        raise RenderError(f"MUJOCO_GL={backend}: no OpenGL context ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''}); {hint}") from None


class OffscreenRenderer:
    """RGB frames of MuJoCo scenes, ``render(view) -> (H, W, 3) uint8``; rebuilds its MuJoCo
    render context when the model changes (robosuite's hard resets)."""

    def __init__(self, width: int, height: int):
        self.width, self.height = int(width), int(height)
        self._gl = _gl_context(self.width, self.height)
        self._model = self._con = self._scene = None

    def _use(self, model) -> None:
        import mujoco

        self._gl.make_current()
        if model is self._model:
            return
        if self._con is not None:
            self._con.free()
        glob = model.vis.global_
        glob.offwidth, glob.offheight = max(glob.offwidth, self.width), max(glob.offheight,
                                                                             self.height)
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=10_000)
        self._model = model

    def render(self, view: _View, trail: Sequence[np.ndarray] = ()) -> np.ndarray:
        """The frame of ``view``, with a small dot at each point of ``trail`` (each ``(3,)``):
        ``(H, W, 3)`` uint8, top row first."""
        import mujoco

        self._use(view.model)
        scene = self._scene
        mujoco.mjv_updateScene(view.model, view.data, mujoco.MjvOption(), None, view.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        room = scene.maxgeom - scene.ngeom
        for point in list(trail)[-room:] if room > 0 else []:
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.array([0.035, 0.0, 0.0]), np.asarray(point, np.float64),
                                np.eye(3).ravel(), np.array([1.0, 0.8, 0.2, 1.0], np.float32))
            scene.ngeom += 1
        rect = mujoco.MjrRect(0, 0, self.width, self.height)
        mujoco.mjr_render(rect, self._scene, self._con)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, rect, self._con)
        return rgb[::-1].copy()

    def close(self) -> None:
        """Free the contexts (safe to call twice)."""
        if self._con is not None:
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

