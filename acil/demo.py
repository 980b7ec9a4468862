"""``acil demo``: DTWIL vs projected BC on Maze2d-MB from the shipped demos, in minutes.

1. Take ``n_experts`` shipped expert demos of ``acil/maze2d-expert-v0``: the shortest ones
   with at least ``min_length`` steps (starts a few cells from the goal), so that the
   constrained ball, about ten times weaker, can cover them within the 600-step episode and the
   demo finishes in minutes.
2. Run DTWIL's surrogate generation with the ``quick`` profile under the M+B constraint.
3. Train BC on the surrogate demos (DTWIL+BC) and BC on the same original demos.
4. Evaluate both on ``ACIL/Maze2d-MB-v0`` behind the projection wrapper, starting from the
   demos' own initial states (a few demos do not generalise to arbitrary starts; the full
   protocol with random starts is ``acil compare``), and print success, return and ``d_DTW``.
5. Save a picture of the expert, projected-BC and DTWIL+BC paths (as the paper's Figure 1).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from acgym.dtw import d_dtw, metric_normalizer
from acgym.io_utils import atomic_path


def _rollout_from(env: gym.Env, policy, start_obs: np.ndarray, seed: int):
    obs, _ = env.reset(seed=seed, options={"initial_state": start_obs})
    observations, total, success = [obs], 0.0, False
    done = False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        total += float(reward)
        success = success or bool(info.get("success", False))
        done = terminated or truncated
    return np.asarray(observations), total, success


def evaluate_from_starts(policy, task_id: str, experts, normalizer) -> dict:
    """Roll ``policy`` out once from each expert's initial state; success, return, d_DTW."""
    env = gym.make(task_id)
    rows = [_rollout_from(env, policy, e.obs[0], seed=k) for k, e in enumerate(experts)]
    env.close()
    expert_obs = [e.obs for e in experts]
    dtws = [d_dtw(obs, expert_obs, normalizer=normalizer) for obs, _, _ in rows]
    return {"success": float(np.mean([s for _, _, s in rows])),
            "return": float(np.mean([r for _, r, _ in rows])),
            "d_dtw": float(np.mean(dtws)), "paths": [obs for obs, _, _ in rows]}


def pick_demos(trajectories, n: int, min_length: int) -> list:
    """The ``n`` shortest trajectories with at least ``min_length`` steps, in dataset order."""
    order = sorted((len(t), i) for i, t in enumerate(trajectories) if len(t) >= min_length)
    chosen = sorted(i for _, i in order[:n])
    return [trajectories[i] for i in chosen], chosen


def run_demo(out_dir: str | Path = "runs/demo", n_experts: int = 4, budget: int | None = None,
             seed: int = 0, bc_epochs: int = 300, resume: bool = True, min_length: int = 75,
             log=print) -> dict:
    """Run the demo end to end; returns the printed numbers. Files go to ``out_dir``:
    the DTWIL checkpoint, ``surrogate.hdf5``, ``maze_paths.png`` and ``demo.json``."""
    import torch

    import acgym.datasets as datasets
    from baselines.bc import BC
    from surrogate.dtwil import generate_surrogates, make_config
    from surrogate.export import write_surrogates
    from surrogate.plotting import plot_maze_paths

    torch.set_num_threads(1)
    out = Path(out_dir)
    t0 = time.time()
    source = datasets.load("acil/maze2d-expert-v0")
    experts, chosen = pick_demos(list(source.trajectories), n_experts, min_length)
    config = make_config("ACIL/Maze2d-MB-v0", "quick", budget=budget, seed=seed)
    log(f"DTWIL on M+B from shipped demos {chosen}, budget {config.budget} env steps "
        f"(profile quick) -> {out}")
    if not resume and (out / "dtwil").exists():  # --fresh: start over in the demo's own folder
        shutil.rmtree(out / "dtwil")
    result = generate_surrogates(config, experts, out / "dtwil", resume=resume, log=log)
    paths = write_surrogates(result, out, command="acil demo",
                             experts_source=f"acil/maze2d-expert-v0 demos {chosen}")
    surrogates = [result.surrogates[i] for i in sorted(result.surrogates)]

    policies = {}
    for name, demos in (("projected BC", experts), ("DTWIL+BC", surrogates)):
        bc = BC("ACIL/Maze2d-MB-v0", demos, seed=seed, device="cpu")
        bc.learn(bc_epochs * bc.batches_per_epoch)  # gradient steps
        policies[name] = bc.policy

    normalizer = metric_normalizer([e.obs for e in experts])
    rows = {name: evaluate_from_starts(p, "ACIL/Maze2d-MB-v0", experts, normalizer)
            for name, p in policies.items()}
    surrogate_success = float(np.mean([np.sum(t.rews) > 0 for t in surrogates]))
    log("")
    log(f"{'method':14s} {'success':>8s} {'d_DTW':>8s}   (M+B, from the {len(experts)} demos' "
        "starts)")
    for name, row in rows.items():
        log(f"{name:14s} {row['success']:8.2f} {row['d_dtw']:8.2f}")
    log(f"{'surrogate data':14s} {surrogate_success:8.2f} "
        f"{np.mean([result.best_dtw[i] for i in sorted(result.surrogates)]):8.2f}")
    picture = plot_maze_paths(
        {"expert": [e.obs for e in experts],
         "projected BC": rows["projected BC"]["paths"],
         "DTWIL+BC": rows["DTWIL+BC"]["paths"]},
        out / "maze_paths.png", title="Maze2d-Medium under M+B (|a_i| <= 0.1)")
    summary = {
        "demos": chosen, "budget": config.budget, "env_steps": result.state.env_steps,
        "seconds": time.time() - t0, "surrogate_success": surrogate_success,
        **{f"{name}/{k}": v for name, row in rows.items() for k, v in row.items()
           if k != "paths"},
        "files": {"picture": str(picture), **{k: str(v) for k, v in paths.items()}},
    }
    with atomic_path(out / "demo.json") as tmp:
        Path(tmp).write_text(json.dumps(summary, indent=1))
    log(f"\npicture: {picture}\nsurrogate dataset: {paths['hdf5']}\n"
        f"took {summary['seconds']:.0f} s")
    return summary
