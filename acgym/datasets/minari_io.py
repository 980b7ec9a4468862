"""Minari 0.5 (HDF5 backend) save/load: ``<root>/<namespace>/<name>-v<N>/data/``.

The directory holds ``metadata.json`` (spaces and env spec as JSON strings, as Minari writes
them, plus an ``"acil"`` block of :class:`~acgym.datasets.metadata.DatasetMetadata`) and
``main_data.hdf5`` (one group ``episode_<i>`` per trajectory). ``minari.load_dataset`` reads it
when ``MINARI_DATASETS_PATH`` is ``<root>``. Writes go to a temporary directory moved into place
with ``os.replace``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np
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

_MINARI_DATA_DIR = "data"
_MINARI_METADATA = "metadata.json"
_MINARI_MAIN_FILE = "main_data.hdf5"
_DATASET_ID_RE = re.compile(r"^(?:[-_\w][-_\w/]*[-_\w]+/)?[-_\w]+?-v\d+$")
_EPISODE_RE = re.compile(r"^episode_(\d+)$")


def minari_root() -> Path:
    """Minari's local dataset root: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def is_dataset_id(text: str) -> bool:
    """Whether ``text`` looks like a versioned Minari id, ``namespace/name-v<N>``."""
    return bool(_DATASET_ID_RE.match(text))



def save_minari(
    trajectories: Sequence[Trajectory] | Dataset,
    dataset_id: str,
    metadata: DatasetMetadata | Mapping[str, Any] | None = None,
    root: str | os.PathLike | None = None,
    *,
    observation_space: spaces.Box | None = None,
    action_space: spaces.Box | None = None,
    env_spec: str | None = None,
    overwrite: bool = False,
    constraint_checker: ConstraintChecker | None = None,
) -> Path:
    """Write a Minari 0.5 dataset (HDF5 backend) at ``<root>/<dataset_id>/data``.

    The files are what ``minari.load_dataset(dataset_id)`` reads with
    ``MINARI_DATASETS_PATH=<root>``; arrays are gzip-compressed (Minari reads them transparently).
    Per-step infos are stored with one entry per step (Minari's own collector adds the reset
    info first; :func:`~acgym.datasets.loading.load` accepts both).

    Args:
        trajectories: ``Trajectory`` objects, or a ``Dataset``.
        dataset_id: ``namespace/name-v<N>``, e.g. ``"acil/maze2d-expert-v0"``.
        metadata: ``DatasetMetadata`` or a dict of its fields.
        root: dataset root (default :func:`minari_root`).
        observation_space: default: built from ``metadata.env_id``.
        action_space: default: built from ``metadata.env_id``.
        env_spec: ``EnvSpec`` JSON (default: from the registry, or a minimal one).
        overwrite: replace an existing dataset directory.
        constraint_checker: also check the actions against it before writing.

    Returns:
        The dataset directory ``<root>/<dataset_id>``.
    """
    if not isinstance(dataset_id, str) or not is_dataset_id(dataset_id):
        raise ValueError(f"dataset_id must look like 'namespace/name-v0', got {dataset_id!r}")
    import minari

    root = Path(root) if root is not None else minari_root()
    final = root / dataset_id
    ds = _as_dataset(trajectories, metadata, observation_space, action_space, env_spec, dataset_id)
    validate(ds, constraint_checker, source=final)
    if final.exists() and not overwrite:
        raise FileExistsError(f"{final} exists; pass overwrite=True to replace it")
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
    try:
        data_dir = tmp / _MINARI_DATA_DIR
        data_dir.mkdir()
        has_rews = ds.trajectories[0].rews is not None
        with h5py.File(data_dir / _MINARI_MAIN_FILE, "w", track_order=True, libver=LIBVER) as f:
            for i, traj in enumerate(ds.trajectories):
                g = f.create_group(f"episode_{i}")
                g.attrs["id"] = i
                g.attrs["total_steps"] = len(traj)
                rews = traj.rews if has_rews else np.zeros(len(traj))
                write_episode(g, traj, ds.observation_space, ds.action_space,
                              ("terminations", "truncations"), rews)
        meta = {
            "dataset_id": dataset_id,
            "total_episodes": len(ds),
            "total_steps": ds.total_steps,
            "data_format": "hdf5",
            "observation_space": space_to_json(ds.observation_space),
            "action_space": space_to_json(ds.action_space),
            "minari_version": minari.__version__,
            "algorithm_name": ds.metadata.extra.get("algorithm", ds.metadata.kind),
            "acil": ds.metadata.to_dict(),
            "acil_has_rewards": has_rews,
        }
        if ds.metadata.description:
            meta["description"] = ds.metadata.description
        if ds.env_spec is not None:
            meta["env_spec"] = ds.env_spec
        size = (data_dir / _MINARI_MAIN_FILE).stat().st_size
        meta["dataset_size"] = round(size / 1e6, 1)
        with open(data_dir / _MINARI_METADATA, "w") as fh:
            json.dump(meta, fh, indent=1)
        os.chmod(tmp, 0o755)
        _ensure_namespace(root, dataset_id)
        _replace_dir(tmp, final, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def _ensure_namespace(root: Path, dataset_id: str) -> None:
    """Write Minari's ``namespace_metadata.json`` for each namespace level (as ``minari`` does)."""
    parts = dataset_id.split("/")[:-1]
    for depth in range(1, len(parts) + 1):
        ns_file = root.joinpath(*parts[:depth], "namespace_metadata.json")
        if not ns_file.exists():
            ns_file.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(ns_file) as tmp, open(tmp, "w") as fh:
                json.dump({}, fh)


def _replace_dir(tmp: Path, final: Path, overwrite: bool) -> None:
    if not final.exists():
        os.replace(tmp, final)
        return
    if not overwrite:
        raise FileExistsError(f"{final} exists; pass overwrite=True to replace it")
    trash = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".old", dir=final.parent))
    os.replace(final, trash / final.name)
    os.replace(tmp, final)
    shutil.rmtree(trash, ignore_errors=True)


