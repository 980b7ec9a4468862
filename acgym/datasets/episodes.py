"""The HDF5 episode group both on-disk formats share: one writer, one reader, space JSON.

A plain HDF5 ``traj_<i>`` group and a Minari ``episode_<i>`` group hold the same arrays
(``observations (T + 1, obs_dim)``, ``actions (T, act_dim)``, optional ``rewards (T,)``, the two
end-of-episode flag arrays ``(T,)`` and an optional ``infos`` group); they differ only in the
flag names and whether rewards are always written. :func:`write_episode` writes one such group
and :func:`_read_trajectory` reads one back.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from gymnasium import spaces

from acgym.datasets.types import Trajectory
from acgym.errors import DatasetError

#: HDF5 dataset filters used for every array written.
COMPRESSION: dict[str, Any] = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
#: HDF5 file-format bounds: the 1.10 object headers make many small episodes about 2.5x smaller
#: than the 1.8-compatible default (any h5py / HDF5 >= 1.10 reads them).
LIBVER = ("v110", "latest")


def space_to_json(space: spaces.Space) -> str:
    """A gymnasium space as Minari's JSON string (``minari.serialization``)."""
    from minari.serialization import serialize_space

    return serialize_space(space)


def space_from_json(text: str) -> spaces.Space:
    """Inverse of :func:`space_to_json`."""
    from minari.serialization import deserialize_space

    return deserialize_space(text)



def _write_array(group: h5py.Group, name: str, data: np.ndarray) -> None:
    group.create_dataset(name, data=data, **(COMPRESSION if data.size > 1 else {}))


def _step_flags(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    terminated = np.zeros(len(traj), dtype=bool)
    truncated = np.zeros(len(traj), dtype=bool)
    terminated[-1] = traj.terminal
    truncated[-1] = not traj.terminal
    return terminated, truncated


def write_episode(
    group: h5py.Group,
    traj: Trajectory,
    observation_space: spaces.Box,
    action_space: spaces.Box,
    flag_names: tuple[str, str],
    rewards: np.ndarray | None,
) -> None:
    """Write one trajectory into an (empty) episode group; the one writer of both formats.

    Args:
        group: the ``traj_<i>`` or ``episode_<i>`` group (attributes the format needs besides
            ``seed`` are set by the caller before).
        traj: the trajectory: ``obs (T + 1, obs_dim)``, ``acts (T, act_dim)``.
        observation_space: observations are stored in its dtype.
        action_space: actions are stored in its dtype.
        flag_names: names of the ``(T,)`` terminated and truncated flag arrays.
        rewards: ``(T,)`` rewards stored as float64, or None to store none.
    """
    if traj.seed is not None:
        group.attrs["seed"] = traj.seed
    _write_array(group, "observations", traj.obs.astype(observation_space.dtype))
    _write_array(group, "actions", traj.acts.astype(action_space.dtype))
    if rewards is not None:
        _write_array(group, "rewards", np.asarray(rewards, dtype=np.float64))
    terminated, truncated = _step_flags(traj)
    _write_array(group, flag_names[0], terminated)
    _write_array(group, flag_names[1], truncated)
    if traj.infos:
        gi = group.create_group("infos")
        for key, arr in traj.infos.items():
            _write_array(gi, key, arr)


def _read_flags(group: h5py.Group, term_key: str, trunc_key: str) -> bool:
    terminated = np.asarray(group[term_key][()], dtype=bool).reshape(-1)
    truncated = np.asarray(group[trunc_key][()], dtype=bool).reshape(-1)
    if terminated.size == 0 or terminated.shape != truncated.shape:
        raise ValueError(f"{term_key}/{trunc_key} have shapes {terminated.shape}/{truncated.shape}")
    if terminated[:-1].any() or truncated[:-1].any():
        step = int(np.argmax(terminated[:-1] | truncated[:-1]))
        raise ValueError(f"the episode ends at step {step}, before its last step")
    return bool(terminated[-1])


def _read_infos(group: h5py.Group, n_steps: int, prefix: str = "") -> dict:
    out: dict[str, np.ndarray] = {}
    for key, item in group.items():
        full = f"{prefix}{key}"
        if isinstance(item, h5py.Group):
            out.update(_read_infos(item, n_steps, prefix=f"{full}."))
            continue
        arr = item[()]
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biuf":
            raise ValueError(
                f"infos/{full} is not a numeric array (dtype {getattr(arr, 'dtype', type(arr))})"
            )
        if arr.shape[:1] == (n_steps + 1,):  # Minari's collector stores the reset info first
            arr = arr[1:]
        if arr.shape[:1] != (n_steps,):
            raise ValueError(f"infos/{full} has {arr.shape[:1]} entries for {n_steps} steps")
        out[full] = arr
    return out


def _read_trajectory(
    g: h5py.Group, source: Path, term_key: str, trunc_key: str, rewards: bool | None
) -> Trajectory:
    """One trajectory group; ``rewards`` None means: read them if present."""
    name = g.name.lstrip("/")
    try:
        for key in ("observations", "actions"):
            if isinstance(g[key], h5py.Group):
                raise DatasetError(
                    f"{source}: {name}/{key} is a group (a Dict or Tuple space); acgym reads "
                    "flat Box spaces only"
                )
        acts = g["actions"][()]
        n_steps = acts.shape[0] if acts.ndim else 0
        read_rews = ("rewards" in g) if rewards is None else rewards
        return Trajectory(
            obs=g["observations"][()],
            acts=acts,
            rews=g["rewards"][()] if read_rews else None,
            infos=_read_infos(g["infos"], n_steps) if "infos" in g else None,
            terminal=_read_flags(g, term_key, trunc_key),
            seed=int(g.attrs["seed"]) if "seed" in g.attrs else None,
        )
    except KeyError as exc:
        raise DatasetError(f"{source}: {name}: missing dataset ({exc})") from exc
    except (ValueError, TypeError) as exc:
        raise DatasetError(f"{source}: {name}: {exc}") from exc


def _read_space(raw: Any, what: str) -> spaces.Space:
    if raw is None:
        raise ValueError(f"no {what} recorded (this loader never builds the env to get one)")
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8")
    try:
        return space_from_json(raw)
    except Exception as exc:  # noqa: BLE001 - malformed JSON of any sort
        raise ValueError(f"{what} is not a valid serialised space ({exc})") from exc


@contextlib.contextmanager
def _reading(path: Path) -> Iterator[None]:
    """Turn any low-level read failure into a DatasetError naming ``path``."""
    try:
        yield
    except DatasetError:
        raise
    except KeyError as exc:
        raise DatasetError(f"{path}: missing entry ({exc})") from exc
    except (OSError, ValueError, TypeError) as exc:  # JSONDecodeError is a ValueError
        raise DatasetError(f"{path}: {exc}") from exc
