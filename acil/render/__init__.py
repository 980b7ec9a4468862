"""Side-by-side videos of policies on a constrained task, all from the same start.

:func:`render_policies` rolls out each policy (and, optionally, an expert demonstration) in the
task's constrained env and renders every panel offscreen with MuJoCo: Hopper and HalfCheetah
from their tracking camera, Wipe from robosuite's ``sideview`` camera, Maze2d from straight
above. :func:`write_video` writes the frames as a GIF (Pillow) or an MP4 (imageio-ffmpeg).

* Every action a policy proposes is executed through the task's constraint wrapper, so the
  simulator only ever receives feasible actions (the panels show projected behaviour).
* With demonstrations, episode ``k`` of every panel starts at demo ``demo + k``'s first state;
  the expert panel replays the demo's recorded states (set in the simulator, no action
  executed) where the env can be restored from an observation (Maze2d, Hopper, HalfCheetah),
  else (Wipe) it executes the demo's actions open loop, projected, from the demo's reset seed.
  Without demonstrations, episode ``k`` of every panel resets with ``seed + k``.
* Each panel is labelled with its name and running return; a panel whose episode has ended
  holds its last frame.

Headless rendering: on Linux, importing this package sets ``MUJOCO_GL`` to ``egl`` where a GPU
device is visible and to ``osmesa`` otherwise (Debian: ``apt-get install libosmesa6``), unless
it is set already or a display is present.

Modules: :mod:`~acil.render.scene` (the GL backend, cameras, the offscreen renderer),
:mod:`~acil.render.policies` (loading saved policies), :mod:`~acil.render.episodes` (the
rollouts and :func:`render_policies`), :mod:`~acil.render.video` (labelled panels side by side,
GIF / MP4 files) and :mod:`~acil.render.errors` (:class:`RenderError`).

Example:
    >>> from acil.render import render_policies, write_video
    >>> frames = render_policies("M+B", ["bc.zip", "dtwil_bc.zip"], labels=["BC", "DTWIL+BC"],
    ...                          experts="acil/maze2d-expert-v0", size=(128, 128))  # doctest: +SKIP
    >>> frames.shape  # doctest: +SKIP
    (121, 128, 384, 3)
    >>> write_video(frames, "maze.gif", fps=20)  # doctest: +SKIP
"""

# acil.render.scene sets MUJOCO_GL when it is imported (episodes imports it, on the first line
# below); no module of this package imports mujoco at import time, so the backend is chosen
# before mujoco reads it.
from acil.render.episodes import control_dt, render_policies
from acil.render.errors import RenderError
from acil.render.policies import load_policy
from acil.render.scene import WIPE_CAMERA, OffscreenRenderer, scene_view
from acil.render.video import (
    VIDEO_SUFFIXES,
    Panel,
    check_video_path,
    compose,
    parse_size,
    write_video,
)

__all__ = ["VIDEO_SUFFIXES", "WIPE_CAMERA", "OffscreenRenderer", "Panel", "RenderError",
           "check_video_path", "compose", "control_dt", "load_policy", "parse_size",
           "render_policies", "scene_view", "write_video"]
