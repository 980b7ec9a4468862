"""DTW alignment with *perfect* dynamics: is a failure the learned model's or the objective's?

Runs DTWIL's MPC (``AlignmentController``) on one expert demo of a MuJoCo task with the
simulator itself as the planner's model (each candidate is rolled out by setting the MuJoCo
state from the predicted observation and stepping it), then prints how far the real constrained
episode followed the expert (steps, progression ``t_pg``, return, why it ended). Slow (a Python
loop over candidates): about 1 s per real step for horizon 15 and population 100.

    python scripts/oracle_alignment.py --task H+B --horizon 15 --population 100 --iterations 3
    python scripts/oracle_alignment.py --task H+B --horizon 40 --termination-penalty 10
    python scripts/oracle_alignment.py --task H+B --state-indices 0,1,2,3,4,5,6,7
    python scripts/oracle_alignment.py --task H+B --expert-policy   # projected SAC expert
    python scripts/oracle_alignment.py --task M+B --horizon 30 --max-steps 600
    python scripts/oracle_alignment.py --task H+B --experts acil/hopper-robust-expert-v0
    python scripts/oracle_alignment.py --task H+M --candidate-bc acil/hopper-expert-v0
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch

import acgym  # noqa: F401  (registers the tasks)
import acgym.datasets as datasets
from acgym.dtw import MinMaxNormalizer
from acgym.tasks import get_task
from acil.compare import EXPERT_DATASETS
from acil.dtwil_results import _bc_policy
from surrogate.dtwil import reset_to_expert_start
from surrogate.models.simulator import (
    MazeSimulatorModel,
    SimulatorModel,
    policy_rollout_candidates,
)
from surrogate.planning.alignment import AlignmentController, PlannerConfig
from surrogate.planning.termination import termination_fn

#: the shipped SAC expert policy of each MuJoCo base env (acgym/data/experts/NAME.zip)
EXPERT_POLICIES = {"ACIL/Hopper-v0": "hopper", "ACIL/HalfCheetah-v0": "halfcheetah"}


def fit_fall_risk(run_dir: str, experts: str, within: int):
    """``FallRiskModel.probability`` fitted on a DTWIL run's rollouts plus the expert demos."""
    from surrogate.dtwil import load_rollouts
    from surrogate.models.fall_risk import FallRiskModel

    trajs = list(datasets.load(experts).trajectories) + load_rollouts(run_dir)
    risk = FallRiskModel(trajs[0].obs.shape[1], within=within)
    report = risk.fit(trajs)
    print(json.dumps({"fall_risk": vars(report), "trajectories": len(trajs)}))
    return risk.probability


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="H+B")
    parser.add_argument("--demo", type=int, default=0)
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--population", type=int, default=100)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--erc-beta", type=float, default=0.05)
    parser.add_argument("--termination-penalty", type=float, default=0.0)
    parser.add_argument("--state-indices", default=None,
                        help="comma list of observation entries the DTW compares (default all)")
    parser.add_argument("--action-choice", default="best", choices=["best", "mean"],
                        help="execute the lowest-cost sample (the paper) or the CEM mean")
    parser.add_argument("--objective", default="dtw", choices=["dtw", "l2"],
                        help="DTW (the paper) or the L2 ablation (synchronous progression)")
    parser.add_argument("--progression", default=None, choices=["async", "sync"],
                        help="progression mode (default: async for DTW, sync for L2)")
    parser.add_argument("--bound", type=float, default=None,
                        help="the constraint's bound instead of the paper's (e.g. H+B with 1.0: "
                        "no constraint at all, to separate the planner from the constraint)")
    parser.add_argument("--noise-beta", type=float, default=0.0,
                        help="CEM's colored-noise exponent (0 white, 2 iCEM)")
    parser.add_argument("--keep-elites", type=int, default=0,
                        help="iCEM elite memory (elites carried to the next iteration / step)")
    parser.add_argument("--warm-start", default="zeros", choices=["zeros", "expert"],
                        help="CEM mean's start and new last steps (PlannerConfig.warm_start)")
    parser.add_argument("--terminal-weight", type=float, default=0.0,
                        help="terminal cost on the last planned state "
                        "(PlannerConfig.terminal_weight)")
    parser.add_argument("--expert-candidate", action="store_true",
                        help="the expert's plan joins CEM's first iteration "
                        "(PlannerConfig.expert_candidate)")
    parser.add_argument("--seed", type=int, default=0, help="the planner's seed")
    parser.add_argument("--no-cap-std", action="store_true",
                        help="drop PETS' std cap at the bounds (PlannerConfig.cap_std=False)")
    parser.add_argument("--short-segment", action="store_true",
                        help="score against H expert states instead of H + 1 (the off-by-one "
                        "objective, PlannerConfig.full_segment=False)")
    parser.add_argument("--max-steps", type=int, default=1000)
    parser.add_argument("--trace", default=None,
                        help="CSV file: per real step the progression and the min-max "
                        "normalised error of the reached state against s_e[t_pg]")
    parser.add_argument("--expert-policy", action="store_true",
                        help="instead of planning, run the shipped SAC expert behind the "
                        "projection (needs the expert zip)")
    parser.add_argument("--experts", default=None,
                        help="expert dataset id or file (default: the task's shipped demos)")
    parser.add_argument("--candidate-bc", default=None,
                        help="dataset id or file: train BC on it (behind nothing) and, at every "
                        "real step, add its rollout through the planner's model (each action "
                        "projected at its predicted state) to CEM's first iteration "
                        "(AlignmentController's candidate_fn): does a good proposal keep the "
                        "planner up, or does the objective prefer plans that fall?")
    parser.add_argument("--candidate-bc-batches", type=int, default=3000)
    parser.add_argument("--candidate-bc-seed", type=int, default=0)
    parser.add_argument("--fall-risk-from", default=None,
                        help="a DTWIL run folder: fit the learned fall risk "
                        "(surrogate.models.fall_risk) on its rollouts plus the expert demos and "
                        "add it to the objective (PlannerConfig.fall_risk_weight)")
    parser.add_argument("--fall-risk-weight", type=float, default=10.0)
    parser.add_argument("--fall-risk-within", type=int, default=60)
    parser.add_argument("--policy", default=None,
                        help="with --expert-policy: this SB3 zip instead of the shipped one")
    args = parser.parse_args()
    torch.set_num_threads(1)
    spec = get_task(args.task)
    is_maze = spec.base_id == "ACIL/Maze2d-v0"
    if spec.base_id not in EXPERT_POLICIES and not is_maze:
        raise SystemExit(f"{args.task}: only Maze2d, Hopper and HalfCheetah are supported")
    if args.expert_policy and is_maze:
        raise SystemExit("--expert-policy: Maze2d has no shipped policy (its demos come from "
                         "the D4RL waypoint controller)")
    source = args.experts or EXPERT_DATASETS[spec.base_id]
    expert = list(datasets.load(source).trajectories)[args.demo]
    env = gym.make(spec.id) if args.bound is None else gym.make(spec.id, bound=args.bound)
    obs = reset_to_expert_start(env, expert, seed=0)
    if args.expert_policy:
        from acgym.experts.collect import load_sb3_expert

        policy = load_sb3_expert(EXPERT_POLICIES[spec.base_id], args.policy)
        act = lambda o: policy.predict(o, deterministic=True)[0]  # noqa: E731
        controller = None
    else:
        cfg = PlannerConfig(horizon=args.horizon, population=args.population,
                            elites=max(1, args.population // 10),
                            cem_iterations=args.iterations, erc_beta=args.erc_beta,
                            termination_penalty=args.termination_penalty,
                            action_choice=args.action_choice, objective=args.objective,
                            full_segment=not args.short_segment, noise_beta=args.noise_beta,
                            keep_elites=args.keep_elites, warm_start=args.warm_start,
                            cap_std=not args.no_cap_std, terminal_weight=args.terminal_weight,
                            expert_candidate=args.expert_candidate,
                            fall_risk_weight=args.fall_risk_weight if args.fall_risk_from else 0.0,
                            fall_risk_within=args.fall_risk_within,
                            progression=args.progression or (
                                "async" if args.objective == "dtw" else "sync"),
                            state_indices=None if args.state_indices is None else tuple(
                                int(i) for i in args.state_indices.split(",")))
        clip = 10.0 if spec.base_id == "ACIL/Hopper-v0" else None
        model = (MazeSimulatorModel(env.unwrapped) if is_maze
                 else SimulatorModel(env.unwrapped, clip))
        constraint = env.get_wrapper_attr("constraint")
        candidate_fn = None
        if args.candidate_bc:
            candidate_fn = policy_rollout_candidates(
                _bc_policy(env, list(datasets.load(args.candidate_bc).trajectories),
                           args.candidate_bc_seed, args.candidate_bc_batches),
                model, constraint, args.horizon)
        fall_risk = None
        if args.fall_risk_from:
            fall_risk = fit_fall_risk(args.fall_risk_from, source, args.fall_risk_within)
        controller = AlignmentController(model, constraint, expert.obs, expert.acts, cfg,
                                         seed=args.seed,
                                         termination_fn=termination_fn(spec.base_id),
                                         candidate_fn=candidate_fn, fall_risk=fall_risk)
        act = controller.act
    start, ret, end, steps = time.time(), 0.0, "steps", 0
    scale = MinMaxNormalizer.fit(expert.obs).scale  # the planner's own normalisation
    trace = []
    while steps < args.max_steps:
        obs, reward, terminated, truncated, _ = env.step(act(obs))
        steps += 1
        ret += float(reward)
        if controller is not None:
            trace.append([steps, controller.t_pg, *((obs - expert.obs[controller.t_pg]) * scale)])
        if terminated or truncated:
            end = "terminated" if terminated else "truncated"
            break
        if controller is not None and controller.done:
            end = "expert consumed"
            break
    if args.trace and trace:
        header = "step,t_pg," + ",".join(f"err_{i}" for i in range(len(trace[0]) - 2))
        np.savetxt(args.trace, np.asarray(trace), delimiter=",", header=header, comments="",
                   fmt="%.4g")
    print(json.dumps({"task": spec.label, "demo": args.demo, "steps": steps,
                      "t_pg": None if controller is None else controller.t_pg,
                      "return": round(ret, 1), "end": end, **vars(args),
                      "seconds": round(time.time() - start, 1)}))


if __name__ == "__main__":
    main()
