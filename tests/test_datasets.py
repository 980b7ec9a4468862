"""acgym.datasets: types, metadata, shipped data, Minari / HDF5 round trips, validation errors."""

from __future__ import annotations

import json
import os
import pickle
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from gymnasium import spaces

import acgym.datasets as d
from acgym.datasets import episodes as storage  # the shared episode writer (_write_array)
from acgym.errors import DatasetError

MAZE_ID = "acil/maze2d-expert-v0"
OBS_SPACE = spaces.Box(-np.inf, np.inf, (6,), np.float64)
ACT_SPACE = spaces.Box(-1.0, 1.0, (2,), np.float32)
BOX = {"type": "box", "bound": 0.1}


def box_checker(obs, acts):
    return np.all(np.abs(acts) <= 0.1 + 1e-6, axis=1)


@pytest.fixture(scope="module")
def shipped():
    return d.load(MAZE_ID)


@pytest.fixture()
def small(shipped):
    """Five shipped trajectories as a new expert dataset (fast to write)."""
    return d.Dataset(shipped.trajectories[:5], shipped.metadata, OBS_SPACE, ACT_SPACE)


def surrogate(shipped, clip=True):
    trajs = [
        d.Trajectory(
            obs=t.obs,
            acts=np.clip(t.acts, -0.1, 0.1) if clip else t.acts,
            rews=t.rews,
            infos={"dtw": np.linspace(0, 1, len(t))},
            terminal=t.terminal,
        )
        for t in shipped.trajectories[:3]
    ]
    meta = d.DatasetMetadata(
        env_id="ACIL/Maze2d-MB-v0",
        task="M+B",
        kind="surrogate",
        constraint=BOX,
        expert_return=1.0,
        command="acil surrogate maze2d --task M+B",
    )
    return trajs, meta


def assert_same(a: d.Dataset, b: d.Dataset) -> None:
    assert len(a) == len(b)
    assert a.metadata == b.metadata
    assert a.observation_space == b.observation_space and a.action_space == b.action_space
    for ta, tb in zip(a, b):
        np.testing.assert_array_equal(ta.obs, tb.obs)
        np.testing.assert_array_equal(ta.acts, tb.acts)
        np.testing.assert_array_equal(ta.rews, tb.rews)
        assert ta.terminal == tb.terminal and ta.seed == tb.seed
        assert (ta.infos or {}).keys() == (tb.infos or {}).keys()
        for key in ta.infos or {}:
            np.testing.assert_array_equal(ta.infos[key], tb.infos[key])


