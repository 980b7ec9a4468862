"""Rollouts of the panels: each policy (and the expert's demo) from the same start, rendered.

:func:`render_policies` rolls out each policy (and, optionally, an expert demonstration) in the
task's constrained env, draws every step it keeps with an
:class:`~acil.render.scene.OffscreenRenderer` into a :class:`~acil.render.video.Panel`, and
returns the panels side by side (:func:`~acil.render.video.compose`).

* Every action a policy proposes is executed through the task's constraint wrapper, so the
  simulator only ever receives feasible actions (the panels show projected behaviour).
* With demonstrations, episode ``k`` of every panel starts at demo ``demo + k``'s first state;
  the expert panel replays the demo's recorded states (set in the simulator, no action
  executed) where the env can be restored from an observation (Maze2d, Hopper, HalfCheetah),
  else (Wipe) it executes the demo's actions open loop, projected, from the demo's reset seed.
  Without demonstrations, episode ``k`` of every panel resets with ``seed + k``.
* A panel whose episode has ended holds its last frame.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from acil.render.errors import RenderError
from acil.render.policies import _check_policy_fits, _default_label, load_policy
from acil.render.scene import OffscreenRenderer, scene_view
from acil.render.video import Panel, compose


def control_dt(env) -> float:
    """Simulated seconds per env step (Wipe: robosuite's control period)."""
    base = env.unwrapped
    rs_env = getattr(base, "rs_env", None)
    if rs_env is not None:
        return 1.0 / float(rs_env.control_freq)
    return float(getattr(base, "dt", 0.05))


class _Drawer:
    """Frames of one panel's episode in ``env``, with the trail of the points it tracked."""

    def __init__(self, renderer: OffscreenRenderer, env):
        self.renderer, self.env = renderer, env
        self.trail: list[np.ndarray] = []

    def track(self) -> None:
        """Remember where the tracked point is now (a no-op for envs without one)."""
        point = scene_view(self.env).trail
        if point is not None:
            self.trail.append(point)

    def __call__(self) -> np.ndarray:
        return self.renderer.render(scene_view(self.env), self.trail)


def _run_actions(env, panel: Panel, draw: _Drawer, obs, act: Callable[[Any, int], Any],
                 max_steps: int, every: int) -> None:
    """Step ``env`` with ``act(obs, t)`` (through its constraint wrapper) until the episode
    ends or ``max_steps``, adding a frame every ``every`` steps and the last."""
    draw.track()
    panel.add(draw(), 0.0)
    total = 0.0
    for t in range(max_steps):
        obs, reward, terminated, truncated, _ = env.step(np.asarray(act(obs, t)))
        draw.track()
        total += float(reward)
        last = terminated or truncated or t + 1 == max_steps
        if (t + 1) % every == 0 or last:
            panel.add(draw(), total)
        if last:
            return


def _replay_states(env, panel: Panel, draw: _Drawer, demo, seed: int, max_steps: int,
                   every: int) -> None:
    """Show ``demo``'s recorded states: the env starts at the demo's first state, then its
    simulator is set to each recorded state (nothing is executed). An x position that the
    observation leaves out (Hopper, HalfCheetah) is integrated from the observed x velocity,
    so the body moves on over the floor."""
    from gymnasium.envs.mujoco import MujocoEnv

    from acgym.envs.maze import Maze2dEnv
    from surrogate.episode import reset_to_expert_start

    base = env.unwrapped
    obs = np.asarray(demo.obs, dtype=np.float64)
    n = min(len(obs) - 1, max_steps)
    returns = np.concatenate([[0.0], np.cumsum(np.asarray(demo.rews, dtype=np.float64))])
    reset_to_expert_start(env, demo, seed)
    if isinstance(base, Maze2dEnv):  # [x, y, vx, vy, goal]: the goal stays the episode's
        point = base._maze_env.point_env

        def set_state(t: int) -> None:
            point.set_state(obs[t, :2], obs[t, 2:4])
    elif isinstance(base, MujocoEnv) and getattr(
            base, "_exclude_current_positions_from_observation", False):
        k = base.model.nq - 1  # obs = [qpos[1:], qvel]
        x = np.concatenate([[0.0], np.cumsum((obs[1:, k] + obs[:-1, k]) / 2 * base.dt)])

        def set_state(t: int) -> None:
            base.set_state(np.concatenate([[x[t]], obs[t, :k]]), obs[t, k:])
    else:
        raise RenderError(f"cannot replay the states of {type(base).__name__}; its demos are "
                          "shown by their actions instead")
    for t in range(n + 1):
        set_state(t)
        draw.track()
        if t % every == 0 or t == n:
            panel.add(draw(), returns[t])


def render_policies(
    task: str,
    policies: Sequence[Any],
    labels: Sequence[str] | None = None,
    experts: Any = None,
    *,
    episodes: int = 1,
    demo: int = 0,
    seed: int = 0,
    max_steps: int | None = None,
    size: tuple[int, int] = (160, 160),
    fps: float = 20.0,
    every: int | None = None,
) -> np.ndarray:
    """Roll out ``policies`` (and the expert) from the same starts and render them side by side.

    Args:
        task: a task id or label, e.g. ``"ACIL/Maze2d-MB-v0"`` or ``"M+B"``.
        policies: saved policies (paths, read by :func:`load_policy`) or objects with SB3's
            ``predict``; executed deterministically behind the task's constraint wrapper.
        labels: one name per policy (default: from the file names).
        experts: demonstrations (dataset id, path, ``Dataset`` or list of ``Trajectory``):
            adds the expert panel first, and every panel starts at the demo's first state.
        episodes: episodes per panel, one after the other in the video.
        demo: the demo of the first episode (episode ``k`` uses demo ``demo + k``).
        seed: reset seed of the first episode (episode ``k``: ``seed + k``).
        max_steps: steps per episode at most (default: the env's own limit).
        size: ``(W, H)`` of one panel in pixels.
        fps: frames per second the video will play at.
        every: env steps per frame (default: real time at ``fps``).

    Returns:
        ``(T, H, W * k, 3)`` uint8 frames, ``k`` = the number of panels.

    Raises:
        RenderError: bad arguments, a policy that does not fit the task, nothing to render.
        UnknownTaskError: an unknown task.
    """
    import gymnasium as gym

    from acgym.tasks import get_task
    from baselines.common import as_trajectories
    from surrogate.episode import reset_to_expert_start, supports_initial_state

    spec = get_task(task)
    if not policies and experts is None:
        raise RenderError("nothing to render: give at least one policy or the experts")
    if labels is not None and len(labels) > len(policies):
        raise RenderError(f"{len(labels)} labels for {len(policies)} policies; give at most "
                          "one --label per --policy")
    for name, value, low in (("episodes", episodes, 1), ("demo", demo, 0),
                             ("max_steps", max_steps, 1), ("every", every, 1)):
        if value is not None and int(value) < low:
            raise RenderError(f"--{name.replace('_', '-')} must be >= {low}, got {value}")
    if not fps > 0:
        raise RenderError(f"--fps must be > 0, got {fps}")
    width, height = int(size[0]), int(size[1])
    names = [labels[k] if labels and k < len(labels) else _default_label(p, k)
             for k, p in enumerate(policies)]
    loaded = [load_policy(p) if isinstance(p, (str, os.PathLike)) else p for p in policies]
    demos = None if experts is None else as_trajectories(experts)
    if demos is not None and demo + episodes > len(demos):
        raise RenderError(f"--demo {demo} with --episodes {episodes} needs {demo + episodes} "
                          f"demos; the experts hold {len(demos)}")

    env = gym.make(spec.id)  # the constraint wrapper projects every executed action
    renderer = OffscreenRenderer(width, height)
    try:
        for name, policy in zip(names, loaded):
            _check_policy_fits(policy, name, env)
        limit = int(max_steps or getattr(env.unwrapped, "max_episode_steps", None)
                    or getattr(env.unwrapped, "horizon", None) or 1000)
        every = int(every) if every else max(1, round(1.0 / (control_dt(env) * fps)))
        replay = demos is not None and supports_initial_state(env)
        panels = [Panel(name) for name in names]
        if demos is not None:
            panels.insert(0, Panel("expert" if replay else "expert actions, open loop"))
        for k in range(int(episodes)):
            ep_seed = int(seed) + k
            traj = None if demos is None else demos[demo + k]

            def reset(traj=traj, ep_seed=ep_seed):
                if traj is None:
                    return env.reset(seed=ep_seed)[0]
                return reset_to_expert_start(env, traj, ep_seed)

            if traj is not None and replay:
                _replay_states(env, panels[0], _Drawer(renderer, env), traj, ep_seed, limit,
                               every)
            elif traj is not None:
                acts = np.asarray(traj.acts)
                _run_actions(env, panels[0], _Drawer(renderer, env), reset(),
                             lambda obs, t, acts=acts: acts[t], min(limit, len(acts)), every)
            for panel, policy in zip(panels[len(panels) - len(loaded):], loaded):
                _run_actions(env, panel, _Drawer(renderer, env), reset(),
                             lambda obs, t, p=policy: p.predict(obs, deterministic=True)[0],
                             limit, every)
            _pad_episode(panels)
    finally:
        renderer.close()
        env.close()
    return compose(panels)


def _pad_episode(panels: list[Panel]) -> None:
    """Hold each panel's last frame until the longest episode ends."""
    longest = max(len(p.frames) for p in panels)
    for panel in panels:
        while len(panel.frames) < longest:
            panel.add(panel.frames[-1], panel.returns[-1])