def _load_minari_dir(
    data_dir: Path, validate: bool, constraint_checker: ConstraintChecker | None
) -> Dataset:
    meta_path = data_dir / _MINARI_METADATA
    main_path = data_dir / _MINARI_MAIN_FILE
    if not meta_path.is_file():
        raise DatasetError(f"{meta_path}: no such file (not a Minari dataset directory)")
    with _reading(meta_path):
        with open(meta_path) as fh:
            meta = json.load(fh)
        if not isinstance(meta, dict):
            raise DatasetError(f"{meta_path}: expected a JSON object")
        if meta.get("data_format", "hdf5") != "hdf5":
            raise DatasetError(
                f"{meta_path}: data_format {meta.get('data_format')!r}; acgym reads the HDF5 "
                "backend only"
            )
        obs_space = _read_space(meta.get("observation_space"), "observation_space")
        act_space = _read_space(meta.get("action_space"), "action_space")
        env_spec = meta.get("env_spec")
        if "acil" in meta:
            metadata = DatasetMetadata.from_dict(meta["acil"])
        else:  # a Minari dataset from elsewhere
            env_id = json.loads(env_spec)["id"] if env_spec else "unknown"
            metadata = DatasetMetadata(
                env_id=env_id,
                kind="other",
                description=meta.get("description"),
                extra={"minari_dataset_id": meta.get("dataset_id")},
            )
        has_rews = bool(meta.get("acil_has_rewards", True))
        n_episodes = int(meta["total_episodes"])
    if not main_path.is_file():
        raise DatasetError(f"{main_path}: no such file")
    trajs = []
    with _reading(main_path), h5py.File(main_path, "r") as f:
        names = list(f.keys())
        ids = sorted(int(m.group(1)) for n in names if (m := _EPISODE_RE.match(n)))
        if len(ids) != len(names) or ids != list(range(n_episodes)):
            raise DatasetError(
                f"{main_path}: holds {len(names)} groups, metadata.json says total_episodes="
                f"{n_episodes} (episode_0 ... episode_{n_episodes - 1}); the dataset is "
                "incomplete or mismatched"
            )
        for i in ids:
            name = f"episode_{i}"
            g = f[name]
            trajs.append(_read_trajectory(g, main_path, "terminations", "truncations", has_rews))
    total = sum(len(t) for t in trajs)
    if "total_steps" in meta and int(meta["total_steps"]) != total:
        raise DatasetError(
            f"{meta_path}: total_steps={meta['total_steps']} but the episodes hold {total} steps"
        )
    dataset_id = meta.get("dataset_id")
    ds = Dataset(tuple(trajs), metadata, obs_space, act_space, dataset_id, data_dir, env_spec)
    _maybe_validate(ds, validate, constraint_checker, main_path)
    return ds
