"""How hard and how fast the Maze2d ball is driven: datasets, DTWIL runs, BC policies.

Under M+B (``|a_i| <= 0.1``) the agent runs out of the env's 600 steps when it drives softly.
This prints, for each source, the mean ``|a_i|``, the share of steps with an action entry at
the bound, the share of action entries at the bound, and the mean speed ``|(vx, vy)|``:

- ``--data``: datasets (their actions clipped to the box, as the projection would);
- ``--runs``: DTWIL run folders (every alignment episode, with its length and goal);
- ``--bc-seeds``: BC on each ``--data`` dataset, evaluated behind the projection from reset
  seeds 10000, 10001, ... (``--episodes``), as the DTWIL table's BC;
- ``--projected-expert``: the waypoint controller that made the demos, clipped to the box,
  from ``--expert-episodes`` evaluation starts and from the demos' own starts.

    python scripts/maze_speed.py --data acil/maze2d-expert-v0 \\
        results/table1/dtwil/M-B/seed0/surrogate.hdf5 --bc-seeds 0 --episodes 20 --projected-expert
    python scripts/maze_speed.py --runs runs/mb_quick_white_6k_s0 runs/mb_quick_6k_s0
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

import acgym.datasets as datasets
from acgym.experts.maze_expert import MazeExpert
from acgym.tasks import get_task
from acil.dtwil_results import DEFAULT_BC_BATCHES, EVAL_SEED, _bc_policy

#: an action entry within this of the bound counts as at the bound
AT_BOUND = 1e-3


def drive_stats(actions: list[np.ndarray], observations: list[np.ndarray],
                bound: float) -> str:
    """One line of statistics over episodes: ``actions[k] (T_k, 2)`` (already feasible),
    ``observations[k] (T_k, obs_dim)`` the states they were applied at."""
    a = np.abs(np.concatenate(actions))
    v = np.linalg.norm(np.concatenate(observations)[:, 2:4], axis=1)
    at = a >= bound - AT_BOUND
    return (f"steps {len(a)}, mean |a_i| {a.mean():.3f}, steps with an entry at the bound "
            f"{at.any(axis=1).mean():.2f}, entries at the bound {at.mean():.2f}, "
            f"speed {v.mean():.2f} m/s")


def rollout(env: gym.Env, act, seed: int | None, bound: float, initial_obs=None):
    """One episode of ``act(obs) -> action`` clipped to the box; ``(success, actions,
    observations)``."""
    options = None if initial_obs is None else {"initial_state": initial_obs}
    obs, _ = env.reset(seed=seed, options=options)
    actions, observations = [], []
    while True:
        action = np.clip(act(obs), -bound, bound)
        actions.append(action)
        observations.append(obs)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return bool(info["success"]), np.array(actions), np.array(observations)


def episodes_line(name: str, episodes: list, bound: float) -> str:
    success = np.mean([e[0] for e in episodes])
    lengths = np.mean([len(e[1]) for e in episodes])
    return (f"{name}: success {success:.2f}, mean length {lengths:.0f}, "
            + drive_stats([e[1] for e in episodes], [e[2] for e in episodes], bound))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="M+B", choices=["M+B"])
    parser.add_argument("--data", nargs="*", default=[])
    parser.add_argument("--runs", nargs="*", default=[])
    parser.add_argument("--bc-seeds", type=int, nargs="*", default=[])
    parser.add_argument("--bc-batches", type=int, default=DEFAULT_BC_BATCHES)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--projected-expert", action="store_true")
    parser.add_argument("--expert-episodes", type=int, default=50,
                        help="evaluation starts of the projected expert")
    args = parser.parse_args()
    torch.set_num_threads(1)
    spec = get_task(args.task)
    bound = float(spec.default_bound)
    env = gym.make(spec.id)
    seeds = [EVAL_SEED + k for k in range(args.episodes)]
    for data in args.data:
        trajs = list(datasets.load(data).trajectories)
        print(f"{data}: {len(trajs)} trajectories, "
              + drive_stats([np.clip(t.acts, -bound, bound) for t in trajs],
                            [t.obs[:-1] for t in trajs], bound), flush=True)
        for seed in args.bc_seeds:
            policy = _bc_policy(env, trajs, seed, args.bc_batches)

            def act(obs, policy=policy):
                return policy.predict(obs, deterministic=True)[0]

            runs = [rollout(env, act, s, bound) for s in seeds]
            print(episodes_line(f"  BC seed {seed} ({args.bc_batches} steps), {len(seeds)} "
                                "episodes", runs, bound), flush=True)
    for run in args.runs:
        from surrogate.dtwil import load_result

        result = load_result(run)
        eps = result.rollouts
        goal = [float(np.sum(t.rews)) > 0 for t in eps]
        lengths = [len(t.acts) for t in eps]
        print(f"{run}: {len(eps)} alignment episodes, {sum(goal)} reach the goal, "
              f"{sum(n >= 600 for n in lengths)} at 600 steps, "
              + drive_stats([t.acts for t in eps], [t.obs[:-1] for t in eps], bound))
        print("  (steps, goal) per episode:", [(n, int(g)) for n, g in zip(lengths, goal)])
    if args.projected_expert:
        expert = MazeExpert()

        def act(obs):
            return expert.predict(obs)[0]

        def episode(seed=None, initial_obs=None):
            expert.reset()
            return rollout(env, act, seed, bound, initial_obs)

        starts = [EVAL_SEED + k for k in range(args.expert_episodes)]
        print(episodes_line(f"projected expert, {len(starts)} evaluation starts",
                            [episode(s) for s in starts], bound))
        demos = list(datasets.load("acil/maze2d-expert-v0").trajectories)
        print(episodes_line(f"projected expert, the {len(demos)} demos' starts",
                            [episode(t.seed) for t in demos], bound))
    env.close()


if __name__ == "__main__":
    main()
