"""baselines.bc: the loss falls, the clone matches the expert, learn / predict / save / load in
the learners' shape (and the older spaces form), input errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from stable_baselines3.common.policies import ActorCriticPolicy

import acgym.datasets as d
from acgym.datasets import Trajectory
from acgym.errors import DatasetError
from baselines.bc import BC
from baselines.common import ObsNormalizer
from baselines.settings import SettingsError, UnknownSettingError

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def maze():
    return d.load("acil/maze2d-expert-v0")


@pytest.fixture(scope="module")
def trained(maze):
    """BC on 30 demos for 400 batches (lr 3e-3), its held-out demos and their initial MSE."""
    bc = BC(maze.observation_space, maze.action_space, maze.trajectories[:30], seed=0, lr=3e-3)
    held_out = maze.trajectories[80:]
    init_mse = bc.action_mse(held_out)
    stats = bc.train(n_batches=400)
    return bc, stats, held_out, init_mse


def test_loss_falls(trained):
    _, stats, _, _ = trained
    loss = stats["loss"]
    assert loss.shape == (400,)
    assert np.mean(loss[-20:]) < np.mean(loss[:20]) - 1.0
    assert np.mean(stats["mse"][-20:]) < 0.5 * np.mean(stats["mse"][:20])


def test_clone_matches_expert_better_than_at_init(trained):
    bc, _, held_out, init_mse = trained
    mse = bc.action_mse(held_out)
    assert mse < 0.5 * init_mse, (mse, init_mse)


def test_save_load_round_trip(trained, maze, tmp_path):
    bc, _, _, _ = trained
    path = tmp_path / "sub" / "bc_policy.zip"
    bc.save_policy(path)
    obs = maze.trajectories[90].obs
    expected, _ = bc.policy.predict(obs, deterministic=True)
    for loaded in (BC.load_policy(path), ActorCriticPolicy.load(str(path), device="cpu")):
        assert isinstance(loaded.features_extractor, ObsNormalizer)
        got, _ = loaded.predict(obs, deterministic=True)
        np.testing.assert_allclose(got, expected, atol=1e-6)
    # single observation, SB3 style
    action, _ = loaded.predict(obs[0], deterministic=True)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)


def test_accepts_dataset_trajectories_transitions(maze):
    trajs = maze.trajectories[:3]
    sources = {
        "dataset": d.Dataset(trajs, maze.metadata, maze.observation_space, maze.action_space),
        "trajectories": trajs,
        "transitions": d.flatten_trajectories(trajs),
    }
    sizes = {k: BC(maze.observation_space, maze.action_space, v).n_demos
             for k, v in sources.items()}
    assert len(set(sizes.values())) == 1 and sizes["dataset"] == sum(len(t) for t in trajs)


def test_same_seed_same_policy(maze):
    def run(seed):
        bc = BC(maze.observation_space, maze.action_space, maze.trajectories[:2], seed=seed,
                batch_size=64)
        bc.train(n_batches=5)
        return bc.policy.parameters_to_vector()

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_l2_and_entropy_terms(maze):
    bc = BC(maze.observation_space, maze.action_space, maze.trajectories[:2], l2_weight=0.5,
            ent_weight=0.1)
    obs = torch.as_tensor(bc.transitions.obs[:32], dtype=torch.float32)
    acts = torch.as_tensor(bc.transitions.acts[:32])
    loss, terms = bc.loss(obs, acts)
    sq = sum(float((p.detach() ** 2).sum()) for p in bc.policy.parameters()) / 2
    assert terms["l2_norm"] == pytest.approx(sq, rel=1e-5)
    assert terms["l2_loss"] == pytest.approx(0.5 * sq, rel=1e-5)
    assert terms["ent_loss"] == pytest.approx(-0.1 * terms["entropy"], rel=1e-5)
    assert float(loss.detach()) == pytest.approx(
        terms["neglogp"] + terms["ent_loss"] + terms["l2_loss"], rel=1e-5)


def test_on_epoch_end_can_stop(maze):
    bc = BC(maze.observation_space, maze.action_space, maze.trajectories[:2], batch_size=50)
    calls = []
    stats = bc.train(n_epochs=10, on_epoch_end=lambda: calls.append(1) or False)
    assert len(calls) == 1
    assert len(stats["loss"]) == bc.n_demos // 50


def test_errors(maze):
    obs_space, act_space = maze.observation_space, maze.action_space
    bc = BC(obs_space, act_space, maze.trajectories[:1])
    with pytest.raises(ValueError, match="exactly one of n_epochs and n_batches"):
        bc.train()
    with pytest.raises(ValueError, match="exactly one of n_epochs and n_batches"):
        bc.train(n_epochs=1, n_batches=1)
    bad_obs = Trajectory(obs=np.zeros((3, 4)), acts=np.zeros((2, 2)))
    with pytest.raises(DatasetError, match=r"observations have shape \(4,\)"):
        BC(obs_space, act_space, [bad_obs])
    outside = Trajectory(obs=np.zeros((3, 6)), acts=np.full((2, 2), 1.5))
    with pytest.raises(DatasetError, match="leave the action space"):
        BC(obs_space, act_space, [outside])
    with pytest.raises(DatasetError, match="not found"):
        BC(obs_space, act_space, "acil/no-such-dataset-v0")
    with pytest.raises(DatasetError, match="empty"):
        BC(obs_space, act_space, [])


def test_obs_noise_scale_and_determinism(maze):
    demos = maze.trajectories[:3]
    bc = BC(maze.observation_space, maze.action_space, demos, obs_noise=0.2, seed=1)
    std = bc.transitions.obs.std(axis=0)
    obs = torch.zeros((20_000, bc.transitions.obs.shape[1]))
    noise = bc._noisy(obs).numpy()
    np.testing.assert_allclose(noise.mean(axis=0), 0.0, atol=0.01 * std.max())
    np.testing.assert_allclose(noise.std(axis=0), 0.2 * std, rtol=0.03)

    def run(**kwargs):
        b = BC(maze.observation_space, maze.action_space, demos, seed=3, batch_size=64, **kwargs)
        b.train(n_batches=5)
        return b.policy.parameters_to_vector()

    np.testing.assert_array_equal(run(obs_noise=0.0), run())  # the default path is untouched
    np.testing.assert_array_equal(run(obs_noise=0.1), run(obs_noise=0.1))
    assert not np.array_equal(run(obs_noise=0.1), run())


def test_obs_noise_errors(maze):
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="obs_noise must be a finite number >= 0"):
            BC(maze.observation_space, maze.action_space, maze.trajectories[:1], obs_noise=bad)


def test_cli_passes_bc_settings_and_names_unknown_ones(tmp_path, capsys):
    from acil.cli import main

    out = tmp_path / "bc.zip"
    base = ["bc", "--data", "acil/maze2d-expert-v0", "--task", "M+B", "--batches", "3",
            "--device", "cpu", "--out", str(out)]
    assert main(base + ["--bc", "obs_noise=0.1", "--bc", "batch_size=32"]) == 0
    assert out.exists()
    capsys.readouterr()
    assert main(base + ["--bc", "batch_size=0"]) == 2  # the settings reach BC, which checks them
    assert "BC: batch_size must be an integer >= 1, got 0" in capsys.readouterr().err
    assert main(base + ["--bc", "obs_nois=0.1"]) == 2
    err = capsys.readouterr().err
    assert "unknown BC setting(s) ['obs_nois']" in err and "obs_noise" in err
    # what `acil bc` saved (the whole BC) is what `acil evaluate` reads
    assert isinstance(BC.load_policy(out, device="cpu"), ActorCriticPolicy)
    report = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", str(out), "--task", "M+B", "--episodes", "2",
                 "--seed", "7", "--out", str(report)]) == 0
    printed = json.loads(capsys.readouterr().out.split("wrote")[0])
    written = json.loads(report.read_text())
    assert written["ends"] == printed["ends"] and sum(printed["ends"].values()) == 2
    assert written["per_episode"]["seeds"] == [7, 8]
    assert len(written["per_episode"]["ends"]) == 2 and printed["n_episodes"] == 2
    # bad input: one line, exit 2, before any episode runs
    assert main(["evaluate", "--policy", str(out), "--task", "M+B", "--episodes", "0"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert main(["evaluate", "--policy", str(tmp_path / "none.zip"), "--task", "M+B"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_learn_is_train_by_batches_and_resumes_exactly(maze, tmp_path):
    """learn(n) counts gradient steps; learn(a) + save/load + learn(b) == learn(a + b), bit for
    bit (BC draws only from its own seeded generator)."""
    demos = maze.trajectories[:4]
    by_train = BC(maze.observation_space, maze.action_space, demos, seed=2, batch_size=64,
                  obs_noise=0.1)
    by_train.train(n_batches=30)
    straight = BC("M+B", demos, seed=2, batch_size=64, obs_noise=0.1).learn(30)
    assert straight.num_timesteps == 30 and straight.env_steps == 0
    vector = straight.policy.parameters_to_vector()
    np.testing.assert_array_equal(by_train.policy.parameters_to_vector(), vector)
    # 7 is inside the first epoch and 30 two epochs on: the rest of an epoch carries over
    first = BC("M+B", demos, seed=2, batch_size=64, obs_noise=0.1).learn(7)
    assert 7 < first.batches_per_epoch < 15
    first.save(tmp_path / "bc")  # as SB3: ".zip" added
    resumed = BC.load(tmp_path / "bc").learn(23)
    assert resumed.num_timesteps == 30
    np.testing.assert_array_equal(resumed.policy.parameters_to_vector(), vector)
    action, state = resumed.predict(demos[0].obs[0])
    assert action.shape == (2,) and state is None


def test_learn_calls_the_callback_each_gradient_step(maze):
    calls = []
    bc = BC("ACIL/Maze2d-MB-v0", maze.trajectories[:2], batch_size=32)
    bc.learn(7, callback=lambda _locals, _globals: calls.append(bc.num_timesteps) or True)
    assert calls == list(range(1, 8))
    stop = BC("M+B", maze.trajectories[:2], batch_size=32)
    stop.learn(50, callback=lambda *_: stop.num_timesteps < 4)
    assert stop.num_timesteps == 4


def test_settings_errors(maze):
    demos = maze.trajectories[:1]
    with pytest.raises(UnknownSettingError, match=r"BC: unknown setting\(s\) \['batchsize'\]; "
                       "did you mean 'batch_size'"):
        BC("M+B", demos, batchsize=3)
    for bad, match in (({"batch_size": 0}, "batch_size must be an integer >= 1, got 0"),
                       ({"lr": -1.0}, "lr must be a finite number > 0"),
                       ({"l2_weight": -1.0}, "l2_weight must be a finite number >= 0")):
        with pytest.raises(SettingsError, match=match):
            BC("M+B", demos, **bad)
    with pytest.raises(SettingsError, match="unknown env 'NoSuchEnv-v9'"):
        BC("NoSuchEnv-v9", demos)
    with pytest.raises(SettingsError, match="total_timesteps must be an integer >= 1"):
        BC("M+B", demos).learn(0)
