"""baselines.bco: the IDM learns from the learner's own projected interaction; the loop holds."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3.common.policies import ActorCriticPolicy

import acgym.datasets as d
from acgym.errors import ACILError
from baselines.bco import BCO
from baselines.callbacks import EvalCallback
from baselines.settings import SettingsError, UnknownSettingError

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def demos():
    return d.load("acil/maze2d-expert-v0").trajectories[:10]


def make(demos, **kwargs):
    defaults = dict(pre_demo_steps=400, alpha=0.5, idm_batches=150, bc_epochs=1,
                    log_formats=["csv"], seed=0)
    defaults.update(kwargs)
    return BCO("M+B", demos, **defaults)


def test_collect_records_applied_actions(demos):
    bco = make(demos)
    assert bco.collect(300) == 300 and bco.env_steps == 300
    data = bco.agent_data()
    assert data["obs"].shape == (300, 6) and data["acts"].shape == (300, 2)
    # uniform random actions in [-1, 1]^2, projected onto |a_i| <= 0.1 before execution
    assert np.all(np.abs(data["acts"]) <= 0.1 + 1e-6)
    assert np.mean(np.isclose(np.abs(data["acts"]), 0.1)) > 0.5
    np.testing.assert_array_equal(data["obs"][1:], data["next_obs"][:-1])
    # a cap on the env steps in all cuts collection
    assert bco.collect(10_000, cap=800) == 500 and bco.env_steps == 800
    assert bco.collect(5, cap=800) == 0


def test_idm_error_falls(demos):
    bco = make(demos)
    bco.collect(400)
    stats = bco.fit_idm(n_batches=300)
    assert stats["idm_val_error"] < 0.2 * stats["idm_val_error_before"], stats
    # inferred expert actions lie inside the action box
    labelled = bco.infer_expert_actions()
    assert labelled.acts.shape == (sum(len(t) for t in demos), 2)
    assert np.all(np.abs(labelled.acts) <= 1.0)
    bco.close()


def test_learn_loop_and_checkpoints(demos, tmp_path):
    bco = make(demos, log_dir=tmp_path / "bco")
    with pytest.raises(ACILError, match="no policy yet"):
        bco.predict(demos[0].obs[0])
    callback = EvalCallback(n_eval_episodes=1, eval_freq=1, log_path=tmp_path / "bco",
                            best_model_save_path=tmp_path / "bco")  # once per iteration
    bco.learn(800, callback=callback)
    assert bco.env_steps == 800 and bco.iterations == 3  # 400 pre-demo + 2 x 200
    assert len(callback.tracker.history) == 3
    for name in ("progress.csv", "evals.csv", "best_model.zip"):
        assert (tmp_path / "bco" / name).exists(), name
    policy = ActorCriticPolicy.load(str(tmp_path / "bco" / "best_model.zip"), device="cpu")
    action, _ = policy.predict(demos[0].obs[0], deterministic=True)
    assert action.shape == (2,)
    bco.close()


def test_errors(demos):
    with pytest.raises(SettingsError, match="BCO: alpha must be a finite number > 0"):
        make(demos, alpha=0.0)
    with pytest.raises(SettingsError, match="pre_demo_steps must be an integer >= 1"):
        make(demos, pre_demo_steps=0)
    with pytest.raises(UnknownSettingError, match=r"BCO bc_kwargs: unknown setting\(s\) "
                       r"\['batch'\]"):
        make(demos, bc_kwargs={"batch": 32})
