"""Scripted expert for robosuite Wipe (``acgym.envs.wipe.WipeEnv``) and its demonstrations.

The expert sees only the flat observation. It reads the end-effector pose and the summary of
the remaining dirt that robosuite's condensed object state gives (centroid and radius of the
markers not yet wiped; the centroid's z is the table top), plans a raster over the square
``centroid +- radius`` (clipped to the area where robosuite draws dirt), presses the wiper
lightly onto the table and sweeps the rows. When a raster is done it plans the next one from
the new (smaller) centroid and radius, shifting the rows by half a row so that strips missed
before are covered.

Its actions are saturated proportional commands, ``clip((target - x) / 0.05, -1, 1)``: the
set point is moved straight onto the target whenever the OSC's 5 cm per step allows it. While
it travels they are far outside ``|a_i| <= 0.3`` (W+B) and ``a1^2+a2^2+a3^2 <= 0.5`` (W+L2),
which is the point of the benchmark. ``docs/wipe.md`` gives the measured return, proportion
wiped and violation rates.

Example:
    >>> env = WipeEnv()  # doctest: +SKIP
    >>> expert = WipeExpert(env.obs_slices)  # doctest: +SKIP
    >>> obs, _ = env.reset(seed=0); expert.reset()  # doctest: +SKIP
    >>> action, _ = expert.predict(obs)  # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acgym.errors import ExpertError

#: Flat-observation slices of the default ``WipeEnv`` (what ``WipeEnv().obs_slices`` gives).
DEFAULT_OBS_SLICES: dict[str, slice] = {
    "robot0_eef_pos": slice(35, 38),
    "robot0_eef_quat": slice(38, 42),
    "robot0_contact": slice(46, 47),
    "proportion_wiped": slice(47, 48),
    "wipe_radius": slice(48, 49),
    "wipe_centroid": slice(49, 52),
}
_OBS_DIM = 55

#: Wiper flat on the table, long edge along world y: a half turn about x (quaternion x, y, z, w).
FLAT_QUAT = np.array([1.0, 0.0, 0.0, 0.0])

#: Set-point change per unit action of the default OSC_POSE controller (metres, radians).
POS_SCALE = 0.05
ROT_SCALE = 0.5


@dataclass
class WipeExpertConfig:
    """Tunable constants of the scripted wiper (lengths in metres, world frame)."""

    dirt_x: tuple[float, float] = (0.02, 0.28)
    """x range where robosuite draws dirt (table centre 0.15 +- 0.6 * 0.25 - line radius)."""
    dirt_y: tuple[float, float] = (-0.22, 0.22)
    """y range where robosuite draws dirt (+- 0.6 * 0.4 - line radius)."""
    row_spacing: float = 0.09
    """Distance between raster rows; the wiper's swath across a row is about 0.12."""
    row_margin: float = 0.03
    """Rows start this far inside the dirt square (the swath reaches 0.06 either side)."""
    hover_height: float = 0.04
    """End-effector height above the table top while approaching the first waypoint."""
    press_depth: float = 0.025
    """Position target this far below the table top while wiping (sets the pressing force)."""
    waypoint_tol: float = 0.015
    """A waypoint counts as reached within this xy distance."""
    pos_gain: float = 3.0
    """xy command = pos_gain * error / 0.05, clipped (1.0 puts the set point on the target; more
    overcomes the table's friction near a waypoint)."""
    z_gain: float = 1.0
    """z command = z_gain * error / 0.05, clipped to ``[-max_down, 1]``."""
    max_down: float = 0.5
    """Largest downward z command, which bounds the impact when the wiper meets the table."""
    rot_gain: float = 1.0
    """Rotation command = rot_gain * error / 0.5, clipped."""
    approach_tol: float = 0.02
    """xy distance to the first waypoint before the wiper is lowered."""


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (x, y, z, w): (4,), (4,) -> (4,)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def orientation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """World-frame rotation vector that turns ``current`` into ``target``.

    Args:
        target: (4,) quaternion (x, y, z, w).
        current: (4,) quaternion (x, y, z, w).

    Returns:
        (3,) axis * angle with angle in [0, pi].
    """
    conj = np.array([-current[0], -current[1], -current[2], current[3]])
    q = _quat_mul(target, conj)
    q = q / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    sin_half = np.linalg.norm(q[:3])
    if sin_half < 1e-12:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(sin_half, q[3])
    return q[:3] / sin_half * angle


