"""The learners' shared shape, on envs that are not ACIL tasks, behind a user's constraint:
every registered learner learns a few hundred steps, saves, loads and resumes to the very same
parameters as an uninterrupted run, and acts feasibly; one policy-level test per family shows
the policy improving; the API snippet of docs/baselines.md runs as written."""

from __future__ import annotations

import inspect
import re
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from acgym.constraints import Box
from acgym.datasets import Trajectory
from acgym.wrappers import ActionConstraintWrapper
from baselines import LEARNERS
from baselines.evaluation import evaluate_policy

torch.set_num_threads(1)

BOUND = 0.5  # the user's constraint: |a| <= 0.5 (Pendulum's own box is |a| <= 2)


class FeasibleOnly(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The simulator side of the constraint wrapper: fails on any action it receives outside
    ``|a| <= BOUND``, and counts the steps it took (over every instance)."""

    steps = 0

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action):
        action = np.asarray(action)
        if np.abs(action).max() > BOUND + 1e-9:
            raise AssertionError(f"an infeasible action reached the simulator: {action}")
        FeasibleOnly.steps += 1
        return self.env.step(action)


def pendulum() -> gym.Env:
    """Pendulum-v1 behind the user's constraint (an instance with a spec, so rebuildable)."""
    return ActionConstraintWrapper(FeasibleOnly(gym.make("Pendulum-v1")), Box(1, BOUND))


def pendulum_expert(obs: np.ndarray) -> np.ndarray:
    """A PD controller to the upright position, torque up to 2 (infeasible beyond 0.5)."""
    cos, sin, speed = obs
    return np.clip([-10.0 * np.arctan2(sin, cos) - 2.0 * speed], -2.0, 2.0).astype(np.float32)


def record(env: gym.Env, policy, n: int, steps: int, seed: int = 0) -> list[Trajectory]:
    out = []
    for k in range(n):
        obs, _ = env.reset(seed=seed + k)
        observations, actions = [obs], []
        for _ in range(steps):
            actions.append(policy(obs))
            obs, *_ = env.step(actions[-1])
            observations.append(obs)
        out.append(Trajectory(obs=np.array(observations), acts=np.array(actions)))
    env.close()
    return out


@pytest.fixture(scope="module")
def pendulum_demos():
    return record(gym.make("Pendulum-v1"), pendulum_expert, n=3, steps=100)


SMALL_PPO = {"n_steps": 64, "batch_size": 32, "n_epochs": 1}
SMALL_OFF_POLICY = {"gen_kwargs": {"learning_starts": 64, "batch_size": 16},
                    "policy_kwargs": {"net_arch": [16, 16]}}
ADVERSARIAL = {"gen_kwargs": SMALL_PPO, "policy_kwargs": {"net_arch": [16, 16]},
               "disc_hidden": (16, 16), "demo_batch_size": 32}
#: Tiny settings per learner, and the timesteps of the run (its half is a unit boundary:
#: PPO rollouts of 64, BCO iterations 64 + k * 32, SAIL 64 random steps + rollouts of 64).
TINY = {
    "bc": ({"batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}}, 40),
    "bco": ({"pre_demo_steps": 64, "alpha": 0.5, "idm_hidden": (16, 16), "idm_batches": 10,
             "bc_epochs": 1, "bc_kwargs": {"batch_size": 32,
                                           "policy_kwargs": {"net_arch": [16, 16]}}}, 256),
    "gail": (ADVERSARIAL, 256),
    "gaifo": (ADVERSARIAL, 256),
    "airl": (ADVERSARIAL, 256),
    "sail": ({"gen_kwargs": SMALL_PPO, "policy_kwargs": {"net_arch": [16, 16]},
              "vae_hidden": 16, "vae_latent": 8, "vae_steps": 5, "idm_hidden": (16, 16),
              "idm_warmup_steps": 5, "idm_steps": 5, "pretrain_policy_steps": 5,
              "critic_hidden": (16, 16), "critic_steps": 2, "random_steps": 64,
              "freeze_policy_steps": 64, "batch_size": 32}, 256),
    "opolo": ({**SMALL_OFF_POLICY, "disc_hidden": (16, 16), "idm_hidden": (16, 16),
               "idm_warmup_steps": 10, "disc_update_every": 64, "disc_update_steps": 2,
               "idm_update_every": 64, "idm_update_steps": 5}, 256),
    "cfil_s": ({**SMALL_OFF_POLICY, "flow_hidden": (16, 16), "flow_update_every": 64,
                "flow_update_steps": 2, "flow_batch_size": 32}, 256),
    "cfil_sa": ({**SMALL_OFF_POLICY, "flow_hidden": (16, 16), "flow_update_every": 64,
                 "flow_update_steps": 2, "flow_batch_size": 32}, 256),
    "difo": ({**SMALL_OFF_POLICY, "hidden": (16, 16), "disc_update_every": 32,
              "disc_update_steps": 1, "disc_batch_size": 16}, 256),
}

#: The learned models besides the policy, compared too after a resume.
MODELS = ("reward_net", "idm", "disc", "flows", "ddpm", "vae", "critic")


def learned_state(learner) -> np.ndarray:
    """Every parameter of the policy and the learner's other models, as one vector."""
    parts = [learner.policy.parameters_to_vector()]
    for name in MODELS:
        model = getattr(learner, name, None)
        if isinstance(model, torch.nn.Module):
            parts += [p.detach().cpu().numpy().ravel() for p in model.parameters()]
    return np.concatenate(parts)


def test_every_registered_learner_is_covered():
    assert set(TINY) == set(LEARNERS)


@pytest.mark.parametrize("name", list(LEARNERS))
def test_learn_save_load_resume_predict(name, pendulum_demos, tmp_path):
    entry = LEARNERS[name]
    settings, n = TINY[name]
    settings = {**entry.defaults, **settings}
    steps_before = FeasibleOnly.steps
    straight = entry.cls(pendulum(), pendulum_demos, seed=3, **settings).learn(n)
    first = entry.cls(pendulum(), pendulum_demos, seed=3, **settings)
    assert first.learn(n // 2) is first and first.num_timesteps == n // 2
    first.save(tmp_path / name)
    first.close()
    resumed = entry.cls.load(tmp_path / f"{name}.zip")  # the env rebuilt from its spec
    resumed.learn(n - n // 2)
    assert resumed.num_timesteps == straight.num_timesteps == n
    assert resumed.env_steps == straight.env_steps == (0 if name == "bc" else n)
    # bit for bit: nets, optimisers, buffers, generators and the env's episode all resumed
    np.testing.assert_array_equal(learned_state(resumed), learned_state(straight))
    if entry.online:  # every training action went through the constraint to the simulator
        assert FeasibleOnly.steps - steps_before >= 2 * n
    env = pendulum()
    obs, _ = env.reset(seed=11)
    for _ in range(10):
        action, state = resumed.predict(obs, deterministic=True)
        assert action.shape == (1,) and state is None
        obs, _, _, _, info = env.step(action)
        assert abs(float(info["acgym"]["applied_action"][0])) <= BOUND + 1e-9
    batch, _ = resumed.predict(np.stack([obs, obs]))
    assert batch.shape == (2, 1)
    policy = entry.cls.load_policy(tmp_path / f"{name}.zip")  # the policy of a saved learner
    np.testing.assert_allclose(policy.predict(obs, deterministic=True)[0],
                               first.predict(obs, deterministic=True)[0], atol=1e-6)
    for learner in (straight, resumed, env):
        learner.close()


@pytest.mark.parametrize("name", ["gail", "opolo"])
def test_load_into_a_given_env_replays_its_record(name, pendulum_demos, tmp_path):
    """load(path, env=instance) replays the saved resets and actions through the given env,
    so the run still ends where an uninterrupted one does."""
    entry = LEARNERS[name]
    settings, n = TINY[name]
    straight = entry.cls(pendulum(), pendulum_demos, seed=5, **settings).learn(n)
    first = entry.cls(pendulum(), pendulum_demos, seed=5, **settings).learn(n // 2)
    first.save(tmp_path / "learner.zip")
    resumed = entry.cls.load(tmp_path / "learner.zip", env=pendulum()).learn(n - n // 2)
    np.testing.assert_array_equal(learned_state(resumed), learned_state(straight))


def test_env_forms_and_their_errors(pendulum_demos):
    from acgym.errors import ACILError
    from baselines import GAIL
    from baselines.settings import SettingsError

    by_id = GAIL("Pendulum-v1", pendulum_demos, constraint=Box(1, BOUND), **ADVERSARIAL)
    assert by_id.get_env().get_attr("constraint")[0].act_dim == 1
    by_id.learn(64)
    assert np.all(np.abs(by_id.venv_wrapped.everything()["acts"]) <= BOUND + 1e-6)
    with pytest.raises(SettingsError, match="already holds an ActionConstraintWrapper"):
        GAIL(pendulum(), pendulum_demos, constraint=Box(1, BOUND))
    with pytest.raises(SettingsError, match="has its own constraint"):
        GAIL("M+B", "acil/maze2d-expert-v0", constraint=Box(2, 0.05))
    with pytest.raises(SettingsError, match="n_envs=2 needs an env id"):
        GAIL(pendulum(), pendulum_demos, n_envs=2, **ADVERSARIAL)
    with pytest.raises(SettingsError, match="constraint must be an acgym Constraint"):
        GAIL("Pendulum-v1", pendulum_demos, constraint=0.5)
    from gymnasium.envs.classic_control import PendulumEnv

    bare = ActionConstraintWrapper(PendulumEnv(), Box(1, BOUND))  # not made by gym.make
    learner = GAIL(bare, pendulum_demos, **ADVERSARIAL)
    with pytest.raises(ACILError, match="has no spec"):
        learner.make_eval_env()


# --------------------------------------------------------------------------- policy level
class Reach1D(gym.Env):
    """A cheap task: ``x' = clip(x + 0.2 a, -1, 1)`` from ``x_0 ~ U(-1, 1)``, reward
    ``-|x'|``, 20 steps. The expert ``a = clip(-3 x, -0.5, 0.5)`` respects ``|a| <= 0.5``."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.x = 0.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1.0, 1.0))
        return np.array([self.x], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + 0.2 * float(np.asarray(action).reshape(-1)[0]), -1, 1))
        return np.array([self.x], np.float32), -abs(self.x), False, False, {}


REACH = "ACILTest/Reach1D-v0"
if REACH not in gym.registry:
    gym.register(REACH, entry_point=Reach1D, max_episode_steps=20)


def reach_expert(obs: np.ndarray) -> np.ndarray:
    return np.clip(-3.0 * obs, -BOUND, BOUND).astype(np.float32)


@pytest.fixture(scope="module")
def reach_demos():
    return record(gym.make(REACH), reach_expert, n=10, steps=20)


def mean_return(policy) -> float:
    env = ActionConstraintWrapper(gym.make(REACH), Box(1, BOUND))
    return float(evaluate_policy(policy, env, n_episodes=20, seed=1000).returns.mean())


class Still:
    def predict(self, obs, deterministic=True):
        return np.zeros(1, np.float32), None


class ReachExpert:
    def predict(self, obs, deterministic=True):
        return reach_expert(obs), None


NET = {"net_arch": [32, 32]}
FAMILIES = {  # one learner per family, its settings and timesteps
    "bc": ({"batch_size": 64, "policy_kwargs": NET}, 300),
    "gail": ({"gen_kwargs": {"n_steps": 256, "batch_size": 64, "n_epochs": 5,
                             "learning_rate": 1e-3},
              "disc_hidden": (32, 32), "demo_batch_size": 64, "policy_kwargs": NET}, 2048),
    "bco": ({"pre_demo_steps": 400, "alpha": 0.5, "idm_hidden": (32, 32), "idm_batches": 200,
             "bc_epochs": 20, "bc_kwargs": {"batch_size": 64, "policy_kwargs": NET}}, 400),
    "opolo": ({"gen_kwargs": {"learning_starts": 100, "batch_size": 32}, "policy_kwargs": NET,
               "disc_hidden": (32, 32), "idm_hidden": (32, 32), "idm_warmup_steps": 100,
               "disc_update_every": 100, "idm_update_every": 100}, 600),
}


@pytest.mark.parametrize("name", list(FAMILIES))
def test_the_policy_improves(name, reach_demos):
    """BC, adversarial (GAIL), BCO and off-policy LfO (OPOLO) each end far above standing
    still and near the expert, in the constrained env, by return."""
    settings, n = FAMILIES[name]
    still, expert = mean_return(Still()), mean_return(ReachExpert())
    assert expert > still + 7.0  # about -1.6 against -10.5
    learner = LEARNERS[name].cls(REACH, reach_demos, seed=0, constraint=Box(1, BOUND),
                                 **settings)
    if name != "bco":  # BCO has no policy before its first iteration
        assert mean_return(learner) < expert - 5.0
    learner.learn(n)
    assert mean_return(learner) > expert - 1.0, (still, expert)
    learner.close()


# --------------------------------------------------------------------------- the docs' snippet
def test_docs_snippet(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    import gymnasium as gym
    import numpy as np

    from acgym.constraints import Box
    from acgym.datasets import Trajectory
    from acgym.wrappers import ActionConstraintWrapper
    from baselines import BC, GAIL
    from baselines.callbacks import EvalCallback

    def expert(obs):  # a PD controller on the unconstrained pendulum: torques up to 2
        cos, sin, speed = obs
        return np.clip([-10.0 * np.arctan2(sin, cos) - 2.0 * speed], -2, 2).astype(np.float32)

    demos, plain = [], gym.make("Pendulum-v1")
    for seed in range(4):
        obs, _ = plain.reset(seed=seed)
        observations, actions = [obs], []
        for _ in range(200):
            actions.append(expert(obs))
            obs, *_ = plain.step(actions[-1])
            observations.append(obs)
        demos.append(Trajectory(obs=np.array(observations), acts=np.array(actions)))

    env = ActionConstraintWrapper(gym.make("Pendulum-v1"), Box(1, 0.5))  # |a| <= 0.5, projected
    gail = GAIL(env, demos, seed=0, gen_kwargs={"n_steps": 256})
    callback = EvalCallback(n_eval_episodes=2, eval_freq=512, best_model_save_path="runs/gail")
    gail.learn(1024, callback=callback)      # env steps; evaluates at 512 and 1024, keeps the best
    print(callback.tracker.best_step, callback.tracker.best["return_mean"])
    action, _ = gail.predict(demos[0].obs[0], deterministic=True)

    gail.save("runs/gail/learner.zip")       # the whole learner ...
    gail = GAIL.load("runs/gail/learner.zip")
    gail.learn(512)                          # ... continues exactly where it stopped
    best = GAIL.load_policy("runs/gail/best_model.zip")  # what predict needs: an SB3 PPO
    action, _ = best.predict(demos[0].obs[0], deterministic=True)

    bc = BC(env, demos, seed=0).learn(500)   # BC: 500 gradient steps
    action, _ = bc.predict(demos[0].obs[0])


def test_docs_show_the_snippet():
    """docs/baselines.md's first Python block is the body of :func:`test_docs_snippet`."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "baselines.md").read_text()
    block = re.search(r"```python\n(.*?)```", doc, re.S).group(1)
    body = inspect.getsource(test_docs_snippet).split("\n", 2)[2]
    body = textwrap.dedent(body)

    def lines(text):
        return [line.rstrip() for line in text.strip().splitlines() if line.strip()]

    assert lines(block) == lines(body)


def build(name: str, env, demos, **settings):
    """Learner ``name`` with its registry defaults and its tiny settings, unlearnt."""
    entry = LEARNERS[name]
    return entry.cls(env, demos, **{**entry.defaults, **TINY[name][0], **settings})


@pytest.mark.parametrize("name", ["gail", "airl", "cfil_sa"])
def test_projected_expert_actions_are_the_constraint_s_projection(name, pendulum_demos):
    """``expert_actions="projected"``: the action-reading discriminators see each demo action
    projected onto the env's constraint at its state (here ``|a| <= 0.5``); ``"raw"`` keeps
    the PD expert's torques up to 2."""
    raw = build(name, pendulum(), pendulum_demos)
    projected = build(name, pendulum(), pendulum_demos, expert_actions="projected")
    assert np.abs(raw.demos.acts).max() > BOUND
    np.testing.assert_array_equal(projected.demos.acts, np.clip(raw.demos.acts, -BOUND, BOUND))
    np.testing.assert_array_equal(projected.demos.obs, raw.demos.obs)


def test_expert_actions_setting_errors(pendulum_demos):
    from baselines.settings import SettingsError

    with pytest.raises(SettingsError, match="expert_actions must be one of"):
        build("gail", pendulum(), pendulum_demos, expert_actions="clipped")
    for name in ("gaifo", "cfil_s"):
        with pytest.raises(SettingsError, match="reads no expert actions"):
            build(name, pendulum(), pendulum_demos, expert_actions="projected")
    with pytest.raises(SettingsError, match="needs an env that enforces a constraint"):
        build("gail", gym.make("Pendulum-v1"), pendulum_demos, expert_actions="projected")
