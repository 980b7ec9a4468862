"""baselines.sail: the critic, IDM and VAE learn; the prior loss pulls the policy; the runner
runs SAIL and its checkpoint loads with PPO.load."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import acgym.datasets as d
from acil.compare import CompareConfig, RunSpec, execute_run
from baselines.sail import SAIL
from baselines.settings import SettingsError

torch.set_num_threads(1)

TINY = dict(gen_kwargs={"n_steps": 256, "batch_size": 64, "n_epochs": 2}, vae_steps=20,
            idm_warmup_steps=20, idm_steps=20, pretrain_policy_steps=20, critic_steps=5,
            random_steps=256, freeze_policy_steps=256)


@pytest.fixture(scope="module")
def demos():
    return d.load("acil/maze2d-expert-v0").trajectories[:10]


def make(demos, **kwargs):
    defaults = dict(TINY, log_formats=["csv"], seed=0)
    defaults.update(kwargs)
    return SAIL("M+B", demos, **defaults)


def test_training_signals_improve(demos):
    sail = make(demos)
    vae = sail.fit_vae(300)
    assert vae["vae_error"] < 0.3 * vae["vae_error_before"], vae
    assert sail.collect_random(512) == 512 and sail.env_steps == 512
    data = sail.agent.everything()
    assert np.all(np.abs(data["acts"]) <= 0.1 + 1e-6)  # applied (projected) actions
    idm = sail.fit_idm(200)
    assert idm["idm_error"] < 0.2 * idm["idm_error_before"], idm
    # the WGAN critic separates expert states from the learner's (random-action) states
    assert sail.reward_fn(data["obs"][:3], data["acts"][:3], data["next_obs"][:3],
                          data["dones"][:3]).tolist() == [0.0, 0.0, 0.0]
    critic = sail.train_critic(60)
    assert critic["critic_gap"] > critic["critic_gap_before"] + 1.0, critic
    assert critic["critic_gap"] > 1.0
    # reward = 0.1 * (f(s') - mean over expert states of f): higher on expert transitions
    r_agent = sail.reward_fn(data["obs"], data["acts"], data["next_obs"], data["dones"])
    e = sail.demos
    r_expert = sail.reward_fn(e.obs, e.acts, e.next_obs, e.dones)
    assert r_expert.mean() == pytest.approx(0.0, abs=0.05)
    assert r_agent.mean() < r_expert.mean() - 0.05
    sail.close()


def test_prior_loss_pulls_the_policy_to_the_prior(demos):
    sail = make(demos, ppo_coef=0.0, gen_kwargs={"n_steps": 256, "batch_size": 64,
                                                 "n_epochs": 10, "learning_rate": 3e-3})
    target = torch.tensor([0.05, -0.05])
    sail.ppo.prior_mean_fn = lambda obs: target.expand(len(obs), 2)

    def mean_error(obs):
        with torch.no_grad():
            mean = sail.ppo.policy.get_distribution(obs).distribution.mean
        return float(((mean - target) ** 2).mean())

    sail.ppo.freeze_policy = True
    obs = torch.as_tensor(demos[0].obs[:50], dtype=torch.float32)
    before = mean_error(obs)
    sail.ppo.learn(256, reset_num_timesteps=False)
    assert mean_error(obs) == pytest.approx(before)  # frozen: only the value function learns
    obs = torch.as_tensor(sail.ppo.rollout_buffer.observations.reshape(-1, 6), dtype=torch.float32)
    before = mean_error(obs)
    sail.ppo.freeze_policy = False
    sail.ppo.learn(256, reset_num_timesteps=False)
    assert mean_error(obs) < 0.2 * before  # on the states of the frozen rollout
    sail.close()


def test_runner_smoke_and_save_load(demos, tmp_path):
    experts = tmp_path / "experts.hdf5"
    ds = d.load("acil/maze2d-expert-v0")
    d.save_hdf5(ds.trajectories[:3], experts, ds.metadata)
    cfg = CompareConfig(tasks=["M+B"], methods=["sail"], data=["original"], seeds=[0],
                        out=str(tmp_path), total_timesteps=1000, eval_every=512,
                        eval_episodes=1, final_episodes=1, log_formats=["csv"],
                        experts={"M+B": str(experts)}, method_kwargs={"sail": TINY})
    status = execute_run(RunSpec("M+B", "sail", "original", 0), cfg)
    assert status["status"] == "done", status
    run = tmp_path / "runs/M-B/sail/original/seed0"
    result = json.loads((run / "result.json").read_text())
    # 256 random steps + 2 PPO rollouts of 256; a third would pass the 1000-step cap
    assert result["env_steps"] == 768
    # every 512 steps (after the first rollout) and at the end
    evals = np.genfromtxt(run / "evals.csv", delimiter=",", names=True)
    assert list(np.atleast_1d(evals["step"])) == [512, 768]
    header = (run / "progress.csv").read_text().splitlines()[0]
    assert "sail/critic_gap" in header and "sail/prior_loss" in header
    model = PPO.load(run / "best_model.zip", device="cpu")
    action, _ = model.predict(ds.trajectories[0].obs[0], deterministic=True)
    assert action.shape == (2,)
    assert (run / "final_model.zip").exists()


def test_errors(demos):
    with pytest.raises(SettingsError, match="SAIL: prior_std must be a finite number > 0"):
        make(demos, prior_std=0.0)
    with pytest.raises(SettingsError, match="critic_steps must be an integer >= 0"):
        make(demos, critic_steps=-1)
    sail = make(demos)
    from acgym.errors import ACILError

    with pytest.raises(ACILError, match="no learner transitions"):
        sail.train_critic()
    sail.close()


def test_save_load_round_trip(demos, tmp_path):
    sail = make(demos)
    sail.learn(512)  # 256 random steps, one PPO rollout and update
    assert sail.env_steps == 512 and sail.iterations == 1
    path = tmp_path / "model.zip"
    sail.checkpoint.save(path)
    loaded = SAIL.load_policy(path, device="cpu")
    assert type(loaded).__name__ == "PPO"
    obs = np.concatenate([t.obs[::10] for t in demos[:3]]).astype(np.float32)
    before, _ = sail.checkpoint.predict(obs, deterministic=True)
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(after, before, atol=1e-6)
    # the demo-statistics observation normaliser travels inside the saved policy
    mean = loaded.policy.features_extractor.mean.numpy()
    np.testing.assert_allclose(mean, sail.demos.obs.mean(axis=0), rtol=1e-4, atol=1e-4)
    sail.close()
