"""baselines.flows / baselines.cfil: the MAF is autoregressive and fits a density, the coupled
flows' DV loss falls, the replay buffer relabels with applied actions, the runner runs CFIL-s
and CFIL-sa and their checkpoints load with SAC.load."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

import acgym.datasets as d
from acil.compare import CompareConfig, RunSpec, execute_run
from baselines.cfil import CFIL
from baselines.flows import MADE, MAF
from baselines.settings import SettingsError

torch.set_num_threads(1)

TINY = dict(gen_kwargs={"learning_starts": 200, "batch_size": 32},
            policy_kwargs={"net_arch": [32, 32]}, flow_hidden=(32, 32), flow_update_every=200)


@pytest.fixture(scope="module")
def demos():
    return d.load("acil/maze2d-expert-v0").trajectories[:10]


def make(demos, **kwargs):
    defaults = dict(log_formats=["csv"], seed=0, gen_kwargs={"learning_starts": 10_000},
                    flow_update_every=10**6)
    defaults.update(kwargs)
    return CFIL("M+B", demos, **defaults)


def test_made_is_autoregressive():
    torch.manual_seed(0)
    order = torch.tensor([2, 0, 3, 1])
    made = MADE(4, (16, 16), order=order)
    jac = torch.autograd.functional.jacobian(lambda z: made(z)[0], torch.randn(1, 4)).squeeze()
    for i in range(4):
        for j in range(4):
            if i != j and order[j] >= order[i]:
                assert jac[i, j] == 0.0, (i, j)
    assert jac[0, 1] != 0.0 and jac[2, 0] != 0.0  # earlier inputs do enter
    with pytest.raises(ValueError, match="permutation"):
        MADE(3, (8,), order=torch.tensor([0, 0, 1]))


def test_maf_fits_a_gaussian():
    torch.manual_seed(0)
    flow = MAF(2, n_blocks=2, hidden=(64, 64))
    chol = torch.linalg.cholesky(torch.tensor([[1.0, 0.8], [0.8, 1.0]]))
    target = torch.distributions.MultivariateNormal(torch.ones(2), 4 * chol @ chol.T)
    opt = torch.optim.Adam(flow.parameters(), lr=3e-3)
    for _ in range(400):
        loss = -flow.log_prob(target.sample((256,))).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    x = target.sample((2000,))
    with torch.no_grad():
        assert float((flow.log_prob(x) - target.log_prob(x)).abs().mean()) < 0.2
    samples = flow.sample(2000)
    assert torch.allclose(samples.mean(0), torch.ones(2), atol=0.3)


def test_buffer_keeps_applied_actions_and_relabels(demos):
    cfil = make(demos)
    cfil.learn(300)  # random actions only (learning_starts not reached)
    assert cfil.env_steps == 300 and cfil.buffer.size() == 300
    batch = cfil.agent_batch(200)
    assert torch.all(batch["acts"].abs() <= 0.1 + 1e-6)  # projected onto |a_i| <= 0.1
    assert float(batch["policy_acts"].abs().max()) > 0.5  # the generator's own actions
    samples = cfil.buffer.sample(64)
    assert torch.all(samples.rewards > 0) and torch.all(samples.rewards <= 12)  # c2 - x
    cfil.buffer.reward_fn = lambda b: b["acts"][:, 0] * 0 + 7.0
    assert torch.all(cfil.buffer.sample(8).rewards == 7.0)
    cfil.close()


@pytest.mark.parametrize("inputs", ["s", "sa"])
def test_dv_loss_falls(demos, inputs):
    cfil = make(demos, inputs=inputs, flow_hidden=(64, 64))
    cfil.learn(400)
    before = cfil.dv_loss()
    for _ in range(15):
        cfil.update_flows()  # 10 Adam steps each, CFIL's update
    after = cfil.dv_loss()
    assert after < before - 0.3, (before, after)
    expert, agent = cfil.expert_batch(500), cfil.agent_batch(500)
    assert cfil.reward(expert).mean() > cfil.reward(agent).mean() + 0.3
    width = {"s": 6, "sa": 8}[inputs]
    assert cfil.flow_inputs(expert).shape == (500, width)
    cfil.close()


@pytest.mark.parametrize("method", ["cfil_s", "cfil_sa"])
def test_runner_smoke_and_save_load(method, tmp_path):
    ds = d.load("acil/maze2d-expert-v0")
    experts = tmp_path / "experts.hdf5"
    d.save_hdf5(ds.trajectories[:3], experts, ds.metadata)
    cfg = CompareConfig(tasks=["M+B"], methods=[method], data=["original"], seeds=[0],
                        out=str(tmp_path), total_timesteps=500, eval_every=250,
                        eval_episodes=1, final_episodes=1, log_formats=["csv"],
                        experts={"M+B": str(experts)}, method_kwargs={method: TINY})
    status = execute_run(RunSpec("M+B", method, "original", 0), cfg)
    assert status["status"] == "done", status
    run = tmp_path / f"runs/M-B/{method}/original/seed0"
    result = json.loads((run / "result.json").read_text())
    assert result["env_steps"] == 500
    evals = np.genfromtxt(run / "evals.csv", delimiter=",", names=True)
    assert list(np.atleast_1d(evals["step"])) == [250, 500]
    header = (run / "progress.csv").read_text().splitlines()[0]
    assert "reward_model/dv_loss" in header and "train/critic_loss" in header
    model = SAC.load(run / "best_model.zip", device="cpu")
    action, _ = model.predict(ds.trajectories[0].obs[0], deterministic=True)
    assert action.shape == (2,)


def test_errors(demos):
    with pytest.raises(SettingsError, match="CFIL: inputs must be one of"):
        make(demos, inputs="sas")
    with pytest.raises(SettingsError, match="action_source"):
        make(demos, action_source="raw")
    with pytest.raises(SettingsError, match="replay_buffer_class"):
        make(demos, gen_kwargs={"replay_buffer_class": object})
    with pytest.raises(SettingsError, match="tanh_scale"):
        make(demos, tanh_scale=(0.0, 6.0))


def test_save_load_round_trip(demos, tmp_path):
    cfil = make(demos, **TINY)
    cfil.learn(300)  # 100 SAC updates after 200 random steps, one flow update
    assert len(cfil.flow_history) == 1
    path = tmp_path / "model.zip"
    cfil.checkpoint.save(path)
    loaded = CFIL.load_policy(path, device="cpu")
    assert type(loaded).__name__ == "SAC"
    obs = np.concatenate([t.obs[::10] for t in demos[:3]]).astype(np.float32)
    before, _ = cfil.checkpoint.predict(obs, deterministic=True)
    after, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_allclose(after, before, atol=1e-6)
    # the demo-statistics observation normaliser travels inside the saved policy
    mean = loaded.policy.actor.features_extractor.mean.numpy()
    np.testing.assert_allclose(mean, cfil.demos.obs.mean(axis=0), rtol=1e-4, atol=1e-4)
    cfil.close()
