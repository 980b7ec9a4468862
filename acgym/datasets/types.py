"""In-memory demonstration types: :class:`Trajectory` and flat :class:`Transitions`.

Shaped like the types users of ``imitation`` and Stable-Baselines3 know: a trajectory holds
``T + 1`` observations and ``T`` actions, ``terminal`` says whether it ended in a true terminal
state (``terminated``) rather than a time limit or a cut (``truncated``), and
:func:`flatten_trajectories` turns a list of them into ``(obs, acts, next_obs, dones)`` arrays
for behaviour cloning, replay buffers and discriminators. No object arrays: ``infos`` is a dict
of per-step numeric arrays.

Example:
    >>> import numpy as np
    >>> traj = Trajectory(obs=np.zeros((4, 3)), acts=np.zeros((3, 2)), terminal=True)
    >>> batch = flatten_trajectories([traj, traj])
    >>> batch.obs.shape, batch.dones.tolist()
    ((6, 3), [False, False, True, False, False, True])
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def _numeric(name: str, value: Any, ndim: int | None = None) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.bool_)
    ):
        raise TypeError(f"{name} must be a numeric array, got dtype {arr.dtype}")
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    return arr


def _check_infos(infos: Mapping[str, Any] | None, length: int, owner: str) -> dict | None:
    if infos is None:
        return None
    if not isinstance(infos, Mapping):
        raise TypeError(f"{owner} infos must be a dict of arrays, got {type(infos).__name__}")
    out: dict[str, np.ndarray] = {}
    for key, value in infos.items():
        if not isinstance(key, str) or not key or "/" in key:
            raise ValueError(
                f"{owner} info keys must be non-empty strings without '/', got {key!r}"
            )
        arr = _numeric(f"{owner} infos[{key!r}]", value)
        if arr.ndim == 0 or arr.shape[0] != length:
            raise ValueError(
                f"{owner} infos[{key!r}] must have {length} entries (one per step), got shape "
                f"{arr.shape}"
            )
        out[key] = arr
    return out


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One demonstration (an episode or a cut of one).

    Attributes:
        obs: ``(T + 1, obs_dim)`` observations, the last one after the last action.
        acts: ``(T, act_dim)`` actions, ``acts[t]`` chosen on ``obs[t]``; ``T >= 1``.
        rews: ``(T,)`` rewards, or None.
        infos: per-step numeric arrays, each ``(T, ...)`` (the info of step ``t``, not the reset
            info), or None.
        terminal: True if the episode terminated (a true terminal state), False if it was
            truncated or cut.
        seed: the ``env.reset(seed=...)`` that reproduces ``obs[0]``, if known.

    Raises:
        ValueError, TypeError: shapes or dtypes do not fit the above.
    """

    obs: np.ndarray
    acts: np.ndarray
    rews: np.ndarray | None = None
    infos: Mapping[str, np.ndarray] | None = None
    terminal: bool = False
    seed: int | None = None

    def __post_init__(self) -> None:
        obs = _numeric("Trajectory obs", self.obs, ndim=2)
        acts = _numeric("Trajectory acts", self.acts, ndim=2)
        if acts.shape[0] < 1:
            raise ValueError("Trajectory needs at least one action, got acts of shape (0, ...)")
        if obs.shape[0] != acts.shape[0] + 1:
            raise ValueError(
                f"Trajectory obs must be one longer than acts: got {obs.shape[0]} observations "
                f"for {acts.shape[0]} actions"
            )
        object.__setattr__(self, "obs", obs)
        object.__setattr__(self, "acts", acts)
        if self.rews is not None:
            rews = _numeric("Trajectory rews", self.rews, ndim=1)
            if rews.shape[0] != acts.shape[0]:
                raise ValueError(
                    f"Trajectory rews must have one entry per action ({acts.shape[0]}), got "
                    f"{rews.shape[0]}"
                )
            object.__setattr__(self, "rews", rews)
        object.__setattr__(self, "infos", _check_infos(self.infos, acts.shape[0], "Trajectory"))
        if not isinstance(self.terminal, (bool, np.bool_)):
            raise TypeError(f"Trajectory terminal must be a bool, got {self.terminal!r}")
        object.__setattr__(self, "terminal", bool(self.terminal))
        if self.seed is not None:
            if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
                raise TypeError(f"Trajectory seed must be an int or None, got {self.seed!r}")
            object.__setattr__(self, "seed", int(self.seed))

    def __len__(self) -> int:
        """Number of actions ``T``."""
        return int(self.acts.shape[0])

    @property
    def episode_return(self) -> float | None:
        """Sum of the rewards (None without rewards)."""
        return None if self.rews is None else float(np.sum(self.rews))