# --------------------------------------------------------------------------- types
def test_trajectory_validates_shapes():
    obs, acts = np.zeros((4, 3)), np.zeros((3, 2))
    assert len(d.Trajectory(obs, acts)) == 3
    with pytest.raises(ValueError, match="one longer"):
        d.Trajectory(np.zeros((3, 3)), acts)
    with pytest.raises(ValueError, match="2-D"):
        d.Trajectory(np.zeros(4), acts)
    with pytest.raises(ValueError, match="at least one action"):
        d.Trajectory(np.zeros((1, 3)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="one entry per action"):
        d.Trajectory(obs, acts, rews=np.zeros(4))
    with pytest.raises(ValueError, match="3 entries"):
        d.Trajectory(obs, acts, infos={"x": np.zeros(4)})
    with pytest.raises(TypeError, match="numeric"):
        d.Trajectory(obs, acts, infos={"x": np.array(["a", "b", "c"])})
    with pytest.raises(TypeError, match="bool"):
        d.Trajectory(obs, acts, terminal=1)


def test_flatten_trajectories_like_imitation():
    a = d.Trajectory(
        np.arange(8.0).reshape(4, 2),
        np.ones((3, 1)),
        rews=np.ones(3),
        infos={"k": np.arange(3), "only_a": np.zeros(3)},
        terminal=True,
    )
    b = d.Trajectory(
        np.arange(6.0).reshape(3, 2),
        np.zeros((2, 1)),
        rews=np.zeros(2),
        infos={"k": np.arange(2)},
        terminal=False,
    )
    t = d.flatten_trajectories([a, b])
    assert len(t) == 5 and t.obs.shape == (5, 2) and t.acts.shape == (5, 1)
    np.testing.assert_array_equal(t.next_obs[0], a.obs[1])
    np.testing.assert_array_equal(t.next_obs[2], a.obs[3])  # last of a: the final obs
    np.testing.assert_array_equal(t.obs[3], b.obs[0])
    assert t.dones.tolist() == [False, False, True, False, False]  # truncation is not done
    assert t.rews.tolist() == [1, 1, 1, 0, 0] and list(t.infos) == ["k"]
    assert len(t[1:3]) == 2 and len(t[-1]) == 1 and t[t.dones].obs.shape == (1, 2)
    no_rews = d.flatten_trajectories([a, d.Trajectory(b.obs, b.acts)])
    assert no_rews.rews is None and no_rews.infos is None
    with pytest.raises(ValueError, match="dims"):
        d.flatten_trajectories([a, d.Trajectory(np.zeros((2, 5)), np.zeros((1, 1)))])
    with pytest.raises(ValueError, match="at least one"):
        d.flatten_trajectories([])


def test_metadata_rules_and_round_trip():
    meta = d.DatasetMetadata("ACIL/Maze2d-MB-v0", task="M+B", kind="surrogate", constraint=BOX)
    assert d.DatasetMetadata.from_dict(json.loads(json.dumps(meta.to_dict()))) == meta
    with pytest.raises(ValueError, match="constraint"):
        d.DatasetMetadata("ACIL/Maze2d-v0", kind="surrogate")
    with pytest.raises(ValueError, match="JSON"):
        d.DatasetMetadata("ACIL/Maze2d-v0", extra={"f": object()})
    with pytest.raises(ValueError, match="unknown metadata keys"):
        d.DatasetMetadata.from_dict({"env_id": "x", "color": "red"})
    with pytest.raises(ValueError, match="kind"):
        d.DatasetMetadata("ACIL/Maze2d-v0", kind="demo")
    with pytest.raises(ValueError, match="newer"):
        d.DatasetMetadata.from_dict({"env_id": "x", "version": 99})


# --------------------------------------------------------------------------- shipped data
def test_shipped_maze_dataset(shipped):
    assert MAZE_ID in d.shipped_datasets() and MAZE_ID in d.KNOWN_DATASETS
    assert {"acil/hopper-expert-v0", "acil/halfcheetah-expert-v0", "acil/wipe-expert-v0"} <= set(
        d.KNOWN_DATASETS
    )
    assert len(shipped) == 100 and shipped.dataset_id == MAZE_ID
    assert 17_000 < shipped.total_steps < 20_000  # the paper: 18,525 pairs
    assert shipped.metadata.env_id == "ACIL/Maze2d-v0" and shipped.metadata.task is None
    assert shipped.metadata.expert_return == 1.0
    assert all(t.terminal and t.episode_return == 1.0 for t in shipped)
    assert shipped.observation_space == OBS_SPACE and shipped.action_space == ACT_SPACE
    batch = shipped.transitions()
    assert batch.obs.shape == (shipped.total_steps, 6) and batch.dones.sum() == 100
    assert json.loads(shipped.env_spec)["entry_point"] == "acgym.envs.maze:Maze2dEnv"
    size = sum(f.stat().st_size for f in (d.shipped_dataset_root() / MAZE_ID).rglob("*"))
    assert size < 2_000_000


def test_minari_load_dataset_reads_the_shipped_root(shipped, monkeypatch):
    import minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(d.shipped_dataset_root()))
    mds = minari.load_dataset(MAZE_ID)
    assert mds.total_episodes == 100 and mds.total_steps == shipped.total_steps
    assert mds.observation_space == OBS_SPACE and mds.env_spec.id == "ACIL/Maze2d-v0"
    ep = mds[7]
    np.testing.assert_array_equal(ep.observations, shipped[7].obs)
    np.testing.assert_array_equal(ep.actions, shipped[7].acts)
    assert ep.terminations[-1] and not ep.truncations.any()
    assert MAZE_ID in minari.list_local_datasets()


def test_no_pickle_anywhere_in_the_data_path(monkeypatch, tmp_path, small):
    import minari

    def forbidden(*args, **kwargs):
        raise AssertionError("pickle was used")

    for name in ("load", "loads", "Unpickler"):
        monkeypatch.setattr(pickle, name, forbidden)
    monkeypatch.setattr(np, "load", forbidden)
    d.load(MAZE_ID)
    d.save_hdf5(small, tmp_path / "x.hdf5")
    d.load(tmp_path / "x.hdf5")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(d.shipped_dataset_root()))
    for _ in minari.load_dataset(MAZE_ID):
        pass


# --------------------------------------------------------------------------- round trips
def test_hdf5_and_minari_round_trips(small, tmp_path, monkeypatch):
    import minari

    h5 = d.save_hdf5(small, tmp_path / "a.hdf5")
    assert_same(small, d.load_hdf5(h5))
    out = d.export(h5, "acil/test-expert-v0", format="minari", root=tmp_path / "root")
    assert out == tmp_path / "root" / "acil" / "test-expert-v0"
    via_minari = d.load("acil/test-expert-v0", root=tmp_path / "root")
    assert_same(small, via_minari)
    back = d.export(out, tmp_path / "b.hdf5", format="hdf5")
    assert_same(small, d.load(back))
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "root"))
    assert_same(small, d.load("acil/test-expert-v0"))  # found through Minari's root
    assert minari.load_dataset("acil/test-expert-v0").total_steps == small.total_steps
    with pytest.raises(ValueError, match="format"):
        d.export(h5, tmp_path / "c", format="npz")


