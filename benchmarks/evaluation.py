"""An evaluation through :func:`baselines.inference.deterministic_actor` against the same
evaluation through SB3's ``predict``.

Every learner's periodic and final evaluations call the policy once per env step. This builds
each family's learner at its default settings (untrained: the networks, not the weights, set
the cost), and runs :func:`baselines.evaluation.evaluate_policy` on the same starts twice, once
as it runs (the actor) and once through a wrapper that only has ``predict``, interleaved, in
the same process. It checks that both give the same episodes, bit for bit, and prints the CPU
time per env step of each and their ratio, one JSON line per task and learner.

    OMP_NUM_THREADS=1 python benchmarks/evaluation.py [--episodes 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import acgym.datasets as d
from baselines import LEARNERS
from baselines.evaluation import evaluate_policy

#: Task label -> its shipped demos.
TASKS = {"M+O": "acil/maze2d-expert-v0", "H+B": "acil/hopper-expert-v0",
         "HC+O": "acil/halfcheetah-expert-v0"}
#: One learner per kind of saved policy: BC's actor-critic, PPO (GAIL), TD3 (OPOLO), SAC (CFIL).
METHODS = ("bc", "gail", "opolo", "cfil_s")


class PredictOnly:
    """The policy seen only through its ``predict`` (the reference path)."""

    def __init__(self, model):
        self.model = model

    def predict(self, obs, deterministic=True):
        return self.model.predict(obs, deterministic=deterministic)


def timed(policy, task, episodes, demos):
    t0 = time.process_time()
    result = evaluate_policy(policy, task, n_episodes=episodes, seed=1, expert_trajectories=demos)
    return time.process_time() - t0, result


def same(a, b) -> bool:
    summaries = [np.array(list(r.summary().values())) for r in (a, b)]
    return np.array_equal(*summaries, equal_nan=True) and all(
        np.array_equal(x, y) for x, y in zip(a.rollouts, b.rollouts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for task, dataset in TASKS.items():
        demos = d.load(dataset)
        for method in METHODS:
            learner = LEARNERS[method].cls(task, demos, seed=0, device="cpu", log_dir=None)
            timed(learner, task, 1, demos)  # warm up both paths
            timed(PredictOnly(learner), task, 1, demos)
            fast_s, slow_s, identical, steps = [], [], True, 0
            for _ in range(args.repeats):
                t_fast, fast = timed(learner, task, args.episodes, demos)
                t_slow, slow = timed(PredictOnly(learner), task, args.episodes, demos)
                fast_s.append(t_fast)
                slow_s.append(t_slow)
                identical = identical and same(fast, slow)
                steps = int(fast.lengths.sum())
            fast_t, slow_t = min(fast_s), min(slow_s)
            print(json.dumps({
                "task": task, "method": method, "policy": type(learner.checkpoint).__name__,
                "env_steps": steps, "identical": identical,
                "ms_per_step_predict": round(1000 * slow_t / steps, 3),
                "ms_per_step_actor": round(1000 * fast_t / steps, 3),
                "speedup": round(slow_t / fast_t, 2)}), flush=True)
            learner.close()


if __name__ == "__main__":
    main()
