"""How closely BC fits its training actions, and one projected episode of the result.

Separates "BC cannot fit the data" from "BC fits it and then drifts off it"
(docs/results/dtwil_history.md, HC+B):

    python scripts/bc_fit.py --task HC+B --data results/surrogates/hcb_medium_s0.hdf5 \
        --batches 10000   # likewise --batches 2000
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np
import torch

import acgym.datasets as datasets
from acgym.tasks import get_task
from acil.dtwil_results import EVAL_SEED, _bc_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--batches", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    spec = get_task(args.task)
    demos = list(datasets.load(args.data).trajectories)
    env = gym.make(spec.id)
    policy = _bc_policy(env, demos, args.seed, args.batches)
    obs = np.concatenate([t.obs[:-1] for t in demos])
    acts = np.concatenate([t.acts for t in demos])
    pred, _ = policy.predict(obs, deterministic=True)
    constraint = env.get_wrapper_attr("constraint")
    o, _ = env.reset(seed=EVAL_SEED)
    ret, projected, steps, done = 0.0, 0, 0, False
    while not done:
        a, _ = policy.predict(o, deterministic=True)
        projected += not bool(constraint.is_feasible(o if constraint.needs_obs else None,
                                                     a[None])[0])
        o, r, terminated, truncated, _ = env.step(a)
        ret, steps, done = ret + float(r), steps + 1, terminated or truncated
    print(json.dumps({"task": spec.label, "data": args.data, "batches": args.batches,
                      "train_mse": float(np.mean((pred - acts) ** 2)),
                      "action_variance": float(acts.var()), "episode_return": ret,
                      "episode_steps": steps, "share_projected": projected / steps}))


if __name__ == "__main__":
    main()
