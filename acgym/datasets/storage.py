"""Reading, writing, validating and converting demonstration datasets (h5py + JSON, no pickle).

Two on-disk formats, both HDF5:

* **Minari** (0.5.x, HDF5 backend): a directory ``<root>/<namespace>/<name>-v<N>/data/`` with
  ``metadata.json`` (spaces and env spec as JSON strings, as Minari writes them, plus an ``"acil"``
  block of :class:`~acgym.datasets.metadata.DatasetMetadata`) and ``main_data.hdf5`` (one group
  ``episode_<i>`` per trajectory). ``minari.load_dataset`` reads it when ``MINARI_DATASETS_PATH``
  is ``<root>``.
* **Plain HDF5**: one file, one group ``traj_<00000>`` per trajectory, metadata and spaces as JSON
  string attributes of the root. The layout is in ``docs/datasets.md``.

Every write goes to a temporary file or directory next to the target and is moved into place
with ``os.replace``, so a crash never leaves a half-written dataset. Every load can validate
(:func:`validate`); any problem with a file raises :class:`~acgym.errors.DatasetError` naming
the file and the problem.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import h5py
import numpy as np
from gymnasium import spaces

from acgym.datasets.metadata import DatasetMetadata
from acgym.datasets.types import Trajectory, Transitions, flatten_trajectories
from acgym.errors import DatasetError
from acgym.io_utils import atomic_path

#: ``callable(obs (N, obs_dim), acts (N, act_dim)) -> bool (N,)``: True where the action
#: satisfies the constraint on the observation it was chosen on.
ConstraintChecker = Callable[[np.ndarray, np.ndarray], np.ndarray]

#: ``format`` attribute of the plain HDF5 layout, and its version.
PLAIN_FORMAT = "acil-trajectories"
PLAIN_FORMAT_VERSION = 1
#: Tolerance on the action-space bounds (float32 rounding of stored actions).
ACTION_ATOL = 1e-6
#: HDF5 dataset filters used for every array written.
COMPRESSION: dict[str, Any] = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
#: HDF5 file-format bounds: the 1.10 object headers make many small episodes about 2.5x smaller
#: than the 1.8-compatible default (any h5py / HDF5 >= 1.10 reads them).
LIBVER = ("v110", "latest")

#: Entry points of the ACIL base envs, for datasets written before the env is registered.
KNOWN_ENTRY_POINTS: dict[str, str] = {"ACIL/Maze2d-v0": "acgym.envs.maze:Maze2dEnv"}

_MINARI_DATA_DIR = "data"
_MINARI_METADATA = "metadata.json"
_MINARI_MAIN_FILE = "main_data.hdf5"
_DATASET_ID_RE = re.compile(r"^(?:[-_\w][-_\w/]*[-_\w]+/)?[-_\w]+?-v\d+$")
_TRAJ_RE = re.compile(r"^traj_(\d{5,})$")
_EPISODE_RE = re.compile(r"^episode_(\d+)$")


# --------------------------------------------------------------------------- Dataset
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


# --------------------------------------------------------------------------- helpers
def space_to_json(space: spaces.Space) -> str:
    """A gymnasium space as Minari's JSON string (``minari.serialization``)."""
    from minari.serialization import serialize_space

    return serialize_space(space)


def space_from_json(text: str) -> spaces.Space:
    """Inverse of :func:`space_to_json`."""
    from minari.serialization import deserialize_space

    return deserialize_space(text)


