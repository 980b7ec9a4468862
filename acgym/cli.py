"""The ``acil`` command line: ``acil tasks``, ``acil experts train ENV``, ...

Each subcommand is a thin layer over a library function; run ``acil <cmd> --help``.
"""

from __future__ import annotations

import argparse
import sys

from acgym.errors import ACILError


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

    config = TrainConfig(env=args.env, total_steps=args.steps, seed=args.seed,
                         threads=args.threads)
    train_expert(config, args.out or f"checkpoints/{args.env}")
    return 0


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
    p.set_defaults(func=_cmd_experts_train)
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
