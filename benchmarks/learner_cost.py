"""Wall-clock cost of the learning-from-observation learners (docs/baselines_lfo.md, "Cost").

For each task (M+B, H+B) and learner, with its default settings (those of a 50K run; no
evaluation callback, so nothing is evaluated while timing): the warm-up (``learn`` over the
random steps of ``learning_starts`` and the first model fits; SAIL: its random steps, VAE, IDM
and policy pretraining, then its two frozen rollouts), then ``learn(LEARN_STEPS)`` (default
1,500; SAIL: whole rollouts, at least that many) env steps of full learning, then one 5-episode
evaluation of the learner's ``predict`` with :func:`baselines.evaluation.evaluate_policy` (as
the periodic evaluation does: its starts, ``d_dtw`` against the demos). Prints one JSON line per
learner: steady-state env steps/s, and the 50K time *extrapolated* as warm-up + (50K - warm-up
steps) / rate + 10 evaluations.

    OMP_NUM_THREADS=1 python benchmarks/learner_cost.py [sail opolo cfil_s cfil_sa difo ...]
"""
import json
import math
import os
import sys
import time

import torch

torch.set_num_threads(1)
import acgym.datasets as d  # noqa: E402
from baselines.cfil import CFIL  # noqa: E402
from baselines.difo import DIFO  # noqa: E402
from baselines.evaluation import EVAL_SEED_OFFSET, evaluate_policy  # noqa: E402
from baselines.opolo import OPOLO  # noqa: E402
from baselines.sail import SAIL  # noqa: E402

TASKS = {"M+B": "acil/maze2d-expert-v0", "H+B": "acil/hopper-expert-v0"}
LEARN = int(os.environ.get("LEARN_STEPS", 1500))
SEED = 0
only = sys.argv[1:]
rows = []
for task, ds_id in TASKS.items():
    ds = d.load(ds_id)
    for name, cls, kw in (("sail", SAIL, {}), ("opolo", OPOLO, {}),
                          ("cfil_s", CFIL, {"inputs": "s"}), ("cfil_sa", CFIL, {"inputs": "sa"}),
                          ("difo", DIFO, {}),
                          ("difo_authors_cadence", DIFO, {"disc_update_every": 8})):
        if name == "difo_authors_cadence" and task != "M+B":
            continue
        if only and name not in only:
            continue
        load0 = os.getloadavg()[0]
        L = cls(task, ds, seed=SEED, device="cpu", log_dir=None, **kw)
        t0 = time.perf_counter()
        if name == "sail":
            # random steps, VAE, IDM, pretraining, then the two frozen rollouts
            L.learn(L.random_steps + 2 * L.rollout)
            warm_steps = L.env_steps
            t1 = time.perf_counter()
            L.learn(math.ceil(LEARN / L.rollout) * L.rollout)  # full SAIL iterations
        else:
            L.learn(L.algo.learning_starts)           # learning_starts = 2,000 random steps
            warm_steps = L.env_steps
            t1 = time.perf_counter()
            L.learn(LEARN)
        t2 = time.perf_counter()
        learn_steps = L.env_steps - warm_steps
        evaluate_policy(L, task, n_episodes=5, seed=SEED + EVAL_SEED_OFFSET,
                        expert_trajectories=ds)
        t3 = time.perf_counter()
        sps = learn_steps / (t2 - t1)
        # 50K extrapolated: warm-up as measured + the rest at the steady rate + 10 evaluations
        est = (t1 - t0) + (50_000 - warm_steps) / sps + 10 * (t3 - t2)
        row = dict(task=task, method=name, warmup_steps=warm_steps, warmup_s=round(t1 - t0, 1),
                   learn_steps=learn_steps, learn_s=round(t2 - t1, 1), steps_per_s=round(sps, 1),
                   ms_per_step=round(1000 / sps, 2), eval5_s=round(t3 - t2, 1),
                   est_50k_min=round(est / 60, 1), load_before=round(load0, 2),
                   load_after=round(os.getloadavg()[0], 2))
        print(json.dumps(row), flush=True)
        rows.append(row)
        L.close()
