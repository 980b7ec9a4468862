"""baselines.diffusion / baselines.difo: the schedule, the shared-noise losses, the diffusion
and BCE losses fall, the reward favours expert transitions, the runner runs DIFO and its
checkpoint loads with SAC.load."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

import acgym.datasets as d
from acil.compare import CompareConfig, RunSpec, execute_run
from baselines.diffusion import ConditionalDDPM, cosine_alphas_cumprod
from baselines.difo import DIFO
from baselines.settings import SettingsError

torch.set_num_threads(1)

TINY = dict(gen_kwargs={"learning_starts": 200, "batch_size": 32},
            policy_kwargs={"net_arch": [32, 32]}, hidden=(32, 32), disc_update_every=50,
            disc_update_steps=2, disc_batch_size=32)


@pytest.fixture(scope="module")
def demos():
    return d.load("acil/maze2d-expert-v0").trajectories[:10]


def make(demos, **kwargs):
    defaults = dict(log_formats=["csv"], seed=0, gen_kwargs={"learning_starts": 10_000},
                    disc_update_every=10**6, hidden=(128, 128, 128))
    defaults.update(kwargs)
    return DIFO("M+B", demos, **defaults)


def test_cosine_schedule_and_shared_noise():
    ab = cosine_alphas_cumprod(1000)
    assert ab.shape == (1000,) and torch.all(ab[1:] < ab[:-1])
    assert ab[0] > 0.999 and ab[-1] < 1e-3
    torch.manual_seed(0)
    ddpm = ConditionalDDPM(3, 2, hidden=(16, 16), n_steps=100)
    x, c = torch.randn(5, 3), torch.randn(5, 2)
    g1, g2 = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
    both = ddpm.losses(x, c, labels=(0, 1), generator=g1)
    assert both.shape == (2, 5)
    # the same (t, eps) for every label: label 0 alone reproduces row 0
    torch.testing.assert_close(ddpm.losses(x, c, labels=(0,), generator=g2)[0], both[0])
    with pytest.raises(ValueError, match="n_steps must be >= 1"):
        cosine_alphas_cumprod(0)


def test_diffusion_and_bce_losses_fall(demos):
    difo = make(demos)
    difo.learn(500)  # random actions only
    before = difo.disc_stats(1000)
    for _ in range(10):
        difo.train_disc(10)
    after = difo.disc_stats(1000)
    assert after["diffusion_loss"] < before["diffusion_loss"] - 0.1, (before, after)
    assert after["disc_bce"] < before["disc_bce"] - 0.1, (before, after)
    assert after["disc_acc"] > 0.75
    r_e = difo.reward(difo.expert_batch(500)).mean()
    r_a = difo.reward(difo.agent_batch(500)).mean()
    assert r_e > r_a and torch.all(difo.reward(difo.agent_batch(50)) >= 0)
    difo.close()


def test_runner_smoke_and_save_load(tmp_path):
    ds = d.load("acil/maze2d-expert-v0")
    experts = tmp_path / "experts.hdf5"
    d.save_hdf5(ds.trajectories[:3], experts, ds.metadata)
    cfg = CompareConfig(tasks=["M+B"], methods=["difo"], data=["original"], seeds=[0],
                        out=str(tmp_path), total_timesteps=400, eval_every=200,
                        eval_episodes=1, final_episodes=1, log_formats=["csv"],
                        experts={"M+B": str(experts)}, method_kwargs={"difo": TINY})
    status = execute_run(RunSpec("M+B", "difo", "original", 0), cfg)
    assert status["status"] == "done", status
    run = tmp_path / "runs/M-B/difo/original/seed0"
    assert json.loads((run / "result.json").read_text())["env_steps"] == 400
    evals = np.genfromtxt(run / "evals.csv", delimiter=",", names=True)
    assert list(np.atleast_1d(evals["step"])) == [200, 400]
    header = (run / "progress.csv").read_text().splitlines()[0]
    assert "reward_model/diffusion_loss" in header and "train/critic_loss" in header
    model = SAC.load(run / "best_model.zip", device="cpu")
    action, _ = model.predict(ds.trajectories[0].obs[0], deterministic=True)
    assert action.shape == (2,)


def test_errors(demos):
    with pytest.raises(SettingsError, match="reward_t_range"):
        make(demos, reward_t_range=(500, 2000))
    with pytest.raises(SettingsError, match="DIFO: disc_update_steps must be an integer >= 1"):
        make(demos, disc_update_steps=0)


def test_save_load_round_trip(demos, tmp_path):
    difo = make(demos, **TINY)
    difo.learn(300)  # SAC updates after 200 random steps, discriminator every 50 steps
    assert len(difo.disc_history) == 6
    assert torch.all(difo.agent_batch(200)["acts"].abs() <= 0.1 + 1e-6)  # projected actions
    path = tmp_path / "model.zip"
    difo.checkpoint.save(path)
    loaded = DIFO.load_policy(path, device="cpu")
    assert type(loaded).__name__ == "SAC"
    obs = np.concatenate([t.obs[::10] for t in demos[:3]]).astype(np.float32)
    before, _ = difo.checkpoint.predict(obs, deterministic=True)
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(after, before, atol=1e-6)
    # the demo-statistics observation normaliser travels inside the saved policy
    mean = loaded.policy.actor.features_extractor.mean.numpy()
    np.testing.assert_allclose(mean, difo.demos.obs.mean(axis=0), rtol=1e-4, atol=1e-4)
    difo.close()
