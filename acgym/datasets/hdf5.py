"""Plain HDF5 save/load: one file, one ``traj_<00000>`` group per trajectory.

Metadata and spaces are JSON string attributes of the root; the layout is in
``docs/datasets.md``. Writes go to a temporary file moved into place with ``os.replace``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
from gymnasium import spaces

from acgym.datasets.dataset import (
    ConstraintChecker,
    Dataset,
    _as_dataset,
    _maybe_validate,
    validate,
)
from acgym.datasets.episodes import (
    LIBVER,
    _read_space,
    _read_trajectory,
    _reading,
    space_to_json,
    write_episode,
)
from acgym.datasets.metadata import DatasetMetadata
from acgym.datasets.types import Trajectory
from acgym.errors import DatasetError
from acgym.io_utils import atomic_path

#: ``format`` attribute of the plain HDF5 layout, and its version.
PLAIN_FORMAT = "acil-trajectories"
PLAIN_FORMAT_VERSION = 1
_TRAJ_RE = re.compile(r"^traj_(\d{5,})$")


def save_hdf5(
    trajectories: Sequence[Trajectory] | Dataset,
    path: str | os.PathLike,
    metadata: DatasetMetadata | Mapping[str, Any] | None = None,
    *,
    observation_space: spaces.Box | None = None,
    action_space: spaces.Box | None = None,
    env_spec: str | None = None,
    overwrite: bool = False,
    constraint_checker: ConstraintChecker | None = None,
) -> Path:
    """Write trajectories to one plain HDF5 file (layout in ``docs/datasets.md``).

    Args:
        trajectories: ``Trajectory`` objects, or a ``Dataset`` (its metadata and spaces are the
            defaults).
        path: the ``.hdf5`` file.
        metadata: ``DatasetMetadata`` or a dict of its fields.
        observation_space: default: built from ``metadata.env_id``.
        action_space: default: built from ``metadata.env_id``.
        env_spec: ``EnvSpec`` JSON (default: from the registry, or a minimal one).
        overwrite: replace an existing file.
        constraint_checker: also check the actions against it before writing.

    Returns:
        The path written.

    Raises:
        DatasetError: the data fail :func:`validate`.
        FileExistsError: ``path`` exists and ``overwrite`` is False.
    """
    path = Path(path)
    ds = _as_dataset(trajectories, metadata, observation_space, action_space, env_spec, None)
    validate(ds, constraint_checker, source=path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    with (
        atomic_path(path, suffix=".hdf5") as tmp,
        h5py.File(tmp, "w", track_order=True, libver=LIBVER) as f,
    ):
        f.attrs["format"] = PLAIN_FORMAT
        f.attrs["format_version"] = PLAIN_FORMAT_VERSION
        f.attrs["metadata"] = json.dumps(ds.metadata.to_dict())
        f.attrs["observation_space"] = space_to_json(ds.observation_space)
        f.attrs["action_space"] = space_to_json(ds.action_space)
        if ds.env_spec is not None:
            f.attrs["env_spec"] = ds.env_spec
        f.attrs["n_trajectories"] = len(ds)
        f.attrs["total_steps"] = ds.total_steps
        for i, traj in enumerate(ds.trajectories):
            g = f.create_group(f"traj_{i:05d}")
            write_episode(g, traj, ds.observation_space, ds.action_space,
                          ("terminated", "truncated"), traj.rews)
    return path


def load_hdf5(
    path: str | os.PathLike,
    validate: bool = True,
    constraint_checker: ConstraintChecker | None = None,
) -> Dataset:
    """Read a plain HDF5 file written by :func:`save_hdf5`.

    Raises:
        DatasetError: missing, truncated or corrupt file, wrong layout, or failed validation.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    with _reading(path), h5py.File(path, "r") as f:
        if f.attrs.get("format") != PLAIN_FORMAT:
            raise DatasetError(
                f"{path}: not an ACIL trajectory file (root attribute format="
                f"{f.attrs.get('format')!r}, expected {PLAIN_FORMAT!r}); for a Minari dataset "
                "pass its directory or id"
            )
        version = int(f.attrs.get("format_version", -1))
        if version < 1 or version > PLAIN_FORMAT_VERSION:
            raise DatasetError(f"{path}: unsupported format_version {version}")
        metadata = DatasetMetadata.from_dict(json.loads(f.attrs["metadata"]))
        obs_space = _read_space(f.attrs.get("observation_space"), "observation_space")
        act_space = _read_space(f.attrs.get("action_space"), "action_space")
        env_spec = f.attrs.get("env_spec")
        names = list(f.keys())
        bad = [n for n in names if not _TRAJ_RE.match(n)]
        if bad:
            raise DatasetError(f"{path}: unexpected groups {bad[:5]} (expected traj_00000, ...)")
        names.sort(key=lambda n: int(_TRAJ_RE.match(n).group(1)))
        expected = int(f.attrs.get("n_trajectories", -1))
        if [int(_TRAJ_RE.match(n).group(1)) for n in names] != list(range(expected)):
            raise DatasetError(
                f"{path}: holds trajectory groups {names[:3]}... ({len(names)}), the file says "
                f"n_trajectories={expected}; the file is incomplete or edited"
            )
        trajs = []
        for name in names:
            g = f[name]
            trajs.append(_read_trajectory(g, path, "terminated", "truncated", None))
    ds = Dataset(tuple(trajs), metadata, obs_space, act_space, None, path, env_spec)
    _maybe_validate(ds, validate, constraint_checker, path)
    return ds
