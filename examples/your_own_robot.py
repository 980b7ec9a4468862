"""Your own robot: ACIL on an env it has never seen, with a constraint of your own.

A car on a hill (Gymnasium's ``MountainCarContinuous-v0``) whose motor is weaker than the
expert's: its *power* is limited, ``|v * a| <= power`` with ``v`` the car's velocity (the second
observation entry), so it can push hard when slow and only gently when fast. The expert is a
strong, unconstrained controller. This script

1. writes the constraint as a state-dependent polyhedron ``G(s) a <= h(s)`` (``Polyhedral``,
   batched over many states at once, exactly projected) and wraps the env with it;
2. records expert demonstrations on the unconstrained env (each with its reset seed, so DTWIL
   can start every alignment episode where the demo started);
3. runs DTWIL (:class:`surrogate.DTWIL`) to turn the demos into feasible surrogate demos;
4. trains BC on the original demos (projected when it acts) and on the surrogates, and GAIL on
   the surrogates, with the same Python API as every other learner;
5. evaluates them behind the constraint (success, return, ``d_DTW`` to the expert) and saves a
   GIF of the expert's and DTWIL+BC's cars.

    python examples/your_own_robot.py                 # about ten minutes on one CPU core
    python examples/your_own_robot.py --tiny          # seconds: what CI runs

Every action any learner executes goes through the constraint wrapper, which projects it onto
the feasible set first; the surrogate datasets' actions are feasible by construction (checked
when they are written).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from acgym.constraints import Polyhedral
from acgym.datasets import Trajectory
from acgym.wrappers import ActionConstraintWrapper
from baselines import BC, GAIL
from baselines.evaluation import evaluate_policy
from surrogate import DTWIL, DTWILConfig

ENV_ID = "MountainCarContinuous-v0"


@dataclass
class Args:
    power: float = 0.01
    """The motor's power limit: ``|v * a| <= power`` (the expert uses ``|a| = 1`` always)."""
    n_demos: int = 5
    """Expert demonstrations (reset seeds 0 .. n_demos - 1)."""
    dtwil_steps: int = 1000
    """DTWIL's env-step budget (real steps, over all alignment episodes)."""
    bc_steps: int = 2000
    """BC's gradient steps."""
    gail_steps: int = 4096
    """GAIL's env steps."""
    eval_episodes: int = 10
    """Evaluation episodes (reset seeds 10_000 + k, none of them a demo's)."""
    out: str = "runs/your_own_robot"
    """Folder for the surrogate dataset, the GIF and the results."""
    tiny: bool = False
    """Tiny budgets everywhere (a check that the pipeline runs, not a result)."""


# ---------------------------------------------------------------------- the robot
def make_constraint(power: float) -> Polyhedral:
    """``|v a| <= power`` as two rows of ``G(s) a <= h(s)``: ``v a <= power``, ``-v a <= power``.

    With ``batched=True`` the callables get every state of a batch at once: ``obs (N, 2)`` ->
    ``G (N, 2, 1)`` and ``h (N, 2)``, as numpy arrays or torch tensors (the planner's).
    """

    def G(obs):
        v = obs[..., 1:2]
        stack = np.stack if isinstance(obs, np.ndarray) else torch.stack
        return stack([v, -v], -2)

    def h(obs):
        if isinstance(obs, np.ndarray):
            return np.full((*obs.shape[:-1], 2), power)
        return torch.full((*obs.shape[:-1], 2), power, dtype=obs.dtype, device=obs.device)

    return Polyhedral(1, G=G, h=h, obs_dim=2, batched=True)


def make_env(power: float, render: bool = False) -> gym.Env:
    """The weak car: the base env behind the power constraint."""
    base = gym.make(ENV_ID, render_mode="rgb_array" if render else None)
    return ActionConstraintWrapper(base, make_constraint(power))


def expert_demos(n: int) -> list[Trajectory]:
    """The strong expert: full throttle in the direction of motion (it pumps energy into the
    swing), on the unconstrained env; demo ``k`` starts from ``reset(seed=k)``."""
    env = gym.make(ENV_ID)
    demos = []
    for seed in range(n):
        obs, _ = env.reset(seed=seed)
        observations, actions, rewards, terminated = [obs], [], [], False
        while True:
            action = np.array([1.0 if obs[1] >= 0 else -1.0], dtype=np.float32)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
            if terminated or truncated:
                break
        demos.append(Trajectory(obs=np.asarray(observations), acts=np.asarray(actions),
                                rews=np.asarray(rewards), terminal=bool(terminated), seed=seed))
    env.close()
    return demos