def test_surrogate_round_trip_and_constraint_check(shipped, tmp_path):
    trajs, meta = surrogate(shipped)
    path = d.save_minari(
        trajs,
        "acil/maze2d-mb-surrogate-v0",
        meta,
        root=tmp_path,
        observation_space=OBS_SPACE,
        action_space=ACT_SPACE,
        constraint_checker=box_checker,
    )
    ds = d.load(path, constraint_checker=box_checker)
    assert ds.metadata.constraint == BOX and ds.metadata.kind == "surrogate"
    h5 = d.export(ds, tmp_path / "s.hdf5", format="hdf5")
    assert_same(ds, d.load(h5, constraint_checker=box_checker))
    bad_trajs, _ = surrogate(shipped, clip=False)
    bad = d.save_hdf5(
        bad_trajs, tmp_path / "bad.hdf5", meta, observation_space=OBS_SPACE, action_space=ACT_SPACE
    )
    # inside the action space, but surrogate data is checked against its recorded constraint
    with pytest.raises(DatasetError, match=r"bad\.hdf5.*violate the constraint.*trajectory 0"):
        d.load(bad)
    with pytest.raises(DatasetError, match=r"bad\.hdf5.*violate the constraint.*trajectory 0"):
        d.load(bad, constraint_checker=box_checker)
    d.load(bad, validate=False)  # an explicit opt-out still reads it
    with pytest.raises(DatasetError, match="violate"):
        d.save_hdf5(
            bad_trajs,
            tmp_path / "bad2.hdf5",
            meta,
            observation_space=OBS_SPACE,
            action_space=ACT_SPACE,
            constraint_checker=box_checker,
        )
    assert not (tmp_path / "bad2.hdf5").exists()
    with pytest.raises(ValueError, match="validate=True"):
        d.load(bad, validate=False, constraint_checker=box_checker)


def test_reads_minari_datasets_written_by_minari(tmp_path, monkeypatch):
    """Minari's own writer (infos with the reset entry first, no acil metadata)."""
    import minari
    from minari.data_collector import EpisodeBuffer

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    rng = np.random.default_rng(0)
    buffers = [
        EpisodeBuffer(
            observations=rng.normal(size=(6, 6)),
            actions=rng.uniform(-1, 1, (5, 2)),
            rewards=np.zeros(5),
            terminations=[False] * 4 + [True],
            truncations=[False] * 5,
            infos={"success": np.array([False] * 5 + [True])},
            id=i,
        )
        for i in range(2)
    ]
    with pytest.warns(UserWarning):
        minari.create_dataset_from_buffers(
            "other/test-v0", buffers, observation_space=OBS_SPACE, action_space=ACT_SPACE
        )
    ds = d.load("other/test-v0")
    assert len(ds) == 2 and ds.metadata.kind == "other" and ds[0].terminal
    assert ds[0].infos["success"].tolist() == [False] * 4 + [True]  # reset info dropped


# --------------------------------------------------------------------------- failures
def _copy_plain(small, tmp_path) -> Path:
    return d.save_hdf5(small, tmp_path / "data.hdf5")