class WipeExpert:
    """Raster-sweeping wiper on OSC pose deltas; acts from the flat observation alone.

    Args:
        obs_slices: key -> slice of the flat observation (``WipeEnv.obs_slices``); defaults to
            the default ``WipeEnv`` layout. Needs ``robot0_eef_pos``, ``robot0_eef_quat``,
            ``wipe_radius`` and ``wipe_centroid``.
        config: tunable constants.

    Raises:
        ExpertError: a needed observation key is missing.
    """

    _NEEDED = ("robot0_eef_pos", "robot0_eef_quat", "wipe_radius", "wipe_centroid")

    def __init__(
        self, obs_slices: dict[str, slice] | None = None, config: WipeExpertConfig | None = None
    ):
        self.obs_slices = dict(DEFAULT_OBS_SLICES if obs_slices is None else obs_slices)
        missing = [k for k in self._NEEDED if k not in self.obs_slices]
        if missing:
            raise ExpertError(
                f"WipeExpert needs observation keys {missing}; build WipeEnv with the default "
                "condensed object observation (task_config use_condensed_obj_obs=True)"
            )
        self.config = config or WipeExpertConfig()
        self.reset()

    def reset(self) -> None:
        """Forget the current plan; call at every episode start."""
        self._waypoints: np.ndarray = np.zeros((0, 2))
        self._index = 0
        self._pressing = False
        self._n_plans = 0

    # ---------------------------------------------------------------- planning

    def _plan(self, centroid: np.ndarray, radius: float) -> np.ndarray:
        """Boustrophedon rows over the dirt square: (n_waypoints, 2) xy targets."""
        cfg = self.config
        x_lo = max(cfg.dirt_x[0], centroid[0] - radius)
        x_hi = min(cfg.dirt_x[1], centroid[0] + radius)
        y_lo = max(cfg.dirt_y[0], centroid[1] - radius) + cfg.row_margin
        y_hi = min(cfg.dirt_y[1], centroid[1] + radius) - cfg.row_margin
        if y_hi <= y_lo:
            rows = np.array([(y_lo + y_hi) / 2])
        else:
            n_rows = int(np.ceil((y_hi - y_lo) / cfg.row_spacing)) + 1
            rows = np.linspace(y_lo, y_hi, n_rows)
            if self._n_plans % 2 == 1 and n_rows > 1:  # half-row shift on every other plan
                rows = np.clip(rows + (rows[1] - rows[0]) / 2, y_lo, y_hi)
        if self._n_plans % 2 == 1:
            rows = rows[::-1]
        points = []
        for i, y in enumerate(rows):
            xs = (x_lo, x_hi) if i % 2 == 0 else (x_hi, x_lo)
            points += [(xs[0], y), (xs[1], y)]
        self._n_plans += 1
        return np.asarray(points, dtype=np.float64)

    # ---------------------------------------------------------------- acting

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Action for one observation.

        Args:
            obs: (obs_dim,) flat ``WipeEnv`` observation.

        Returns:
            (6,) float32 in [-1, 1]: position then rotation deltas.
        """
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 1:
            raise ExpertError(f"WipeExpert acts on one (obs_dim,) observation, got {obs.shape}")
        s = self.obs_slices
        pos = obs[s["robot0_eef_pos"]]
        quat = obs[s["robot0_eef_quat"]]
        radius = float(obs[s["wipe_radius"]][0])
        centroid = obs[s["wipe_centroid"]]
        cfg = self.config
        table_z = centroid[2] if centroid[2] > 0 else 0.9  # centroid is zero once all is wiped

        if self._index >= len(self._waypoints):
            self._waypoints = self._plan(centroid, radius)
            self._index = 0
        target_xy = self._waypoints[self._index]
        dist = float(np.linalg.norm(target_xy - pos[:2]))

        if not self._pressing and dist < cfg.approach_tol:
            self._pressing = True
        if self._pressing and dist < cfg.waypoint_tol:
            self._index += 1
            if self._index < len(self._waypoints):
                target_xy = self._waypoints[self._index]

        target_z = table_z - cfg.press_depth if self._pressing else table_z + cfg.hover_height
        target = np.array([target_xy[0], target_xy[1], target_z])
        a_pos = np.empty(3)
        a_pos[:2] = cfg.pos_gain * (target[:2] - pos[:2]) / POS_SCALE
        a_pos[2] = max(cfg.z_gain * (target[2] - pos[2]) / POS_SCALE, -cfg.max_down)
        a_rot = cfg.rot_gain * orientation_error(FLAT_QUAT, quat) / ROT_SCALE
        return np.clip(np.concatenate([a_pos, a_rot]), -1.0, 1.0).astype(np.float32)

    def predict(self, obs: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """SB3-style interface: ``(action (6,), None)``. ``state`` and flags are ignored."""
        return self(obs), None


def collect_wipe_demos(
    n_episodes: int, seed: int, horizon: int = 500, env=None, config: WipeExpertConfig | None = None
) -> list[dict]:
    """Roll out ``WipeExpert`` for ``n_episodes`` episodes.

    Episode ``i`` is reset with seed ``seed + i``.

    Args:
        n_episodes: number of episodes (>= 1).
        seed: seed of the first episode.
        horizon: steps per episode when ``env`` is None.
        env: a ``WipeEnv`` to use (not closed); a new one is built (and closed) when None.
        config: expert constants.

    Returns:
        One dict per episode with plain numpy values: ``observations`` (T+1, obs_dim) float64,
        ``actions`` (T, 6) float32, ``rewards`` (T,) float64, ``terminated`` and ``truncated``
        (bool), ``seed`` (int), ``infos``: dict of (T,) arrays per info key (``wiped_fraction``
        float64, ``success``, ``arm_contact``, ``joint_limit`` bool), after each step.

    Raises:
        ExpertError: ``n_episodes`` < 1.
    """
    if n_episodes < 1:
        raise ExpertError(f"collect_wipe_demos needs n_episodes >= 1, got {n_episodes}")
    own_env = env is None
    if own_env:
        from acgym.envs.wipe import WipeEnv

        env = WipeEnv(horizon=horizon)
    expert = WipeExpert(env.obs_slices, config)
    demos = []
    try:
        for i in range(n_episodes):
            obs, _ = env.reset(seed=seed + i)
            expert.reset()
            observations, actions, rewards, infos = [obs], [], [], []
            terminated = truncated = False
            while not (terminated or truncated):
                action = expert(obs)
                obs, reward, terminated, truncated, info = env.step(action)
                observations.append(obs)
                actions.append(action)
                rewards.append(reward)
                infos.append(info)
            demos.append(
                {
                    "observations": np.asarray(observations, dtype=np.float64),
                    "actions": np.asarray(actions, dtype=np.float32),
                    "rewards": np.asarray(rewards, dtype=np.float64),
                    "terminated": bool(terminated),
                    "truncated": bool(truncated),
                    "seed": seed + i,
                    "infos": {k: np.asarray([inf[k] for inf in infos]) for k in infos[0]},
                }
            )
    finally:
        if own_env:
            env.close()
    return demos
