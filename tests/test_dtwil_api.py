"""surrogate.DTWIL: the Python API on an ACIL task and on a user's own env and constraint;
in-memory and checkpointed runs, resume, callbacks, export, and config validation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import acgym.datasets as datasets
from acgym.constraints import Orthoplex
from acgym.datasets import Trajectory
from acgym.wrappers import ActionConstraintWrapper
from surrogate import DTWIL, DTWILConfig
from surrogate.config import ConfigError, register_env_preset

TINY_PLANNER = {"horizon": 4, "population": 12, "elites": 3, "cem_iterations": 1}
TINY_MODEL = {"ensemble_size": 2, "hidden": 16, "n_layers": 1, "epochs": 2}


def _car_demos(n: int = 2) -> list[Trajectory]:
    """Full throttle in the direction of motion on MountainCarContinuous, with reset seeds."""
    env = gym.make("MountainCarContinuous-v0")
    demos = []
    for seed in range(n):
        obs, _ = env.reset(seed=seed)
        o, a, r = [obs], [], []
        for _ in range(60):
            act = np.array([1.0 if obs[1] >= 0 else -1.0], dtype=np.float32)
            obs, rew, term, trunc, _ = env.step(act)
            o.append(obs), a.append(act), r.append(rew)
        demos.append(Trajectory(obs=np.asarray(o), acts=np.asarray(a), rews=np.asarray(r),
                                terminal=False, seed=seed))
    return demos


def _car_env(power: float = 0.01) -> gym.Env:
    return ActionConstraintWrapper(gym.make("MountainCarContinuous-v0"),
                                   Orthoplex(1, obs_indices=(1,), bound=power))


def _tiny(env, budget: int) -> DTWILConfig:
    return DTWILConfig.preset("quick", env, budget=budget, planner=TINY_PLANNER, model=TINY_MODEL)


def test_dtwil_on_a_user_env_in_memory_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env, demos = _car_env(), _car_demos()
    seen = []
    dtwil = DTWIL(env, demos, config=_tiny(env, 100), seed=0)
    result = dtwil.run(callback=lambda record, traj: seen.append((record["expert"], len(traj))))
    assert result.state.env_steps == 100 and not list(tmp_path.iterdir())
    assert seen[0][0] == 0 and sum(n for _, n in seen) == 100
    c = env.get_wrapper_attr("constraint")
    for t in result.surrogates.values():
        assert c.is_feasible(t.obs[:-1], t.acts, atol=1e-8).all()
    ds = result.to_dataset()
    assert len(ds) == len(result.surrogates) and ds.metadata.kind == "surrogate"
    path = result.save(tmp_path / "sur.hdf5")
    loaded = datasets.load(path)
    np.testing.assert_allclose(loaded.trajectories[0].acts, ds.trajectories[0].acts)
    # run() again continues in memory, to a larger budget
    more = dtwil.run(total_timesteps=150)
    assert more.state.env_steps == 150 and more.state.iteration > result.state.iteration


def test_a_checkpointed_run_resumes_to_the_same_result(tmp_path):
    env, demos = _car_env(), _car_demos()
    straight = DTWIL(env, demos, config=_tiny(env, 150), seed=1).run()
    a = DTWIL(_car_env(), demos, config=_tiny(env, 150), seed=1, checkpoint_dir=tmp_path / "c")
    a.run(max_iterations=1)
    resumed = DTWIL(_car_env(), demos, config=_tiny(env, 150), seed=1,
                    checkpoint_dir=tmp_path / "c").run()
    assert resumed.state.env_steps == straight.state.env_steps
    for k, t in straight.surrogates.items():
        np.testing.assert_array_equal(resumed.surrogates[k].acts, t.acts)
    other = DTWIL(_car_env(), demos, config=_tiny(env, 150).__class__.preset(
        "quick", env, budget=150, planner={**TINY_PLANNER, "horizon": 5}, model=TINY_MODEL),
        seed=1, checkpoint_dir=tmp_path / "c")
    with pytest.raises(Exception, match="planner.horizon: checkpoint 4, now 5"):
        other.run()


def test_dtwil_on_an_acil_task_id_and_its_preset():
    demos = datasets.load("acil/maze2d-expert-v0").trajectories[:1]
    config = DTWILConfig.preset("quick", "M+B", budget=40, planner=TINY_PLANNER,
                                model=TINY_MODEL)
    assert config.task == "ACIL/Maze2d-MB-v0" and config.planner.noise_beta == 2.0
    dtwil = DTWIL("ACIL/Maze2d-MB-v0", demos, config=config)
    assert dtwil.run().state.env_steps == 40
    dtwil.close()


def test_env_presets_generic_and_registered():
    env = _car_env()
    assert DTWILConfig.preset("quick", env).planner.noise_beta == 0.0  # generic: no additions
    register_env_preset("MountainCarContinuous-v0", {"noise_beta": 2.0})
    try:
        assert DTWILConfig.preset("quick", env).planner.noise_beta == 2.0
    finally:
        from surrogate.config import ENV_PRESETS

        ENV_PRESETS.pop("MountainCarContinuous-v0")
    with pytest.raises(ConfigError, match="unknown planner setting"):
        register_env_preset("X-v0", {"horizn": 3})


@pytest.mark.parametrize("overrides, message", [
    ({"budget": 0}, "budget must be an integer >= 1"),
    ({"planner": {"elites": 500}}, r"planner.elites \(500\) must be <= planner.population"),
    ({"planner": {"horizon": 0}}, "planner.horizon must be an integer >= 1"),
    ({"planner": {"alpha": 1.5}}, "planner.alpha must be a number >= 0 and <= 1"),
    ({"planner": {"objective": "l1"}}, "planner.objective must be one of dtw, l2"),
    ({"model": {"lr": 0.0}}, "model.lr must be a number > 0"),
    ({"model": {"hidden": 2.5}}, "model.hidden must be an integer >= 1"),
    ({"model": {"max_fit_batches": 0}}, "model.max_fit_batches must be an integer >= 1"),
    ({"planner": {"horizn": 3}}, "unknown planner setting"),
    ({"device": "tpu"}, "device must be"),
    ({"planner": {"population": 101}}, r"planner.population \(101\) must be a multiple of "
                                        r"model.ensemble_size \(5\)"),
])
def test_bad_settings_name_the_field_before_any_work(overrides, message):
    with pytest.raises(ConfigError, match=message):
        DTWILConfig.preset("quick", None, **overrides)


def test_bad_envs_and_demos_are_refused():
    demos = _car_demos(1)
    with pytest.raises(ConfigError, match="ActionConstraintWrapper"):
        DTWIL(gym.make("MountainCarContinuous-v0"), demos)
    with pytest.raises(ConfigError, match="not an ACIL task"):
        DTWIL("MountainCarContinuous-v0", demos)
    with pytest.raises(ConfigError, match="demonstration 0 has observations"):
        DTWIL("ACIL/Hopper-HB-v0", demos)
    with pytest.raises(Exception, match="at least one expert trajectory"):
        DTWIL(_car_env(), [])


def test_the_readme_python_api_runs_as_written(tmp_path, monkeypatch, capsys):
    """The README's "Python API" block, executed as it stands."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text.split("## Python API", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    exec(compile(block, "README.md", "exec"), {})
    score = float(capsys.readouterr().out.strip().splitlines()[-1])
    assert 0.0 <= score <= 1.0