def test_truncated_hdf5_raises_dataset_error_naming_the_file(small, tmp_path):
    path = _copy_plain(small, tmp_path)
    with open(path, "r+b") as fh:
        fh.truncate(os.path.getsize(path) // 2)
    with pytest.raises(DatasetError, match=r"data\.hdf5"):
        d.load(path)
    root = tmp_path / "root"
    ds_dir = d.save_minari(small, "acil/cut-v0", root=root)
    main = ds_dir / "data" / "main_data.hdf5"
    with open(main, "r+b") as fh:
        fh.truncate(os.path.getsize(main) // 3)
    with pytest.raises(DatasetError, match=r"main_data\.hdf5"):
        d.load("acil/cut-v0", root=root)


def test_nan_raises_dataset_error(small, tmp_path):
    path = _copy_plain(small, tmp_path)
    with h5py.File(path, "r+") as f:
        f["traj_00002/observations"][10, 1] = np.nan
    with pytest.raises(DatasetError, match=r"data\.hdf5: trajectory 2: observations hold NaN.*10"):
        d.load(path)
    assert len(d.load(path, validate=False)) == 5  # validation is what catches it


def test_wrong_shapes_raise_dataset_error(small, tmp_path):
    path = _copy_plain(small, tmp_path)
    with h5py.File(path, "r+") as f:
        acts = f["traj_00001/actions"][()]
        del f["traj_00001/actions"]
        f["traj_00001/actions"] = np.concatenate([acts, acts[:, :1]], axis=1)
    with pytest.raises(DatasetError, match=r"trajectory 1: actions have shape \(\d+, 3\)"):
        d.load(path)
    with h5py.File(path, "r+") as f:
        del f["traj_00001/actions"]
        f["traj_00001/actions"] = acts[:-1]
    with pytest.raises(DatasetError, match=r"traj_00001.*one longer"):
        d.load(path)


def test_action_outside_the_space_raises(small, tmp_path):
    path = _copy_plain(small, tmp_path)
    with h5py.File(path, "r+") as f:
        f["traj_00000/actions"][3, 0] = 1.5
    with pytest.raises(DatasetError, match="action at step 3 is outside the space"):
        d.load(path)


def test_mismatched_or_missing_files_raise(small, tmp_path):
    with pytest.raises(DatasetError, match="not found"):
        d.load("acil/nothing-v0")
    with pytest.raises(DatasetError, match="no such file"):
        d.load(tmp_path / "missing.hdf5")
    foreign = tmp_path / "foreign.hdf5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(DatasetError, match=r"foreign\.hdf5: not an ACIL trajectory file"):
        d.load(foreign)
    root = tmp_path / "root"
    data = d.save_minari(small, "acil/edit-v0", root=root) / "data"
    meta = json.loads((data / "metadata.json").read_text())
    meta["total_episodes"] = 6
    (data / "metadata.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="total_episodes=6"):
        d.load(data)
    (data / "metadata.json").write_text("{not json")
    with pytest.raises(DatasetError, match=r"metadata\.json"):
        d.load(data)
    path = _copy_plain(small, tmp_path)
    with h5py.File(path, "r+") as f:
        del f["traj_00004"]
    with pytest.raises(DatasetError, match="n_trajectories=5"):
        d.load(path)


def test_writes_are_atomic(small, tmp_path, monkeypatch):
    path = d.save_hdf5(small, tmp_path / "keep.hdf5")
    before = path.read_bytes()
    with pytest.raises(FileExistsError):
        d.save_hdf5(small, path)
    calls = {"n": 0}
    real = storage._write_array

    def crash_later(group, name, data):
        calls["n"] += 1
        if calls["n"] > 7:
            raise KeyboardInterrupt("simulated crash")
        real(group, name, data)

    monkeypatch.setattr(storage, "_write_array", crash_later)
    with pytest.raises(KeyboardInterrupt):
        d.save_hdf5(small, path, overwrite=True)
    calls["n"] = 0
    with pytest.raises(KeyboardInterrupt):
        d.save_minari(small, "acil/crash-v0", root=tmp_path / "root")
    monkeypatch.setattr(storage, "_write_array", real)
    assert path.read_bytes() == before  # the old file survives a crash mid-write
    leftovers = [p.name for p in tmp_path.rglob("*") if p.name.startswith(".")]
    assert leftovers == [] and not (tmp_path / "root" / "acil" / "crash-v0").exists()
    d.save_minari(small, "acil/crash-v0", root=tmp_path / "root")
    d.save_minari(small, "acil/crash-v0", root=tmp_path / "root", overwrite=True)
    assert len(d.load("acil/crash-v0", root=tmp_path / "root")) == 5
    shutil.rmtree(tmp_path / "root")


def test_save_rejects_bad_input(small, tmp_path):
    nan = d.Trajectory(np.full((3, 6), np.nan), np.zeros((2, 2), np.float32))
    with pytest.raises(DatasetError, match="NaN"):
        d.save_hdf5(
            [nan],
            tmp_path / "n.hdf5",
            small.metadata,
            observation_space=OBS_SPACE,
            action_space=ACT_SPACE,
        )
    with pytest.raises(ValueError, match="namespace/name-v0"):
        d.save_minari(small, "no-version", root=tmp_path)
    with pytest.raises(DatasetError, match="pass observation_space"):
        d.save_hdf5(list(small), tmp_path / "s.hdf5", {"env_id": "Unregistered/Env-v0"})
    mixed = [small[0], d.Trajectory(small[1].obs, small[1].acts)]
    with pytest.raises(DatasetError, match="rewards"):
        d.save_hdf5(
            mixed,
            tmp_path / "m.hdf5",
            small.metadata,
            observation_space=OBS_SPACE,
            action_space=ACT_SPACE,
        )
    assert list(tmp_path.iterdir()) == []