# ---------------------------------------------------------------------- pictures
def car_frames(observations: np.ndarray, label: str, every: int = 4) -> list[np.ndarray]:
    """Frames of the car on the hill (``y = sin(3x)``) along ``observations (T, 2)``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = np.linspace(-1.2, 0.6, 200)
    frames = []
    fig, ax = plt.subplots(figsize=(3.2, 2.4), dpi=60)
    for t in range(0, len(observations), every):
        ax.clear()
        ax.plot(xs, np.sin(3 * xs), color="0.4")
        ax.axvline(0.45, color="green", linestyle="--", linewidth=1)
        x = observations[t, 0]
        ax.plot([x], [np.sin(3 * x)], "o", color="C3", markersize=10)
        ax.set_xlim(-1.25, 0.65)
        ax.set_ylim(-1.2, 1.2)
        ax.set_title(f"{label}  t={t}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return frames


def rollout(policy, env: gym.Env, seed: int) -> np.ndarray:
    """One episode of ``policy`` (SB3 ``predict``) in ``env``; its observations ``(T + 1, 2)``."""
    obs, _ = env.reset(seed=seed)
    observations = [obs]
    while True:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        if terminated or truncated:
            return np.asarray(observations)


# ---------------------------------------------------------------------- the experiment
def main(args: Args) -> dict:
    if args.tiny:
        args.dtwil_steps, args.bc_steps, args.gail_steps, args.eval_episodes = 150, 50, 256, 2
        args.n_demos = 2
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    demos = expert_demos(args.n_demos)
    env = make_env(args.power)

    # DTWIL: the quick preset (no env preset exists for this env: the generic one), with a
    # 20-step lookahead for a car that needs a while to turn round
    planner = {"horizon": 20}
    if args.tiny:
        planner.update(horizon=5, population=15, elites=3, cem_iterations=1)
    config = DTWILConfig.preset("quick", env, budget=args.dtwil_steps, planner=planner)
    dtwil = DTWIL(env, demos, config=config, seed=0, progress=not args.tiny)
    result = dtwil.run()
    surrogates = result.to_dataset()
    result.save(out / "surrogate.hdf5", experts_source=f"{args.n_demos} scripted demos")

    # learners: the same API as every ACIL learner, on this env
    projected_bc = BC(env, demos, seed=0).learn(args.bc_steps)
    dtwil_bc = BC(env, surrogates, seed=0).learn(args.bc_steps)
    gen = {"n_steps": 256, "batch_size": 64} if not args.tiny else {"n_steps": 64,
                                                                    "batch_size": 32}
    gail = GAIL(env, surrogates, seed=0, gen_kwargs=gen).learn(args.gail_steps)

    rows = {}
    for name, policy in (("projected BC", projected_bc), ("DTWIL+BC", dtwil_bc),
                         ("GAIL on surrogates", gail)):
        res = evaluate_policy(policy, make_env(args.power), n_episodes=args.eval_episodes,
                              seed=10_000, expert_trajectories=demos)
        rows[name] = {k: res.summary()[k] for k in ("return_mean", "length_mean", "d_dtw_mean",
                                                    "projection_rate")}
    sur_returns = [float(np.sum(t.rews)) for t in surrogates.trajectories]
    rows["surrogate data"] = {"return_mean": float(np.mean(sur_returns)),
                              "length_mean": float(np.mean([len(t) for t in surrogates])),
                              "d_dtw_mean": float(np.mean([d for d in result.best_dtw
                                                           if np.isfinite(d)])),
                              "projection_rate": 0.0}
    print(f"{'':20s} {'return':>8s} {'length':>7s} {'d_DTW':>7s} {'projected':>9s}")
    for name, r in rows.items():
        print(f"{name:20s} {r['return_mean']:8.1f} {r['length_mean']:7.1f} "
              f"{r['d_dtw_mean']:7.2f} {r['projection_rate']:9.2f}")

    import imageio.v2 as imageio

    frames = car_frames(demos[0].obs, "expert (strong motor)")
    frames += car_frames(rollout(dtwil_bc, make_env(args.power), seed=0), "DTWIL+BC (weak)")
    imageio.mimsave(out / "cars.gif", frames, duration=0.06)
    (out / "results.json").write_text(json.dumps(rows, indent=1))
    print(f"wrote {out / 'surrogate.hdf5'}, {out / 'cars.gif'} and {out / 'results.json'}")
    env.close()
    return rows


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in fields(Args):
        if f.type in ("bool", bool):
            parser.add_argument(f"--{f.name.replace('_', '-')}", action="store_true")
        else:
            kind = {"float": float, "int": int, "str": str}[str(f.type)]
            parser.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=f.default)
    return Args(**vars(parser.parse_args()))


if __name__ == "__main__":
    main(parse_args())