def minari_root() -> Path:
    """Minari's local dataset root: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def is_dataset_id(text: str) -> bool:
    """Whether ``text`` looks like a versioned Minari id, ``namespace/name-v<N>``."""
    return bool(_DATASET_ID_RE.match(text))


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


def _write_array(group: h5py.Group, name: str, data: np.ndarray) -> None:
    group.create_dataset(name, data=data, **(COMPRESSION if data.size > 1 else {}))


def _step_flags(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    terminated = np.zeros(len(traj), dtype=bool)
    truncated = np.zeros(len(traj), dtype=bool)
    terminated[-1] = traj.terminal
    truncated[-1] = not traj.terminal
    return terminated, truncated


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


# --------------------------------------------------------------------------- plain HDF5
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
            if traj.seed is not None:
                g.attrs["seed"] = traj.seed
            _write_array(g, "observations", traj.obs.astype(ds.observation_space.dtype))
            _write_array(g, "actions", traj.acts.astype(ds.action_space.dtype))
            if traj.rews is not None:
                _write_array(g, "rewards", traj.rews.astype(np.float64))
            terminated, truncated = _step_flags(traj)
            _write_array(g, "terminated", terminated)
            _write_array(g, "truncated", truncated)
            if traj.infos:
                gi = g.create_group("infos")
                for key, arr in traj.infos.items():
                    _write_array(gi, key, arr)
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


# --------------------------------------------------------------------------- Minari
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
    info first; :func:`load` accepts both).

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
                if traj.seed is not None:
                    g.attrs["seed"] = traj.seed
                _write_array(g, "observations", traj.obs.astype(ds.observation_space.dtype))
                _write_array(g, "actions", traj.acts.astype(ds.action_space.dtype))
                rews = traj.rews if has_rews else np.zeros(len(traj))
                _write_array(g, "rewards", np.asarray(rews, dtype=np.float64))
                terminated, truncated = _step_flags(traj)
                _write_array(g, "terminations", terminated)
                _write_array(g, "truncations", truncated)
                if traj.infos:
                    gi = g.create_group("infos")
                    for key, arr in traj.infos.items():
                        _write_array(gi, key, arr)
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


# --------------------------------------------------------------------------- load / export
def resolve(source: str | os.PathLike, root: str | os.PathLike | None = None) -> Path:
    """Where ``source`` lives: a Minari ``data`` directory or a plain HDF5 file.

    A path that exists is used as is (a Minari dataset directory, its ``data`` directory, its
    ``main_data.hdf5``, or a plain HDF5 file). Otherwise ``source`` must be a dataset id, looked
    up in ``root`` if given, else first among the datasets shipped with acgym
    (:func:`~acgym.datasets.registry.shipped_dataset_root`), then in :func:`minari_root`.

    Raises:
        DatasetError: nothing found; the message lists where it looked.
    """
    from acgym.datasets.registry import shipped_dataset_root

    path = Path(source)
    if path.exists():
        if path.is_file():
            return path.parent if path.name == _MINARI_MAIN_FILE else path
        if (path / _MINARI_DATA_DIR / _MINARI_METADATA).exists():
            return path / _MINARI_DATA_DIR
        if (path / _MINARI_METADATA).exists():
            return path
        raise DatasetError(f"{path}: a directory without a Minari dataset (no data/metadata.json)")
    text = os.fspath(source)
    if not is_dataset_id(text):
        raise DatasetError(
            f"{text}: no such file, and not a dataset id like 'acil/maze2d-expert-v0'"
        )
    roots = [Path(root)] if root is not None else [shipped_dataset_root(), minari_root()]
    for base in roots:
        candidate = base / text / _MINARI_DATA_DIR
        if (candidate / _MINARI_METADATA).exists():
            return candidate
    tried = ", ".join(str(b / text) for b in roots)
    raise DatasetError(f"dataset {text!r} not found (looked in {tried})")


def load(
    source: str | os.PathLike,
    validate: bool = True,
    constraint_checker: ConstraintChecker | None = None,
    root: str | os.PathLike | None = None,
) -> Dataset:
    """Load a dataset by id (shipped or in Minari's root) or by path (Minari or plain HDF5).

    Args:
        source: ``"acil/maze2d-expert-v0"``, a Minari dataset directory, or an ``.hdf5`` file.
        validate: run :func:`validate` (shapes, finiteness, bounds).
        constraint_checker: check every action against it too (needs ``validate=True``); use it
            for surrogate data with the constraint recorded in ``metadata.constraint``.
        root: look the id up in this root only.

    Returns:
        The :class:`Dataset`.

    Raises:
        DatasetError: not found, unreadable, mismatched or invalid; names the file and problem.

    Example:
        >>> ds = load("acil/maze2d-expert-v0")
        >>> len(ds), ds.metadata.env_id
        (100, 'ACIL/Maze2d-v0')
    """
    path = resolve(source, root)
    if path.is_dir():
        return _load_minari_dir(path, validate, constraint_checker)
    return load_hdf5(path, validate=validate, constraint_checker=constraint_checker)


def export(
    source: str | os.PathLike | Dataset,
    destination: str | os.PathLike,
    format: str = "minari",
    *,
    root: str | os.PathLike | None = None,
    overwrite: bool = False,
) -> Path:
    """Convert a dataset between the Minari and plain HDF5 formats (both ways).

    Args:
        source: a dataset id, path or loaded :class:`Dataset`.
        destination: for ``format="minari"`` a dataset id (written under ``root``, default
            :func:`minari_root`); for ``format="hdf5"`` a file path.
        format: ``"minari"`` or ``"hdf5"``.
        root: Minari root for ``format="minari"``.
        overwrite: replace an existing destination.

    Returns:
        The written dataset directory or file.
    """
    if format not in ("minari", "hdf5"):
        raise ValueError(f"format must be 'minari' or 'hdf5', got {format!r}")
    ds = source if isinstance(source, Dataset) else load(source)
    if format == "minari":
        return save_minari(ds, os.fspath(destination), root=root, overwrite=overwrite)
    if root is not None:
        raise ValueError("root only applies to format='minari'")
    return save_hdf5(ds, destination, overwrite=overwrite)
