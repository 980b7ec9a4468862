"""The ``acil`` command line: ``acil tasks``, ``acil experts train ENV``, ...

Each subcommand is a thin layer over a library function; run ``acil <cmd> --help``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from acgym.errors import ACILError
from acil.compare.cli import add_compare_parser
from acil.settings import parse_settings


def _cmd_tasks(args) -> int:
    from acgym.tasks import BASE_ENVS, TASKS

    rows = [("id", "label", "base", "constraint", "default bound", "obs entries")]
    for spec in TASKS.values():
        rows.append((spec.id, spec.label, spec.base_id, spec.formula, str(spec.default_bound),
                     ",".join(map(str, spec.obs_indices)) or "-"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for k, row in enumerate(rows):
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
        if k == 0:
            print("  ".join("-" * w for w in widths))
    print("\nunconstrained bases (for experts):")
    for spec in BASE_ENVS.values():
        print(f"  {spec.id:22s} {spec.source}")
    return 0


def _cmd_experts_train(args) -> int:
    from acgym.experts.sb3_training import TrainConfig, train_expert

    config = TrainConfig(
        env=args.env, total_steps=args.steps, seed=args.seed, threads=args.threads,
        init_from=args.init_from,
        strength_range=tuple(args.strength_range) if args.strength_range else None,
        learning_starts=args.learning_starts, eval_every=args.eval_every,
        checkpoint_every=min(10_000, args.eval_every), keep_snapshots=args.snapshots,
    )
    train_expert(config, args.out or f"checkpoints/{args.env}")
    return 0


def _cmd_experts_collect(args) -> int:
    from acgym.experts.collect import collect_expert_demos

    path = collect_expert_demos(args.env, args.n, args.seed, args.root, args.overwrite,
                                args.policy, args.dataset_id)
    print(f"wrote {path}")
    return 0


def _load_experts(source: str | None, task: str, n: int | None):
    import acgym.datasets as datasets
    from acgym.tasks import get_task

    if source is None:  # the shipped demos of the task's base env
        base = get_task(task).base_id.split("/")[1].split("-")[0].lower()
        source = f"acil/{base}-expert-v0"
    trajs = list(datasets.load(source).trajectories)
    return trajs[:n] if n else trajs


def _cmd_surrogate(args) -> int:
    from surrogate.dtwil import generate_surrogates, make_config
    from surrogate.export import write_surrogates

    config = make_config(args.task, args.profile, budget=args.budget, seed=args.seed,
                         device=args.device, planner=parse_settings(args.planner, "--planner"),
                         model=parse_settings(args.model, "--model"))
    experts = _load_experts(args.experts, args.task, args.n_experts)
    result = generate_surrogates(config, experts, Path(args.out) / "dtwil", resume=args.resume,
                                 max_iterations=args.max_iterations)
    command = "acil " + " ".join(sys.argv[1:])
    source = args.experts or "shipped expert demos"
    paths = write_surrogates(result, args.out, command=command, experts_source=source)
    print(f"surrogate dataset: {paths['hdf5']} (Minari root {Path(args.out) / 'minari'})")
    if args.top_k > 1:
        paths = write_surrogates(result, args.out, command=command, experts_source=source,
                                 top_k=args.top_k)
        print(f"the {args.top_k} lowest-DTW rollouts per demo: {paths['hdf5']}")
    return 0


def _cmd_demo(args) -> int:
    from acil.demo import run_demo

    run_demo(args.out, n_experts=args.n_experts, budget=args.budget, seed=args.seed,
             resume=not args.fresh)
    return 0


def _cmd_export(args) -> int:
    from acgym.datasets import export

    path = export(args.src, args.dst, format=args.format, root=args.root,
                  overwrite=args.overwrite)
    print(f"wrote {path}")
    return 0


def _cmd_bc(args) -> int:
    from baselines.bc import BC
    from baselines.settings import known_settings

    settings = parse_settings(args.bc, "--bc")
    # the hyperparameters only: the env, data, seed and device come from the other flags, and
    # acil bc writes no logs and enforces the task's own constraint
    not_hyperparameters = {"env", "demonstrations", "seed", "device", "constraint", "logger",
                           "log_dir", "log_formats", "log_every", "verbose"}
    allowed = sorted(set(known_settings(BC)) - not_hyperparameters)
    unknown = sorted(set(settings) - set(allowed))
    if unknown:
        raise ACILError(f"--bc: unknown BC setting(s) {unknown}; known: {allowed}")
    bc = BC(get_task_id(args.task), args.data, seed=args.seed, device=args.device, **settings)
    bc.learn(args.batches)
    bc.save_policy(args.out)
    print(f"BC on {args.data}: final loss {bc.history['loss'][-1]:.4f}; policy saved to "
          f"{args.out}")
    return 0


def _cmd_evaluate(args) -> int:
    from acgym.io_utils import atomic_path
    from acil.render import load_policy
    from baselines.evaluation import evaluate_policy

    if args.episodes < 1:
        raise ACILError(f"--episodes must be >= 1, got {args.episodes}")
    get_task_id(args.task)
    if args.out and Path(args.out).is_dir():
        raise ACILError(f"--out {args.out} is a folder; give a JSON file's path")
    policy = load_policy(args.policy)
    result = evaluate_policy(policy, args.task, n_episodes=args.episodes, seed=args.seed,
                             expert_trajectories=args.experts)
    summary = {**result.summary(), "ends": result.end_counts()}
    print(json.dumps(summary, indent=1))
    if args.out:
        per_episode = {"seeds": result.seeds.tolist(), **result.per_episode()}
        with atomic_path(args.out) as tmp, open(tmp, "w") as f:
            json.dump({"policy": str(args.policy), "task": args.task, **summary,
                       "per_episode": per_episode}, f, indent=1)
        print(f"wrote {args.out}")
    return 0


def _cmd_render(args) -> int:
    from acil.render import check_video_path, parse_size, render_policies, write_video

    out, size = check_video_path(args.out), parse_size(args.size)
    frames = render_policies(args.task, args.policy or [], labels=args.label,
                             experts=args.experts, episodes=args.episodes, demo=args.demo,
                             seed=args.seed, max_steps=args.max_steps, size=size, fps=args.fps,
                             every=args.every)
    write_video(frames, out, fps=args.fps)
    print(f"wrote {out}: {len(frames)} frames, {frames.shape[2]}x{frames.shape[1]} pixels")
    return 0


def _cmd_reproduce(args) -> int:
    from acil.protocol import load_protocol
    from acil.reproduce.report import write_report
    from acil.reproduce.run import main_exit_code, reproduce

    protocol = load_protocol(args.protocol)
    code = 0
    if not (args.report or args.export) or args.run:
        only = [item for value in args.only or () for item in value.split(",") if item]
        limit = None
        if args.time_limit is not None:
            from acil.reproduce.window import parse_duration

            limit = parse_duration(args.time_limit)
        statuses = reproduce(protocol, args.out, only=only or None, workers=args.workers,
                             backend=args.backend, address=args.address, dry_run=args.plan,
                             time_limit=limit)
        code = main_exit_code(statuses) if not args.plan else 0
    if args.export:
        from acil.reproduce.export import export_cells

        written = export_cells(protocol, args.out, args.export)
        print(f"exported {len(written)} new or changed file(s) to {args.export}")
        if args.manifest:
            from acil.reproduce.export import update_manifest

            n = update_manifest(protocol, args.export, args.manifest)
            print(f"{args.manifest}: {n} entries for {args.export}")
    if args.report:
        report = write_report(protocol, args.out, docs=args.docs, plots=not args.no_plots)
        print(f"{report['done']} of {report['cells']} cells finished; wrote {report['md']} "
              f"and {report['csv']}")
    return code


def get_task_id(task: str) -> str:
    from acgym.tasks import get_task

    return get_task(task).id


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="acil", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("tasks", help="list the constrained tasks and their constraints")
    p.set_defaults(func=_cmd_tasks)

    experts = sub.add_parser("experts", help="train experts and collect their demonstrations")
    esub = experts.add_subparsers(dest="experts_command", required=True)
    p = esub.add_parser("train", help="train (or resume) an SB3 expert: hopper, halfcheetah")
    p.add_argument("env", choices=["hopper", "halfcheetah"])
    p.add_argument("--steps", type=int, default=1_000_000, help="total env steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--out", default=None, help="checkpoint dir (default checkpoints/ENV); "
                   "an existing checkpoint there is resumed")
    p.add_argument("--init-from", default=None, help="fine-tune this SB3 model zip instead of "
                   "starting from scratch, e.g. acgym/data/experts/hopper.zip")
    p.add_argument("--strength-range", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   default=None, help="randomise the actuator strength per episode in "
                   "[LOW, HIGH] (e.g. 0.75 1.0) for a gait that survives weaker motors")
    p.add_argument("--learning-starts", type=int, default=100,
                   help="random steps before the first update")
    p.add_argument("--eval-every", type=int, default=20_000, help="steps between evaluations")
    p.add_argument("--snapshots", action="store_true",
                   help="keep the model of every evaluation under snapshots/")
    p.set_defaults(func=_cmd_experts_train)
    p = esub.add_parser("collect", help="roll out an expert and write its demos as a dataset")
    p.add_argument("env", choices=["maze2d", "hopper", "halfcheetah", "wipe"])
    p.add_argument("--n", type=int, default=None, help="demos (default 100/5/5/10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", default=None, help="Minari dataset root (default: the shipped "
                   "datasets inside the package)")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--policy", default=None, help="SB3 expert zip (hopper/halfcheetah; "
                   "default acgym/data/experts/ENV.zip)")
    p.add_argument("--dataset-id", default=None, help="dataset id to write (default "
                   "acil/ENV-expert-v0), e.g. acil/hopper-robust-expert-v0 with --policy")
    p.set_defaults(func=_cmd_experts_collect)

    p = sub.add_parser("surrogate", help="DTWIL: generate feasible surrogate demonstrations")
    p.add_argument("--task", required=True, help="task id or label, e.g. ACIL/Hopper-HB-v0")
    p.add_argument("--experts", default=None, help="expert dataset id or file (default: the "
                   "shipped acil/<env>-expert-v0)")
    p.add_argument("--n-experts", type=int, default=None, help="use the first N expert demos")
    p.add_argument("--profile", default="paper", choices=["quick", "medium", "paper"])
    p.add_argument("--budget", type=int, default=None, help="total env steps (paper: 50000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto")
    p.add_argument("--out", required=True, help="run folder (checkpoint + datasets)")
    p.add_argument("--resume", action="store_true", help="continue the checkpoint in --out "
                   "(same settings; a larger --budget extends the run)")
    p.add_argument("--max-iterations", type=int, default=None, help="stop after N alignment "
                   "episodes in this call (the run stays resumable); with --resume and 0, "
                   "only write the datasets of the checkpoint as it is")
    p.add_argument("--planner", action="append", metavar="KEY=VALUE", help="override a "
                   "PlannerConfig setting of the profile, e.g. --planner horizon=40 --planner "
                   "termination_penalty=10 (repeatable)")
    p.add_argument("--model", action="append", metavar="KEY=VALUE", help="override a "
                   "ModelConfig setting, e.g. --model hidden=200 (repeatable)")
    p.add_argument("--top-k", type=int, default=1, metavar="K", help="also write the K "
                   "lowest-DTW rollouts per demo as OUT/surrogate_topK.hdf5 (and Minari); "
                   "not the paper's, which keeps one (default 1: only that)")
    p.set_defaults(func=_cmd_surrogate)

    p = sub.add_parser("demo", help="quick DTWIL vs projected BC on Maze2d-MB (minutes)")
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--n-experts", type=int, default=4)
    p.add_argument("--budget", type=int, default=None, help="default: the quick profile's")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fresh", action="store_true", help="ignore an existing checkpoint")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("bc", help="behaviour cloning on a dataset (SB3 policy zip)")
    p.add_argument("--data", required=True, help="dataset id or file (expert or surrogate)")
    p.add_argument("--task", required=True, help="task whose spaces the policy uses")
    p.add_argument("--out", required=True, help="policy .zip")
    p.add_argument("--batches", type=int, default=10_000, help="gradient steps (BC.learn)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto")
    p.add_argument("--bc", action="append", metavar="KEY=VALUE", help="a baselines.bc.BC "
                   "hyperparameter (batch_size, lr, ent_weight, l2_weight, obs_noise, "
                   "policy_kwargs), e.g. --bc obs_noise=0.1 (repeatable)")
    p.set_defaults(func=_cmd_bc)

    p = sub.add_parser("evaluate", help="evaluate a policy on a constrained task")
    p.add_argument("--policy", required=True, help="policy .zip (acil bc), a BC saved whole "
                   "(BC.save), or a learner's best_model.zip / final_model.zip")
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=10_000, help="episode k resets with seed+k")
    p.add_argument("--experts", default=None, help="expert dataset for d_DTW")
    p.add_argument("--out", default=None, help="also write the summary and every episode "
                   "(return, length, how it ended, d_DTW) to this JSON file")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("render", help="side-by-side video of policies (and the expert) on a "
                       "task, from the same start")
    p.add_argument("--task", required=True)
    p.add_argument("--policy", action="append", help="policy .zip (acil bc) or a learner's "
                   "best_model.zip (repeatable: one panel each)")
    p.add_argument("--label", action="append", help="panel name of the policy at the same "
                   "position (repeatable; default: from the file name)")
    p.add_argument("--experts", default=None, help="expert dataset: adds the demo as the first "
                   "panel, and every panel starts at the demo's first state")
    p.add_argument("--demo", type=int, default=0, help="demo of the first episode")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=10_000, help="episode k resets with seed+k")
    p.add_argument("--max-steps", type=int, default=None, help="default: the env's limit")
    p.add_argument("--fps", type=float, default=20.0)
    p.add_argument("--every", type=int, default=None, help="env steps per frame (default: "
                   "real time at --fps)")
    p.add_argument("--size", default="160x160", help="one panel, WIDTHxHEIGHT pixels")
    p.add_argument("--out", required=True, help="video.gif, or video.mp4 (needs imageio-ffmpeg)")
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("export", help="convert datasets between Minari and plain HDF5")
    p.add_argument("src", help="dataset id, Minari data folder or .hdf5 file")
    p.add_argument("dst", help="--format minari: a dataset id (namespace/name-vN) written under "
                   "--root; --format hdf5: the .hdf5 file")
    p.add_argument("--root", default=None, help="Minari dataset root (default: "
                   "MINARI_DATASETS_PATH or ~/.minari/datasets)")
    p.add_argument("--format", required=True, choices=["minari", "hdf5"])
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(func=_cmd_export)

    add_compare_parser(sub)

    p = sub.add_parser(
        "reproduce", help="run a benchmark protocol's whole grid (resumable) and its report",
        description="Plan the protocol's grid, show its estimated cost and run every "
        "unfinished cell into --out: DTWIL surrogates first, then BC, then the learners. "
        "Finished cells are checked against the protocol and skipped; DTWIL cells resume "
        "from their checkpoints. --report renders the tables from the stored cells.")
    p.add_argument("protocol", help="a shipped protocol (table1, smoke) or a .toml file")
    p.add_argument("--out", required=True, help="output folder (resumed)")
    p.add_argument("--only", action="append", metavar="NAMES", help="comma list of tasks, "
                   "methods, data kinds, seeds (seed0) or 'dtwil' selecting cells "
                   "(repeatable), e.g. --only H+M,bc or --only seed0")
    p.add_argument("--workers", type=int, default=1, help="cells run at once (local "
                   "processes or Ray tasks), one torch thread each")
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a "
                   "local Ray or join RAY_ADDRESS)")
    p.add_argument("--plan", action="store_true", help="only show the plan and its cost")
    p.add_argument("--time-limit", metavar="DURATION", default=None, help="start a cell only "
                   "while its expected wall clock fits in what is left of DURATION (e.g. 150m, "
                   "2.5h, 2h30m), deferring the rest to a later call: for a machine or batch "
                   "job that ends at a known time; with --plan, list the cells that would start")
    p.add_argument("--report", action="store_true", help="render the tables from the stored "
                   "cells (without --run, nothing runs)")
    p.add_argument("--run", action="store_true", help="with --report or --export: run first")
    p.add_argument("--export", metavar="DIR", default=None, help="copy the finished cells' "
                   "small files (result.json, learning curves, training logs, DTWIL's "
                   "surrogate datasets, protocol) to DIR, e.g. results/table1 (without --run, "
                   "nothing runs)")
    p.add_argument("--manifest", default=None, metavar="FILE", help="with --export: list the "
                   "exported files in this results manifest, e.g. results/MANIFEST.json")
    p.add_argument("--docs", default="docs/results", help="folder of the report "
                   "(<protocol>.md, <protocol>.csv, figures/)")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=_cmd_reproduce)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ACILError as exc:
        print(f"acil {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
