"""baselines.adversarial: the reward wrapper, the discriminators learn, the protocol holds."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env

import acgym.datasets as d
from baselines.adversarial import AIRL, GAIL, AdversarialTrainer, GAIfO, RewardVecEnvWrapper
from baselines.adversarial.common import ShapedRewardNet
from baselines.callbacks import EvalCallback
from baselines.settings import SettingsError, UnknownSettingError

torch.set_num_threads(1)

SMALL_PPO = {"n_steps": 256, "batch_size": 64, "n_epochs": 2}


@pytest.fixture(scope="module")
def demos():
    return d.load("acil/maze2d-expert-v0").trajectories[:20]


def make(cls, demos, tmp_path=None, **kwargs):
    defaults = dict(gen_kwargs=SMALL_PPO, log_formats=["csv"], seed=0, demo_batch_size=128,
                    log_dir=None if tmp_path is None else tmp_path / cls.__name__)
    defaults.update(kwargs)
    return cls("M+B", demos, **defaults)


def test_reward_wrapper_replaces_rewards_and_records_applied_actions():
    venv = make_vec_env("ACIL/Maze2d-MB-v0", n_envs=2, seed=0)
    calls = []

    def reward_fn(obs, acts, next_obs, dones):
        calls.append((obs.copy(), acts.copy(), next_obs.copy()))
        return acts.sum(axis=1) + 7.0

    wrapped = RewardVecEnvWrapper(venv, reward_fn, buffer_size=3)
    obs0 = wrapped.reset()
    obs1, rews, _, infos = wrapped.step(np.array([[1.0, -1.0], [0.05, 0.02]], np.float32))
    # the learned reward reads the applied (projected) action
    np.testing.assert_allclose(calls[0][1], [[0.1, -0.1], [0.05, 0.02]], atol=1e-6)
    np.testing.assert_allclose(rews, [7.0, 7.07], atol=1e-5)
    np.testing.assert_array_equal(calls[0][0], obs0)
    np.testing.assert_array_equal(calls[0][2], obs1)
    assert all(info["original_env_rew"] == 0.0 for info in infos)
    assert wrapped.env_steps == 2 and wrapped.n_buffered == 2
    assert wrapped.learned_reward_sum == pytest.approx(14.07, abs=1e-5)
    wrapped.step(np.zeros((2, 2), np.float32))
    assert wrapped.n_buffered == 3  # ring buffer capacity
    batch = wrapped.sample(10, np.random.default_rng(0))
    assert batch["acts"].shape == (10, 2) and np.all(np.abs(batch["acts"]) <= 0.1 + 1e-6)
    wrapped.close()


@pytest.mark.parametrize("cls", [GAIL, GAIfO, AIRL])
def test_discriminator_learns(cls, demos):
    trainer = make(cls, demos)
    trainer.train_gen(256)  # generator samples for the discriminator
    before = trainer.disc_stats(1024)
    for _ in range(40):
        trainer.train_disc()
    after = trainer.disc_stats(1024)
    assert after["disc_loss"] < before["disc_loss"] - 0.2, (before, after)
    assert after["disc_acc"] > 0.8 and after["disc_acc"] > before["disc_acc"]
    trainer.close()


def test_discriminator_inputs(demos):
    gail, gaifo, airl = (make(c, demos[:2]) for c in (GAIL, GAIfO, AIRL))
    assert (gail.reward_net.use_action, gail.reward_net.use_next_state) == (True, False)
    assert (gaifo.reward_net.use_action, gaifo.reward_net.use_next_state) == (False, True)
    assert isinstance(airl.reward_net, ShapedRewardNet)
    assert airl.reward_net.discount == pytest.approx(airl.gen_algo.gamma)
    # GAIfO ignores the action: same logits for any action
    s = torch.as_tensor(demos[0].obs[:-1], dtype=torch.float32)
    s2 = torch.as_tensor(demos[0].obs[1:], dtype=torch.float32)
    done = torch.zeros(len(s))
    a1, a2 = torch.zeros(len(s), 2), torch.ones(len(s), 2)
    torch.testing.assert_close(gaifo.logits_expert_is_high(s, a1, s2, done),
                               gaifo.logits_expert_is_high(s, a2, s2, done))
    assert not torch.allclose(gail.logits_expert_is_high(s, a1, s2, done),
                              gail.logits_expert_is_high(s, a2, s2, done))
    # AIRL's shaping: f = g + gamma (1 - done) h(s') - h(s)
    net = airl.reward_net
    with torch.no_grad():
        f = net(s, a1, s2, done)
        expected = net.g(s, a1) + net.discount * net.h(s2) - net.h(s)
        torch.testing.assert_close(f, expected)
        f_done = net(s, a1, s2, torch.ones(len(s)))
        torch.testing.assert_close(f_done, net.g(s, a1) - net.h(s))
    for t in (gail, gaifo, airl):
        t.close()


def test_learn_respects_cap_logs_and_keeps_best(demos, tmp_path):
    trainer = make(GAIL, demos, tmp_path)
    folder = tmp_path / "GAIL"
    callback = EvalCallback(n_eval_episodes=1, eval_freq=256, log_path=folder,
                            best_model_save_path=folder)
    assert trainer.learn(600, callback=callback) is trainer
    assert trainer.env_steps == 512  # two PPO rollouts of 256; a third would pass 600
    for name in ("progress.csv", "evals.csv", "best_model.zip"):
        assert (folder / name).exists(), name
    evals = np.genfromtxt(folder / "evals.csv", delimiter=",", names=True)
    assert list(np.atleast_1d(evals["step"])) == [256, 512]
    header = (folder / "progress.csv").read_text().splitlines()[0]
    assert "disc/disc_loss" in header and "train/value_loss" in header
    progress = np.genfromtxt(folder / "progress.csv", delimiter=",", names=True)
    learned = np.atleast_1d(progress["rolloutlearned_rew_mean"])
    assert len(learned) == 2 and np.all(learned > 0)  # GAIL's -log(1 - D) is positive
    best = PPO.load(folder / "best_model.zip", device="cpu")
    action, _ = best.predict(demos[0].obs[0], deterministic=True)
    assert action.shape == (2,)
    assert callback.tracker.best["step"] in (256.0, 512.0)
    assert AdversarialTrainer.load_policy(folder / "best_model.zip").__class__ is PPO
    trainer.close()


def test_sac_generator(demos, tmp_path):
    trainer = make(GAIfO, demos, gen_algo="sac",
                   gen_kwargs={"learning_starts": 100, "batch_size": 64},
                   gen_train_timesteps=150,
                   policy_kwargs={"net_arch": [32, 32]})
    assert isinstance(trainer.gen_algo, SAC)
    trainer.learn(300)
    assert trainer.env_steps == 300 and trainer.rounds == 2
    trainer.save_policy(tmp_path / "gen.zip")  # loaded by the generator's own SB3 class
    assert type(AdversarialTrainer.load_policy(tmp_path / "gen.zip")) is SAC
    airl = make(AIRL, demos, gen_algo="sac",
                gen_kwargs={"learning_starts": 50, "batch_size": 32},
                policy_kwargs={"net_arch": [32, 32]})
    airl.learn(100)
    assert airl.env_steps == 100 and np.isfinite(airl.disc_history[-1]["disc_loss"])
    trainer.close()
    airl.close()


def test_errors(demos):
    with pytest.raises(SettingsError, match="GAIL: unknown generator 'td4'"):
        make(GAIL, demos[:1], gen_algo="td4")
    with pytest.raises(SettingsError, match="total_timesteps must be an integer >= 1"):
        make(GAIL, demos[:1]).learn(0)
    from acgym.errors import DatasetError

    with pytest.raises(SettingsError, match="unknown env 'Z\\+Z'"):
        GAIL("Z+Z", demos[:1])
    hopper_like = [d.Trajectory(obs=np.zeros((3, 11)), acts=np.zeros((2, 3)))]
    with pytest.raises(DatasetError, match="observation space"):
        make(GAIL, hopper_like)


def test_settings_are_checked_before_any_work(demos, monkeypatch):
    """Unknown keywords (the learner's, or inside gen_kwargs / policy_kwargs for the SB3
    classes) and out-of-range values fail before the env is built."""
    import baselines.adversarial.trainer as common  # the module that builds the env

    monkeypatch.setattr(common, "make_vec_env", lambda *a, **k: pytest.fail("env built"))
    cases = [
        (dict(disc_hiden=(8,)), UnknownSettingError, "did you mean 'disc_hidden'"),
        (dict(gen_kwargs={"n_stepz": 64}), UnknownSettingError,
         r"GAIL gen_kwargs \(PPO\): unknown keyword\(s\) \['n_stepz'\]; did you mean 'n_steps'"),
        (dict(gen_kwargs={"n_steps": 0}), SettingsError, "n_steps must be an integer >= 1"),
        (dict(gen_kwargs={"seed": 3}), UnknownSettingError, "gen_kwargs may not set"),
        (dict(gen_algo="sac", gen_kwargs={}, policy_kwargs={"netarch": [8]}), UnknownSettingError,
         r"policy_kwargs \(SACPolicy\)"),
        (dict(demo_batch_size=0), SettingsError, "demo_batch_size must be an integer >= 1"),
        (dict(disc_lr=0.0), SettingsError, "disc_lr must be a finite number > 0"),
        (dict(seed=-1), SettingsError, "seed must be an integer >= 0"),
    ]
    for settings, error, match in cases:
        with pytest.raises(error, match=match):
            make(GAIL, demos[:1], **settings)
    with pytest.raises(SettingsError, match="AIRL: reward_net must be a ShapedRewardNet"):
        make(AIRL, demos[:1], reward_net=torch.nn.Linear(2, 1))


def test_hopper_with_hand_made_demos():
    """A non-Maze task (no success key, 11-D observations) with tiny hand-made demos."""
    rng = np.random.default_rng(0)
    demos = [d.Trajectory(obs=rng.normal(size=(21, 11)) * 0.1,
                          acts=rng.uniform(-0.9, 0.9, size=(20, 3)), terminal=False)
             for _ in range(3)]
    trainer = GAIfO("H+B", demos, gen_kwargs={"n_steps": 128, "batch_size": 64, "n_epochs": 1},
                    log_formats=["csv"], demo_batch_size=32)
    callback = EvalCallback(n_eval_episodes=1, eval_freq=0)
    trainer.learn(128, callback=callback)
    assert trainer.env_steps == 128
    best = callback.tracker.best
    assert np.isnan(best["success_mean"]) and best["score"] == best["return_mean"]
    assert best["d_dtw_mean"] > 0
    trainer.close()
