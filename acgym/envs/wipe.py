"""robosuite ``Wipe`` (Panda, OSC pose control) as a plain Gymnasium env with a flat observation.

The base task of the W+B and W+L2 benchmarks. robosuite is built headless with
``ignore_done=True`` so that this class, not robosuite, decides how an episode ends:

* ``terminated``: robosuite's own early-termination rule (``Wipe._check_terminated``): an arm
  link touches something (the table), a joint comes within 0.1 rad of its limit, or every
  marker is wiped. It is only applied when ``task_config["early_terminations"]`` is true (the
  default).
* ``truncated``: ``horizon`` steps elapsed without termination.

Observation (default task config, 55 entries, float64): robosuite's ``robot0_proprio-state``
(47) followed by its ``object-state`` (8), each the concatenation of its keys in robosuite's
order. ``WipeEnv.obs_slices`` maps each key to its slice; ``docs/wipe.md`` lists them. With the
default ``use_condensed_obj_obs=True`` the object state is a summary of the remaining markers
(proportion wiped, radius, centroid, gripper-to-centroid), so its size does not depend on
``num_markers``.

Example:
    >>> env = WipeEnv(horizon=500)  # doctest: +SKIP
    >>> obs, info = env.reset(seed=0)  # doctest: +SKIP
    >>> obs.shape, env.action_space.shape  # doctest: +SKIP
    ((55,), (6,))
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np

from acgym.errors import ACILError
from acgym.validation import as_action

#: Action size of Panda + WipingGripper under the default (OSC_POSE arm) composite controller.
WIPE_ACTION_DIM = 6

#: Episode length used by the paper (ten 500-step demonstrations).
WIPE_HORIZON = 500

#: robosuite observation groups that make up the flat observation, in this order.
OBS_GROUPS = ("robot0_proprio-state", "object-state")

#: ``suite.make`` arguments that this class fixes itself; passing them is an error.
_FIXED_KWARGS = frozenset(
    {
        "env_name",
        "robots",
        "has_renderer",
        "has_offscreen_renderer",
        "use_camera_obs",
        "use_object_obs",
        "ignore_done",
        "seed",
    }
)

#: The name of robosuite's logger (``robosuite.utils.log_utils.DefaultLogger``).
ROBOSUITE_LOGGER = "robosuite_logs"

_compat_patched = False


@contextlib.contextmanager
def _robosuite_warnings_only() -> Iterator[None]:
    """Hold robosuite's logger at WARNING while a robosuite env is built or reset (robosuite
    prints an INFO line, "Loading controller configuration ...", each time it loads the robot,
    so every evaluation episode would print one); its level is restored after, and a level set
    above INFO is kept."""
    logger = logging.getLogger(ROBOSUITE_LOGGER)
    before = logger.level
    if logger.getEffectiveLevel() < logging.WARNING:
        logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(before)


def _patch_robosuite_for_mujoco() -> None:
    """Make robosuite 1.5.2 run on a MuJoCo whose Python API changed (3.17 here, and 4.x).

    Two incompatibilities, both found on the installed mujoco 3.17:

    1. ``MjModel.get_joint_qpos_addr`` / ``get_joint_qvel_addr`` test
       ``joint_type in (mjJNT_HINGE, mjJNT_SLIDE)``; the enum's ``__eq__`` no longer equals a
       numpy integer, so the assertion fails for every hinge joint (the "assertion on joint
       types" at reset).
    2. ``Controller.update`` calls ``mj_fullM(m, dst, d.qM)``; ``MjData.qM`` is gone and the
       signature is now ``mj_fullM(m, d, dst)``.

    Both methods are replaced by equivalents that compare integers and call the new signature.
    Checked against unpatched robosuite on mujoco 3.3.7: a seeded rollout agrees to 1e-13 until
    the wiper first touches the table (contact physics differ between the MuJoCo versions
    themselves). Applied only when ``mujoco.MjData`` lacks ``qM``; idempotent.
    """
    global _compat_patched
    import mujoco

    if _compat_patched or hasattr(mujoco.MjData, "qM"):
        return
    from robosuite.controllers.parts import controller as rs_controller
    from robosuite.utils import binding_utils

    ndim_qpos = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4}
    ndim_qvel = {int(mujoco.mjtJoint.mjJNT_FREE): 6, int(mujoco.mjtJoint.mjJNT_BALL): 3}

    def _addr(model, name, addresses, ndims):
        joint_id = model.joint_name2id(name)
        ndim = ndims.get(int(model.jnt_type[joint_id]), 1)
        start = addresses[joint_id]
        return start if ndim == 1 else (start, start + ndim)

    def get_joint_qpos_addr(self, name):
        return _addr(self, name, self.jnt_qposadr, ndim_qpos)

    def get_joint_qvel_addr(self, name):
        return _addr(self, name, self.jnt_dofadr, ndim_qvel)

    def update(self, force=False):  # robosuite 1.5.2 Controller.update, new mj_fullM call
        if self.new_update or force:
            if force or not self.lite_physics:
                self.sim.forward()
            if self.ref_name is not None:
                self.update_reference_data()
            self.joint_pos = np.array(self.sim.data.qpos[self.qpos_index])
            self.joint_vel = np.array(self.sim.data.qvel[self.qvel_index])
            nv = self.sim.model.nv
            mass_matrix = np.zeros((nv, nv), dtype=np.float64)
            mujoco.mj_fullM(self.sim.model._model, self.sim.data._data, mass_matrix)
            self.mass_matrix = mass_matrix[self.qvel_index, :][:, self.qvel_index]
            self.new_update = False

    binding_utils.MjModel.get_joint_qpos_addr = get_joint_qpos_addr
    binding_utils.MjModel.get_joint_qvel_addr = get_joint_qvel_addr
    rs_controller.Controller.update = update
    _compat_patched = True


class WipeEnv(gym.Env):
    """robosuite ``Wipe`` with a Panda arm, 6-D OSC pose deltas and a flat float64 observation.

    Reward: robosuite's dense (``reward_shaping=True``) reward, normalised with
    ``reward_scale=1.0`` (robosuite's defaults), so one wiped marker is worth about 1.4 at
    ``horizon=500``; the scripted expert (``acgym.experts.wipe_expert``) scores about 145-165
    and the paper's constrained agents 61-91. robosuite scales every step's reward by
    ``horizon / (num_markers * 50 + horizon * 25.51)``, so the scale depends on ``horizon``.

    Args:
        horizon: steps before ``truncated`` (also handed to robosuite, whose reward
            normalisation uses it). Default 500, as in the paper.
        render_mode: only ``None`` is supported (headless).
        **robosuite_kwargs: passed to ``robosuite.make("Wipe", ...)``, e.g. ``task_config``,
            ``controller_configs``, ``reward_scale``, ``reward_shaping``,
            ``initialization_noise``, ``hard_reset``. The keys in ``_FIXED_KWARGS`` are set by
            this class and may not be passed.

    Attributes:
        obs_keys: robosuite observation keys in the flat observation, in order.
        obs_slices: key -> ``slice`` into the flat observation.
        rs_env: the underlying robosuite environment.

    Raises:
        ValueError: bad ``horizon``, unsupported ``render_mode``, a fixed kwarg passed, or a
            controller whose action size is not 6.
    """

    metadata = {"render_modes": []}

    def __init__(
        self, horizon: int = WIPE_HORIZON, render_mode: str | None = None, **robosuite_kwargs: Any
    ):
        if render_mode is not None:
            raise ValueError(
                f"WipeEnv is headless and supports only render_mode=None, got {render_mode!r}"
            )
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"WipeEnv horizon must be a positive int, got {horizon!r}")
        fixed = sorted(_FIXED_KWARGS & set(robosuite_kwargs))
        if fixed:
            raise ValueError(
                f"WipeEnv sets {fixed} itself; remove them from the keyword arguments "
                "(seed through reset(seed=...))"
            )
        _patch_robosuite_for_mujoco()
        import robosuite

        self.render_mode = None
        self.horizon = int(horizon)
        with _robosuite_warnings_only():
            self.rs_env = robosuite.make(
                "Wipe",
                robots="Panda",
                has_renderer=False,
                has_offscreen_renderer=False,
                use_camera_obs=False,
                use_object_obs=True,
                ignore_done=True,
                horizon=self.horizon,
                **robosuite_kwargs,
            )
        if self.rs_env.action_dim != WIPE_ACTION_DIM:
            dim = self.rs_env.action_dim
            self.rs_env.close()
            raise ValueError(
                f"WipeEnv expects a {WIPE_ACTION_DIM}-D action (OSC_POSE arm, no gripper DOF); "
                f"the given controller_configs give {dim}"
            )
        self.obs_keys, self.obs_slices = self._layout(self.rs_env._get_observations())
        obs_dim = self.obs_slices[self.obs_keys[-1]].stop
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (WIPE_ACTION_DIM,), np.float32)
        self._t = 0
        self._episode_over = True  # step() before the first reset() is an error

    # ------------------------------------------------------------------ observation

    def _layout(self, rs_obs: dict) -> tuple[list[str], dict[str, slice]]:
        """Keys of ``OBS_GROUPS`` in robosuite's concatenation order, and their slices."""
        keys, slices, start = [], {}, 0
        for group in OBS_GROUPS:
            modality = group.removesuffix("-state")
            group_keys = [
                name
                for name, ob in self.rs_env._observables.items()
                if ob.modality == modality and ob.is_enabled() and ob.is_active()
            ]
            group_start = start
            for name in group_keys:
                size = int(np.size(rs_obs[name]))
                slices[name] = slice(start, start + size)
                keys.append(name)
                start += size
            if start - group_start != np.size(rs_obs[group]):
                raise ACILError(
                    f"WipeEnv: robosuite's {group!r} has {np.size(rs_obs[group])} entries but its "
                    f"keys {group_keys} add up to {start - group_start}"
                )
        return keys, slices

    def _flat_obs(self, rs_obs: dict) -> np.ndarray:
        """Flat observation: (obs_dim,) float64, ``OBS_GROUPS`` concatenated."""
        obs = np.concatenate([np.asarray(rs_obs[g], dtype=np.float64).ravel() for g in OBS_GROUPS])
        if obs.shape != self.observation_space.shape:
            raise ACILError(
                f"WipeEnv: observation size changed from {self.observation_space.shape[0]} to "
                f"{obs.shape[0]}; the task config must keep the number of observation entries fixed"
            )
        return obs

    def _info(self) -> dict[str, Any]:
        rs = self.rs_env
        return {
            "wiped_fraction": len(rs.wiped_markers) / rs.num_markers,
            "success": bool(rs._check_success()),
            "arm_contact": bool(rs.check_contact(rs.robots[0].robot_model)),
            "joint_limit": bool(rs.robots[0].check_q_limits()),
        }

    # ------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode.

        robosuite draws the initial joint noise and the dirt path from its ``rng`` attribute;
        it is replaced on every reset by a generator seeded from ``self.np_random``, so
        ``reset(seed=s)`` always gives the same initial state and the resets after it follow
        one reproducible sequence.

        Args:
            seed: seeds ``self.np_random`` (Gymnasium convention).
            options: unused.

        Returns:
            ``(obs, info)``: obs (obs_dim,) float64; info with ``wiped_fraction`` (0.0) and
            ``success`` (False), ``arm_contact`` and ``joint_limit`` (bool).
        """
        super().reset(seed=seed)
        rng = np.random.default_rng(int(self.np_random.integers(0, 2**63 - 1)))
        self.rs_env.rng = rng
        # hard_reset=False keeps the arena, which holds its own reference to the generator
        self.rs_env.model.mujoco_arena.rng = rng
        with _robosuite_warnings_only():  # a hard reset rebuilds the robot and logs it
            rs_obs = self.rs_env.reset()
        self._t = 0
        self._episode_over = False
        return self._flat_obs(rs_obs), self._info()

    def _check_action(self, action) -> np.ndarray:
        return as_action(action, WIPE_ACTION_DIM, "WipeEnv")

    def step(self, action):
        """Apply one OSC pose delta for one control step (25 physics substeps at 20 Hz).

        Args:
            action: (6,) in [-1, 1]: ``[dx, dy, dz, drx, dry, drz]``, scaled by robosuite to
                at most 0.05 m and 0.5 rad of set-point change. Values outside [-1, 1] are
                clipped (robosuite's controller clips them as well).

        Returns:
            ``(obs, reward, terminated, truncated, info)`` with obs (obs_dim,) float64 and info
            as in ``reset`` (``wiped_fraction`` after this step, ``success`` when every marker
            is wiped).

        Raises:
            InvalidActionError: wrong shape, NaN or inf.
            ACILError: ``step`` before ``reset`` or after the episode ended.
        """
        arr = self._check_action(action)
        if self._episode_over:
            raise ACILError("WipeEnv.step() called before reset() or after the episode ended")
        rs_obs, reward, rs_done, _ = self.rs_env.step(np.clip(arr, -1.0, 1.0))
        self._t += 1
        # with ignore_done=True robosuite's done is exactly its early-termination rule
        terminated = bool(rs_done)
        truncated = not terminated and self._t >= self.horizon
        self._episode_over = terminated or truncated
        return self._flat_obs(rs_obs), float(reward), terminated, truncated, self._info()

    def close(self):
        """Close the robosuite environment (safe to call twice)."""
        if getattr(self, "rs_env", None) is not None:
            self.rs_env.close()
            self.rs_env = None
