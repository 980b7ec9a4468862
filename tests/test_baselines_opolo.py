"""baselines.opolo: the IDM and the discriminator learn, the critic target has its (1 - done)
mask, the inverse-action term pulls the actor, the runner runs OPOLO and its checkpoint loads
with TD3.load."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.type_aliases import ReplayBufferSamples

import acgym.datasets as d
from acil.compare import CompareConfig, RunSpec, execute_run
from baselines.opolo import OPOLO
from baselines.settings import SettingsError

torch.set_num_threads(1)

TINY = dict(gen_kwargs={"learning_starts": 200, "batch_size": 32},
            policy_kwargs={"net_arch": [32, 32]}, disc_hidden=(32, 32), idm_hidden=(32, 32),
            idm_warmup_steps=50, disc_update_every=100, idm_update_every=100)


@pytest.fixture(scope="module")
def demos():
    return d.load("acil/maze2d-expert-v0").trajectories[:10]


def make(demos, **kwargs):
    defaults = dict(log_formats=["csv"], seed=0, gen_kwargs={"learning_starts": 10_000})
    defaults.update(kwargs)
    return OPOLO("M+B", demos, **defaults)


def test_idm_and_discriminator_learn(demos):
    opolo = make(demos)
    opolo.learn(400)  # random actions only
    assert torch.all(opolo.agent_batch(100)["acts"].abs() <= 0.1 + 1e-6)
    idm = opolo.fit_idm(300)
    assert idm["idm_error"] < 0.2 * idm["idm_error_before"], idm
    assert opolo.algo.expert_sampler is not None
    s_e, a_inv = opolo.inverse_actions(16)
    assert s_e.shape == (16, 6) and a_inv.shape == (16, 2)
    assert torch.all(a_inv.abs() <= 1.0)
    before = opolo.disc_stats()
    opolo.train_disc(80)
    after = opolo.disc_stats()
    assert after["disc_loss"] < before["disc_loss"] - 0.2, (before, after)
    assert after["disc_acc"] > 0.8
    r_e = opolo.reward(opolo.expert_batch(500)).mean()
    r_a = opolo.reward(opolo.agent_batch(500)).mean()
    assert r_e > r_a + 0.5
    opolo.close()


def test_critic_target_masks_terminal_transitions(demos):
    opolo = make(demos)
    td3 = opolo.algo
    n = 4
    data = ReplayBufferSamples(torch.zeros(n, 6), torch.zeros(n, 2), torch.ones(n, 6),
                               torch.tensor([[0.0], [1.0], [0.0], [1.0]]),
                               torch.full((n, 1), 2.0))
    y = td3.critic_targets(data)
    assert torch.allclose(y[[1, 3]], torch.full((2, 1), 2.0))  # done: reward only
    assert not torch.allclose(y[[0, 2]], torch.full((2, 1), 2.0))
    opolo.close()


def test_inverse_action_term_pulls_the_actor(demos):
    opolo = make(demos, idm_coef=10.0, gen_kwargs={"learning_starts": 0, "batch_size": 64},
                 policy_kwargs={"net_arch": [64, 64]})
    opolo.learn(100)  # TD3 updates from the first step; no IDM yet
    obs = opolo.expert["obs"][:64]
    target = torch.tensor([0.5, -0.5])
    opolo.algo.expert_sampler = lambda: (obs, target.expand(len(obs), 2))

    def error():
        with torch.no_grad():
            return float(((opolo.algo.actor(obs) - target) ** 2).mean())

    before = error()
    opolo.algo.train(gradient_steps=100, batch_size=64)
    assert error() < 0.3 * before
    opolo.close()


def test_runner_smoke_and_save_load(tmp_path):
    ds = d.load("acil/maze2d-expert-v0")
    experts = tmp_path / "experts.hdf5"
    d.save_hdf5(ds.trajectories[:3], experts, ds.metadata)
    cfg = CompareConfig(tasks=["M+B"], methods=["opolo"], data=["original"], seeds=[0],
                        out=str(tmp_path), total_timesteps=500, eval_every=250,
                        eval_episodes=1, final_episodes=1, log_formats=["csv"],
                        experts={"M+B": str(experts)}, method_kwargs={"opolo": TINY})
    status = execute_run(RunSpec("M+B", "opolo", "original", 0), cfg)
    assert status["status"] == "done", status
    run = tmp_path / "runs/M-B/opolo/original/seed0"
    assert json.loads((run / "result.json").read_text())["env_steps"] == 500
    evals = np.genfromtxt(run / "evals.csv", delimiter=",", names=True)
    assert list(np.atleast_1d(evals["step"])) == [250, 500]
    header = (run / "progress.csv").read_text().splitlines()[0]
    for key in ("reward_model/disc_acc", "reward_model/idm_error", "train/dice_q",
                "train/idm_reg"):
        assert key in header, key
    model = TD3.load(run / "best_model.zip", device="cpu")
    action, _ = model.predict(ds.trajectories[0].obs[0], deterministic=True)
    assert action.shape == (2,)


def test_errors(demos):
    with pytest.raises(SettingsError, match="OPOLO: idm_coef must be a finite number >= 0"):
        make(demos, idm_coef=-1.0)
    with pytest.raises(SettingsError, match="disc_update_every must be an integer >= 1"):
        make(demos, disc_update_every=0)


def test_save_load_round_trip(demos, tmp_path):
    opolo = make(demos, **TINY)
    opolo.learn(300)  # 100 TD3 updates after 200 random steps
    assert opolo.algo.expert_sampler is not None  # the IDM term is live
    path = tmp_path / "model.zip"
    opolo.checkpoint.save(path)
    loaded = OPOLO.load_policy(path, device="cpu")
    assert type(loaded).__name__ == "TD3"
    obs = np.concatenate([t.obs[::10] for t in demos[:3]]).astype(np.float32)
    before, _ = opolo.checkpoint.predict(obs, deterministic=True)
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(after, before, atol=1e-6)
    # the demo-statistics observation normaliser travels inside the saved policy
    mean = loaded.policy.actor.features_extractor.mean.numpy()
    np.testing.assert_allclose(mean, opolo.demos.obs.mean(axis=0), rtol=1e-4, atol=1e-4)
    opolo.close()
