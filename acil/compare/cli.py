"""``acil compare``: the baselines grid from the command line.

``acil.cli`` calls :func:`add_compare_parser` on its subparsers; the subcommand's ``func``
(:func:`cmd_compare`) takes the parsed args and returns an exit code (0: every run finished,
1: some run failed; configuration errors raise ``ACILError``, which ``acil`` prints and turns
into exit code 2).
"""

from __future__ import annotations

import argparse
import os

from acgym.errors import ACILError


def _csv(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


def _mapping(items: list[str] | None, flag: str) -> dict[str, str]:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise ACILError(f"{flag} takes LABEL=PATH (e.g. {flag} M+B=runs/sur/M-B), got "
                            f"{item!r}")
        key, path = item.split("=", 1)
        out[key.strip()] = path.strip()
    return out


def method_settings(items: list[str] | None) -> dict[str, dict]:
    """``["gail:gen_algo=sac", "bco:alpha=0.5"]`` -> ``{"gail": {"gen_algo": "sac"}, "bco":
    {"alpha": 0.5}}`` (values read by :func:`acil.settings.parse_settings`), each key checked
    against the learner's settings.

    Raises:
        ACILError: a malformed item, an unknown method, or a setting the learner does not take
            (``UnknownSettingError``, naming the known ones).
    """
    from acil.settings import parse_settings
    from baselines.registry import LEARNERS, get_learner

    out: dict[str, dict] = {}
    for item in items or []:
        method, sep, pair = item.partition(":")
        method = method.strip()
        if not sep or not method or "=" not in pair:
            raise ACILError(f"--method-settings takes METHOD:KEY=VALUE (e.g. --method-settings "
                            f"gail:gen_algo=sac), got {item!r}")
        if method == "dtwil":
            raise ACILError("--method-settings: dtwil is BC on the surrogate data; give its "
                            "settings as bc:KEY=VALUE")
        if method not in LEARNERS:
            raise ACILError(f"--method-settings: unknown method {method!r}; choose from "
                            f"{', '.join(LEARNERS)}")
        settings = parse_settings([pair], "--method-settings")
        get_learner(method).check_settings(settings)
        out.setdefault(method, {}).update(settings)
    return out


def add_compare_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``compare`` on an ``argparse`` subparsers object; returns its parser."""
    p = subparsers.add_parser(
        "compare", help="run the baselines grid (tasks x methods x data x seeds) and render "
        "the paper's table",
        description="Train every (task, method, data, seed) run not finished yet under --out, "
        "then write table.md / table.csv / results.csv and plots/ from all stored results.")
    p.add_argument("--tasks", type=_csv, default=["M+B"], help="comma list of task labels "
                   "or ids (default M+B)")
    p.add_argument("--methods", type=_csv, default=["bc", "gail", "gaifo", "airl", "bco"],
                   help="comma list of bc,gail,gaifo,airl,bco,sail,opolo,cfil_s,cfil_sa,difo,"
                   "dtwil (dtwil = bc on the surrogate data)")
    p.add_argument("--data", type=_csv, default=["original"],
                   help="comma list of original,surrogate")
    p.add_argument("--seeds", type=int, default=3, help="number of seeds (0..N-1)")
    p.add_argument("--seed-offset", type=int, default=0, help="first seed")
    p.add_argument("--out", default="runs/compare", help="output folder (resumed)")
    p.add_argument("--workers", type=int, default=max(1, min(4, (os.cpu_count() or 2) // 2)),
                   help="local processes (1: in this process)")
    p.add_argument("--backend", choices=["local", "ray"], default="local",
                   help="local process pool (default) or a Ray cluster (pip install "
                   "'acil[ray]')")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (default: "
                   "start or join a local one)")
    p.add_argument("--steps", type=int, default=50_000, help="env-step cap of the online "
                   "learners (paper: 50000)")
    p.add_argument("--eval-every", type=int, default=5_000, help="env steps between "
                   "evaluations")
    p.add_argument("--eval-episodes", type=int, default=5, help="episodes per periodic "
                   "evaluation")
    p.add_argument("--final-episodes", type=int, default=20, help="episodes of the final "
                   "evaluation of the best checkpoint")
    p.add_argument("--bc-epochs", type=int, default=50)
    p.add_argument("--bc-eval-every", type=int, default=5, help="BC epochs between "
                   "evaluations")
    p.add_argument("--generator", choices=["ppo", "sac"], default="ppo",
                   help="SB3 generator of GAIL, GAIfO and AIRL")
    p.add_argument("--method-settings", action="append", metavar="METHOD:KEY=VALUE",
                   help="a learner setting, e.g. gail:gen_algo=sac or "
                   "'sail:gen_kwargs={\"n_steps\": 2048}' (repeatable; values are JSON, bare "
                   "words strings; overrides --generator)")
    p.add_argument("--surrogate-dir", default=None, help="folder holding the DTWIL surrogate "
                   "datasets, one per task (<dir>/M-B/surrogate.hdf5, <dir>/M+B, ...)")
    p.add_argument("--surrogate", action="append", metavar="LABEL=PATH",
                   help="surrogate dataset of one task (repeatable)")
    p.add_argument("--expert", action="append", metavar="LABEL=PATH",
                   help="expert dataset of one task (repeatable; default the acil/*-expert-v0 "
                   "of its base env)")
    p.add_argument("--log-formats", type=_csv, default=["csv", "tensorboard"])
    p.add_argument("--table-only", action="store_true", help="only render the table and "
                   "plots from stored results")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=cmd_compare)
    return p


def config_from_args(args: argparse.Namespace):
    """The :class:`~acil.compare.CompareConfig` of parsed ``compare`` args."""
    from acil.compare import CompareConfig

    if args.seeds < 1:
        raise ACILError(f"--seeds must be >= 1, got {args.seeds}")
    return CompareConfig(
        tasks=args.tasks, methods=args.methods, data=args.data,
        seeds=list(range(args.seed_offset, args.seed_offset + args.seeds)), out=args.out,
        total_timesteps=args.steps, eval_every=args.eval_every,
        eval_episodes=args.eval_episodes, final_episodes=args.final_episodes,
        bc_epochs=args.bc_epochs, bc_eval_every=args.bc_eval_every, generator=args.generator,
        experts=_mapping(args.expert, "--expert"),
        surrogates=_mapping(args.surrogate, "--surrogate"),
        surrogate_dir=args.surrogate_dir, workers=args.workers, backend=args.backend,
        ray_address=args.ray_address, log_formats=args.log_formats,
        method_kwargs=method_settings(args.method_settings),
    )


def cmd_compare(args: argparse.Namespace) -> int:
    """Run the grid (unless ``--table-only``) and write the report; returns the exit code."""
    from acil.compare import run_grid, write_report

    config = config_from_args(args)
    failed = busy = 0
    if not args.table_only:
        statuses = run_grid(config)
        failed = sum(s["status"] == "failed" for s in statuses)
        busy = sum(s["status"] == "busy" for s in statuses)
    report = write_report(config.out, tasks=config.tasks, plots=not args.no_plots)
    print(report["markdown"])
    print(f"table: {report['table_md']}; plots: {', '.join(report['plots']) or '-'}")
    if failed:
        print(f"{failed} run(s) failed; see error.txt in their folders; rerun to retry them")
    if busy:
        print(f"{busy} run(s) left to the other processes running them; rerun once they stop")
    return 1 if failed or busy else 0
