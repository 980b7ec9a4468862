"""The in-memory :class:`Dataset` type and its validation against spaces and constraints.

A :class:`Dataset` is trajectories plus their metadata and spaces; :func:`validate` checks it
(shapes, finiteness, bounds, optionally a constraint) and raises
:class:`~acgym.errors.DatasetError` naming the source, trajectory and step of the first problem.
Both on-disk formats (:mod:`acgym.datasets.hdf5`, :mod:`acgym.datasets.minari_io`) build and
check datasets through this module.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from acgym.datasets.metadata import DatasetMetadata
from acgym.datasets.types import Trajectory, Transitions, flatten_trajectories
from acgym.errors import DatasetError

#: ``callable(obs (N, obs_dim), acts (N, act_dim)) -> bool (N,)``: True where the action
#: satisfies the constraint on the observation it was chosen on.
ConstraintChecker = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: Tolerance on the action-space bounds (float32 rounding of stored actions).
ACTION_ATOL = 1e-6

#: Entry points of the ACIL base envs, for datasets written before the env is registered.
KNOWN_ENTRY_POINTS: dict[str, str] = {"ACIL/Maze2d-v0": "acgym.envs.maze:Maze2dEnv"}


@dataclass(frozen=True, eq=False)
class Dataset:
    """Trajectories plus what is known about them.

    Attributes:
        trajectories: the demonstrations.
        metadata: env id, task, kind, expert return, command, constraint, ...
        observation_space: ``Box`` of shape ``(obs_dim,)``.
        action_space: ``Box`` of shape ``(act_dim,)``.
        dataset_id: Minari id (``"acil/maze2d-expert-v0"``) if it has one.
        path: where it was loaded from (a Minari ``data`` directory or an HDF5 file).
        env_spec: the gymnasium ``EnvSpec`` as JSON, if recorded (never used to build the env).
    """

    trajectories: tuple[Trajectory, ...]
    metadata: DatasetMetadata
    observation_space: spaces.Box
    action_space: spaces.Box
    dataset_id: str | None = None
    path: Path | None = None
    env_spec: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "trajectories", tuple(self.trajectories))
        object.__setattr__(self, "metadata", DatasetMetadata.coerce(self.metadata))

    def __len__(self) -> int:
        return len(self.trajectories)

    def __iter__(self) -> Iterator[Trajectory]:
        return iter(self.trajectories)

    def __getitem__(self, index: int) -> Trajectory:
        return self.trajectories[index]

    @property
    def total_steps(self) -> int:
        """Number of (observation, action) pairs over all trajectories."""
        return sum(len(t) for t in self.trajectories)

    def returns(self) -> np.ndarray:
        """``(n,)`` episode returns (NaN for trajectories without rewards)."""
        return np.array([np.nan if t.rews is None else t.episode_return for t in self.trajectories])

    def transitions(self) -> Transitions:
        """All trajectories flattened (:func:`~acgym.datasets.types.flatten_trajectories`)."""
        return flatten_trajectories(self.trajectories)


# --------------------------------------------------------------------------- validation
def validate(
    dataset: Dataset,
    constraint_checker: ConstraintChecker | None = None,
    source: str | os.PathLike | None = None,
) -> None:
    """Check a dataset against its spaces (and optionally its constraint).

    Rules: each trajectory's observations are ``(T + 1, *observation_space.shape)`` and its
    actions ``(T, *action_space.shape)``; observations, actions, rewards and float infos are
    finite; observations lie in the observation space's bounds and actions in the action space's
    bounds (to :data:`ACTION_ATOL`); if ``constraint_checker`` is given, every action satisfies it
    on the observation it was chosen on.

    Args:
        dataset: the dataset.
        constraint_checker: ``callable(obs (N, obs_dim), acts (N, act_dim)) -> bool (N,)``.
        source: file or id named in error messages (default: ``dataset.path``).

    Raises:
        DatasetError: the first rule broken, naming the source, the trajectory and the step.
    """
    where = str(source or dataset.path or dataset.dataset_id or "<in-memory dataset>")

    def fail(problem: str) -> DatasetError:
        return DatasetError(f"{where}: {problem}")

    obs_space, act_space = dataset.observation_space, dataset.action_space
    _check_box(obs_space, "observation_space", where)
    _check_box(act_space, "action_space", where)
    if len(dataset.trajectories) == 0:
        raise fail("the dataset holds no trajectories")
    for i, traj in enumerate(dataset.trajectories):
        name = f"trajectory {i}"
        if traj.obs.shape[1:] != obs_space.shape:
            raise fail(
                f"{name}: observations have shape {traj.obs.shape}, the observation space "
                f"needs (T + 1, {', '.join(map(str, obs_space.shape))})"
            )
        if traj.acts.shape[1:] != act_space.shape:
            raise fail(
                f"{name}: actions have shape {traj.acts.shape}, the action space needs "
                f"(T, {', '.join(map(str, act_space.shape))})"
            )
        arrays = {"observations": traj.obs, "actions": traj.acts}
        if traj.rews is not None:
            arrays["rewards"] = traj.rews
        for key, arr in (traj.infos or {}).items():
            if np.issubdtype(arr.dtype, np.floating):
                arrays[f"infos[{key!r}]"] = arr
        for key, arr in arrays.items():
            bad = ~np.isfinite(arr)
            if bad.any():
                step = int(np.argwhere(bad)[0][0])
                raise fail(f"{name}: {key} hold NaN or inf (first at step {step})")
        _check_bounds(traj.obs, obs_space, 0.0, f"{name}: observation", fail)
        _check_bounds(traj.acts, act_space, ACTION_ATOL, f"{name}: action", fail)
    if constraint_checker is not None:
        obs = np.concatenate([t.obs[:-1] for t in dataset.trajectories])
        acts = np.concatenate([t.acts for t in dataset.trajectories])
        ok = np.asarray(constraint_checker(obs, acts))
        if ok.shape != (len(acts),) or ok.dtype != np.bool_:
            raise fail(
                f"constraint_checker must return a ({len(acts)},) bool array, got "
                f"{ok.dtype} {ok.shape}"
            )
        if not ok.all():
            first = int(np.argmin(ok))
            starts = np.cumsum([0] + [len(t) for t in dataset.trajectories])
            traj_i = int(np.searchsorted(starts, first, side="right") - 1)
            raise fail(
                f"{int((~ok).sum())} of {len(ok)} actions violate the constraint "
                f"{dataset.metadata.constraint} (first: trajectory {traj_i}, step "
                f"{first - starts[traj_i]}, action {acts[first].tolist()})"
            )


def _check_box(space: Any, name: str, where: str) -> None:
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        raise DatasetError(
            f"{where}: {name} must be a 1-D gymnasium Box (flat vectors), got {space!r}"
        )


def _check_bounds(arr: np.ndarray, space: spaces.Box, atol: float, what: str, fail) -> None:
    low = space.low.astype(np.float64) - atol
    high = space.high.astype(np.float64) + atol
    outside = (arr < low) | (arr > high)
    if outside.any():
        step, dim = (int(v) for v in np.argwhere(outside)[0])
        raise fail(
            f"{what} at step {step} is outside the space: entry {dim} is {arr[step, dim]}, "
            f"bounds [{space.low[dim]}, {space.high[dim]}] (steps outside: "
            f"{int(outside.any(axis=1).sum())})"
        )



def env_spec_json(env_id: str) -> str | None:
    """The registered ``EnvSpec`` of ``env_id`` as JSON, else a minimal one (id, entry point)."""
    from gymnasium.envs.registration import EnvSpec

    try:
        return gym.spec(env_id).to_json()
    except gym.error.Error:
        pass
    except (TypeError, ValueError):  # registered with non-JSON kwargs
        return None
    try:
        return EnvSpec(id=env_id, entry_point=KNOWN_ENTRY_POINTS.get(env_id)).to_json()
    except (gym.error.Error, TypeError, ValueError):
        return None


def _as_dataset(
    trajectories: Sequence[Trajectory] | Dataset,
    metadata: DatasetMetadata | Mapping[str, Any] | None,
    observation_space: spaces.Box | None,
    action_space: spaces.Box | None,
    env_spec: str | None,
    dataset_id: str | None,
) -> Dataset:
    if isinstance(trajectories, Dataset):
        base = trajectories
        metadata = base.metadata if metadata is None else metadata
        observation_space = observation_space or base.observation_space
        action_space = action_space or base.action_space
        env_spec = env_spec or base.env_spec
        trajectories = base.trajectories
    if metadata is None:
        raise ValueError("metadata is required (a DatasetMetadata or a dict with 'env_id')")
    metadata = DatasetMetadata.coerce(metadata)
    trajs = tuple(trajectories)
    for i, traj in enumerate(trajs):
        if not isinstance(traj, Trajectory):
            raise TypeError(f"trajectory {i} is a {type(traj).__name__}, not a Trajectory")
    if observation_space is None or action_space is None:
        try:
            env = gym.make(metadata.env_id)
        except Exception as exc:  # noqa: BLE001 - any failure means: pass the spaces
            raise DatasetError(
                f"cannot build {metadata.env_id!r} to read its spaces ({exc}); pass "
                "observation_space= and action_space="
            ) from exc
        observation_space = observation_space or env.observation_space
        action_space = action_space or env.action_space
        env.close()
    if env_spec is None:
        env_spec = env_spec_json(metadata.env_id)
    has_rews = {t.rews is not None for t in trajs}
    if len(has_rews) > 1:
        raise DatasetError("either every trajectory has rewards or none does; got a mix")
    return Dataset(trajs, metadata, observation_space, action_space, dataset_id, None, env_spec)



def recorded_constraint_checker(ds: Dataset) -> ConstraintChecker | None:
    """The checker of the constraint recorded in a surrogate dataset's metadata (or None)."""
    spec = ds.metadata.constraint
    if ds.metadata.kind != "surrogate" or not spec:
        return None
    from acgym.constraints import from_dict
    from acgym.errors import InvalidConstraintError

    spec = dict(spec)
    spec.setdefault("act_dim", int(np.prod(ds.action_space.shape)))
    try:
        constraint = from_dict(spec)
    except (InvalidConstraintError, TypeError) as exc:
        raise DatasetError(f"{ds.path or ds.dataset_id}: recorded constraint {spec} is not "
                           f"valid: {exc}") from None

    def checker(obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        return np.asarray(constraint.is_feasible(obs if constraint.needs_obs else None, acts,
                                                 atol=1e-6))

    return checker


def _maybe_validate(
    ds: Dataset, do_validate: bool, checker: ConstraintChecker | None, source: Path
) -> None:
    if do_validate and checker is None:
        checker = recorded_constraint_checker(ds)  # surrogate data: its own constraint
    if do_validate:
        validate(ds, checker, source=source)
    elif checker is not None:
        raise ValueError("constraint_checker needs validate=True")