@dataclass(frozen=True, eq=False)
class Transitions:
    """Flat ``(s, a, s')`` samples of many trajectories (as ``imitation.data.types``).

    Attributes:
        obs: ``(N, obs_dim)``.
        acts: ``(N, act_dim)``.
        next_obs: ``(N, obs_dim)``.
        dones: ``(N,)`` bool, True on the last transition of a trajectory that terminated
            (never after a truncation, so ``next_obs`` stays bootstrappable).
        rews: ``(N,)`` or None.
        infos: dict of ``(N, ...)`` arrays or None.
    """

    obs: np.ndarray
    acts: np.ndarray
    next_obs: np.ndarray
    dones: np.ndarray
    rews: np.ndarray | None = None
    infos: Mapping[str, np.ndarray] | None = field(default=None)

    def __post_init__(self) -> None:
        n = len(self.obs)
        for name in ("acts", "next_obs", "dones"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"Transitions.{name} has {len(getattr(self, name))} rows, obs has {n}"
                )
        if self.rews is not None and len(self.rews) != n:
            raise ValueError(f"Transitions.rews has {len(self.rews)} rows, obs has {n}")
        object.__setattr__(self, "infos", _check_infos(self.infos, n, "Transitions"))

    def __len__(self) -> int:
        return int(len(self.obs))

    def __getitem__(self, index: Any) -> Transitions:
        """Rows ``index`` (an int, slice, index array or bool mask) as new ``Transitions``."""
        if isinstance(index, (int, np.integer)):
            index = [int(index)]  # keep the leading axis
        return Transitions(
            obs=self.obs[index],
            acts=self.acts[index],
            next_obs=self.next_obs[index],
            dones=self.dones[index],
            rews=None if self.rews is None else self.rews[index],
            infos=None if self.infos is None else {k: v[index] for k, v in self.infos.items()},
        )


def flatten_trajectories(trajectories: Iterable[Trajectory]) -> Transitions:
    """Concatenate trajectories into :class:`Transitions`.

    Args:
        trajectories: ``Trajectory`` objects with the same ``obs_dim`` and ``act_dim``.

    Returns:
        ``Transitions`` with ``N = sum(T_i)`` rows. ``rews`` is kept only if every trajectory has
        rewards; ``infos`` keeps the keys present in every trajectory.

    Raises:
        ValueError: no trajectories, or their dimensions differ.
    """
    trajs = list(trajectories)
    if not trajs:
        raise ValueError("flatten_trajectories needs at least one trajectory, got none")
    for i, traj in enumerate(trajs):
        if not isinstance(traj, Trajectory):
            raise TypeError(f"trajectory {i} is a {type(traj).__name__}, not a Trajectory")
        if traj.obs.shape[1:] != trajs[0].obs.shape[1:] or (
            traj.acts.shape[1:] != trajs[0].acts.shape[1:]
        ):
            raise ValueError(
                f"trajectory {i} has obs/acts dims {traj.obs.shape[1:]}/{traj.acts.shape[1:]}, "
                f"trajectory 0 has {trajs[0].obs.shape[1:]}/{trajs[0].acts.shape[1:]}"
            )
    dones = []
    for traj in trajs:
        d = np.zeros(len(traj), dtype=bool)
        d[-1] = traj.terminal
        dones.append(d)
    rews = None
    if all(t.rews is not None for t in trajs):
        rews = np.concatenate([t.rews for t in trajs])
    infos = None
    if all(t.infos is not None for t in trajs):
        keys = set.intersection(*(set(t.infos) for t in trajs))
        infos = {k: np.concatenate([t.infos[k] for t in trajs]) for k in sorted(keys)}
    return Transitions(
        obs=np.concatenate([t.obs[:-1] for t in trajs]),
        acts=np.concatenate([t.acts for t in trajs]),
        next_obs=np.concatenate([t.obs[1:] for t in trajs]),
        dones=np.concatenate(dones),
        rews=rews,
        infos=infos,
    )
