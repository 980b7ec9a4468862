"""Where a DTWIL run's time goes: one real run, timed by phase.

    python benchmarks/dtwil_run.py --task T --preset P --budget N [--seed S] [--out DIR]
        [--planner KEY=VALUE ...] [--model KEY=VALUE ...] [--threads 1] [--json PATH]

Runs the real pipeline, :func:`surrogate.dtwil.generate_surrogates` with
``make_config(task, preset, budget=N, seed=S, planner=..., model=...)`` on the task's shipped
expert demos, loaded as ``acil surrogate`` loads them (``acil.cli._load_experts``), in the
real constrained env (``gym.make`` of the task id, Gymnasium's checkers on), checkpointing
and TensorBoard logging included. :data:`surrogate.profiling.TIMER` is switched on for the
run; the phases it reports are exclusive (a nested phase stops its parent's clock), and
"other" is the wall clock less all of them, so the rows add up to the wall clock:

* planning: model calls (the ensemble's fast predictor in the rollout), DTW (normalising the
  predicted states and the batched DTW objective), CEM bookkeeping (sampling, sorting, elites,
  mean/variance update), constraint handling in two parts: rejection sampling (the feasibility
  checks of the samples at their predicted states and the redraws) and the exact projection
  (of what stays infeasible after the redraws, of ERC's expert action, and the executed
  action's re-projection; for a box constraint the samples are drawn inside the box and only
  this part is left), termination and fall-risk costs, the rest of the
  objective (the rollout loop, ERC's blend, cost sums), the rest of the controller (target
  segment, warm-start shift, progression) and building one controller per episode;
* model fitting (the ensemble's retraining on every transition so far, data concatenation
  included) and fall-risk fitting;
* env: ``env.step`` (the simulator plus the constraint wrapper's feasibility check and
  projection), ``env.reset``, building the env;
* scoring (each finished episode's feasibility check and DTW to its demo), checkpoint files,
  TensorBoard scalars; other.

Also printed and stored: env steps per second, the constraint's sample counts (checked,
redrawn by rejection sampling, projected), the model calls' achieved GFLOP/s against a large
float32 matmul timed in the same process after the run, one row per alignment episode (model
data size, fit seconds and epochs, planning and env seconds per step, checkpoint seconds:
what grows with data), and an extrapolation to a 50K-step run. ``--json PATH`` writes all of it
with the config, the git commit, the library versions and the load average before and after.

One torch thread by default (``--threads``); run it with ``OMP_NUM_THREADS=1`` as well.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(REPO))

from acgym.errors import ACILError  # noqa: E402

#: Table rows: (phase name, label), in print order; "other" is computed.
PHASES: tuple[tuple[str, str], ...] = (
    ("planning/model", "planning: model calls"),
    ("planning/dtw", "planning: DTW"),
    ("planning/cem", "planning: CEM bookkeeping"),
    ("planning/constraint", "planning: rejection sampling"),
    ("planning/projection", "planning: exact projection"),
    ("planning/termination", "planning: termination / fall risk"),
    ("planning/objective", "planning: rest of the objective"),
    ("planning/controller", "planning: rest of the controller"),
    ("planning/setup", "planning: controller setup"),
    ("fit/model", "model fitting"),
    ("fit/fall_risk", "fall-risk fitting"),
    ("env/step", "env: step (sim + wrapper)"),
    ("env/reset", "env: reset"),
    ("env/make", "env: build"),
    ("scoring", "episode scoring"),
    ("checkpoint/files", "checkpoint files"),
    ("checkpoint/tensorboard", "TensorBoard"),
)
#: Phases whose cost is paid per env step; per episode; once; and those that grow with data.
PER_STEP = ("planning/model", "planning/dtw", "planning/cem", "planning/constraint",
            "planning/projection", "planning/termination", "planning/objective",
            "planning/controller", "env/step")
PER_EPISODE = ("planning/setup", "env/reset", "scoring", "checkpoint/tensorboard")
ONCE = ("env/make",)
GROWING = ("fit/model", "fit/fall_risk", "checkpoint/files")
TARGET_STEPS = 50_000


# ---------------------------------------------------------------------- input
def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, help="task id or label, e.g. H+M")
    parser.add_argument("--preset", required=True, help="make_config profile: quick, medium, "
                        "paper")
    parser.add_argument("--budget", type=int, required=True, help="env steps of the run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="checkpoint folder (default: a temporary "
                        "one, removed afterwards); must not hold a checkpoint")
    parser.add_argument("--planner", action="append", metavar="KEY=VALUE",
                        help="PlannerConfig override, as acil surrogate --planner")
    parser.add_argument("--model", action="append", metavar="KEY=VALUE",
                        help="ModelConfig override, as acil surrogate --model")
    parser.add_argument("--n-experts", type=int, default=None,
                        help="use the first N shipped demos (default: all, as acil surrogate)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--json", default=None, metavar="PATH", help="write the record here")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser.parse_args(argv)


def build_config(args: argparse.Namespace):
    """The run's :class:`~surrogate.dtwil.DTWILConfig`; every bad input raises ACILError
    here, before anything is loaded or run."""
    from acgym.tasks import get_task
    from acil.settings import parse_settings
    from surrogate.dtwil import PROFILES, make_config

    get_task(args.task)
    if args.preset not in PROFILES:
        raise ACILError(f"unknown preset {args.preset!r}; choose from {sorted(PROFILES)}")
    if args.budget < 1:
        raise ACILError(f"--budget must be at least 1 env step, got {args.budget}")
    if args.threads < 1:
        raise ACILError(f"--threads must be at least 1, got {args.threads}")
    if args.n_experts is not None and args.n_experts < 1:
        raise ACILError(f"--n-experts must be at least 1, got {args.n_experts}")
    if args.out is not None and (Path(args.out) / "state.json").exists():
        raise ACILError(f"{args.out} already holds a DTWIL checkpoint; a benchmark starts "
                        "fresh: choose an empty folder")
    return make_config(args.task, args.preset, budget=args.budget, seed=args.seed,
                       device=args.device, planner=parse_settings(args.planner, "--planner"),
                       model=parse_settings(args.model, "--model"))


# ---------------------------------------------------------------------- record
def _git() -> dict:
    def run(*cmd):
        out = subprocess.run(["git", *cmd], cwd=REPO, capture_output=True, text=True)
        return out.stdout.strip() if out.returncode == 0 else None

    status = run("status", "--porcelain")
    return {"commit": run("rev-parse", "HEAD"),
            "dirty": None if status is None else bool(status)}


def _versions() -> dict:
    import gymnasium
    import mujoco
    import numba
    import numpy
    import torch

    out = {"python": platform.python_version(), "torch": torch.__version__,
           "numpy": numpy.__version__, "gymnasium": gymnasium.__version__,
           "mujoco": mujoco.__version__, "numba": numba.__version__}
    if "robosuite" in sys.modules:
        out["robosuite"] = sys.modules["robosuite"].__version__
    return out


def _matmul_gflops(repeats: int = 5, n: int = 2048) -> float:
    """Median throughput of an ``n x n`` float32 matmul in this process (GFLOP/s)."""
    import torch

    a = torch.randn(n, n)
    torch.mm(a, a)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        torch.mm(a, a)
        times.append(time.perf_counter() - t0)
    return 2 * n**3 / sorted(times)[len(times) // 2] / 1e9


def model_flops_per_call(config, obs_dim: int, act_dim: int) -> int:
    """Multiply-add FLOPs of one TS-inf model call: ``population`` particles through the
    ensemble's layers (biases, activations and sampling not counted)."""
    m, h = config.model, config.model.hidden
    per_particle = (obs_dim + act_dim) * h + (m.n_layers - 1) * h * h + h * 2 * obs_dim
    return 2 * per_particle * config.planner.population


def episode_rows(events: list[dict], config, expert_steps: list[int]) -> list[dict]:
    """Per alignment episode: its phase seconds (differences of the timer's snapshots), what
    they grow with, and whether the budget cut it short."""
    rows, before = [], {}
    for ev in events:
        own_cap = math.ceil(config.episode_cap * expert_steps[ev["expert"]])
        now = ev["seconds"]
        delta = {k: now.get(k, 0.0) - before.get(k, 0.0) for k in now}
        before = now
        steps = max(ev["steps"], 1)
        planning = sum(v for k, v in delta.items() if k in PER_STEP and k.startswith("planning"))
        rows.append({
            "iteration": ev["iteration"], "expert": ev["expert"], "steps": ev["steps"],
            "end": ev["end"], "transitions": ev["transitions"],
            "cut_by_budget": ev["end"] == "cap" and ev["steps"] < own_cap,
            "rollout_transitions": ev["rollout_transitions"], "fit_epochs": ev["fit_epochs"],
            "fit_seconds": delta.get("fit/model", 0.0),
            "fall_risk_seconds": delta.get("fit/fall_risk", 0.0),
            "fall_risk_fitted": ev["fall_risk"],
            "plan_seconds_per_step": planning / steps,
            "model_seconds_per_step": delta.get("planning/model", 0.0) / steps,
            "constraint_seconds_per_step": (delta.get("planning/constraint", 0.0)
                                            + delta.get("planning/projection", 0.0)) / steps,
            "env_seconds_per_step": delta.get("env/step", 0.0) / steps,
            "checkpoint_seconds": delta.get("checkpoint/files", 0.0),
            "phase_seconds": delta,
        })
    return rows


def extrapolate(record: dict, rows: list[dict], target: int = TARGET_STEPS,
                episode_steps: float | None = None) -> dict:
    """Cost of a ``target``-step run with the same settings, from this run's measurements.

    Per-step phases scale with the steps; per-episode ones with the number of episodes
    (``target`` over this run's mean episode length, leaving out an episode the budget cut
    short unless every one was); building the env is paid once; model
    fitting, fall-risk fitting and checkpoint files are taken as proportional to the data
    they handle (fit: the model's training transitions before the episode; checkpoint: the
    rollout transitions written after it), with the ratio of their sums in this run. "other"
    scales with the steps. Early stopping makes the fit's epochs vary, so its share is the
    roughest. ``episode_steps`` replaces the measured mean episode length (e.g. the demos'
    length, for a run whose first episodes end early, as Hopper's falls do).
    """
    phases = record["phases"]
    steps = record["env_steps"]
    n_episodes_here = len(rows)
    whole = [r["steps"] for r in rows if not r["cut_by_budget"]] or [r["steps"] for r in rows]
    mean_len = sum(whole) / max(len(whole), 1) if episode_steps is None else episode_steps
    episodes = math.ceil(target / mean_len)
    expert_transitions = rows[0]["transitions"] if rows else 0
    data_before = [expert_transitions + k * mean_len for k in range(episodes)]
    rollouts_after = [(k + 1) * mean_len for k in range(episodes)]
    out: dict[str, float] = {}
    for name, _ in PHASES:
        s = phases.get(name, {}).get("seconds", 0.0)
        if name in PER_STEP:
            out[name] = s / steps * target
        elif name in PER_EPISODE:
            out[name] = s / max(n_episodes_here, 1) * episodes
        elif name in ONCE:
            out[name] = s
        elif name == "checkpoint/files":
            ratio = s / max(sum(r["rollout_transitions"] for r in rows), 1)
            out[name] = ratio * sum(rollouts_after)
        else:  # fits: proportional to the training data
            key = "fit_seconds" if name == "fit/model" else "fall_risk_seconds"
            used = [r for r in rows if name == "fit/model" or r["fall_risk_fitted"]]
            ratio = sum(r[key] for r in used) / max(sum(r["transitions"] for r in used), 1)
            out[name] = ratio * sum(data_before) if used else 0.0
    out["other"] = phases["other"]["seconds"] / steps * target
    total = sum(out.values())
    return {"env_steps": target, "episodes": episodes, "mean_episode_steps": mean_len,
            "seconds": out, "total_seconds": total, "total_hours": total / 3600,
            "planning_hours": sum(v for k, v in out.items() if k.startswith("planning")) / 3600,
            "fit_hours": (out["fit/model"] + out["fit/fall_risk"]) / 3600,
            "growing_share": sum(out[k] for k in GROWING) / total if total else 0.0}


# ---------------------------------------------------------------------- run
def run(args: argparse.Namespace) -> dict:
    """Run the benchmark described by ``args``; returns the record (also ``--json``)."""
    config = build_config(args)  # bad input stops here, before any work
    import numpy as np
    import torch

    from acgym.tasks import get_task
    from acil.cli import _load_experts
    from surrogate.dtwil import generate_surrogates
    from surrogate.profiling import profile

    torch.set_num_threads(args.threads)
    spec = get_task(args.task)
    load_start = os.getloadavg()
    git = _git()  # the code as it was when the run started
    t0 = time.perf_counter()
    experts = _load_experts(None, args.task, args.n_experts)
    setup = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="dtwil_run_") as tmp:
        out = Path(args.out) if args.out else Path(tmp) / "run"
        with profile() as timer:
            t0 = time.perf_counter()
            result = generate_surrogates(config, experts, out, progress=not args.no_progress,
                                         log=lambda msg: print(msg, file=sys.stderr))
            wall = time.perf_counter() - t0
    load_end = os.getloadavg()
    phases = {name: {"seconds": timer.seconds.get(name, 0.0), "calls": timer.calls.get(name, 0)}
              for name, _ in PHASES}
    unknown = sorted(set(timer.seconds) - set(phases))
    for name in unknown:  # phases added to the library later still add up
        phases[name] = {"seconds": timer.seconds[name], "calls": timer.calls[name]}
    phases["other"] = {"seconds": wall - timer.total(), "calls": 0}
    for p in phases.values():
        p["share"] = p["seconds"] / wall
    env_steps = result.state.env_steps
    obs_dim, act_dim = len(experts[0].obs[0]), len(experts[0].acts[0])
    flops = model_flops_per_call(config, obs_dim, act_dim)
    model = phases["planning/model"]
    gflops_ref = _matmul_gflops()
    achieved = flops * model["calls"] / model["seconds"] / 1e9 if model["seconds"] else 0.0
    record = {
        "task": spec.label, "task_id": spec.id, "preset": args.preset, "budget": args.budget,
        "seed": args.seed, "n_experts": len(experts),
        "expert_steps": [len(t.acts) for t in experts],
        "config": asdict(config),
        "threads": torch.get_num_threads(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                    "load_avg_before": list(load_start), "load_avg_after": list(load_end)},
        "git": git, "versions": _versions(),
        "setup_seconds": setup, "wall_seconds": wall, "env_steps": env_steps,
        "episodes": len(result.state.history),
        "steps_per_second": env_steps / wall,
        "phases": phases,
        "planning_seconds": sum(p["seconds"] for k, p in phases.items()
                                if k.startswith("planning")),
        "counters": dict(timer.counters),
        "model_calls": {"calls": model["calls"], "calls_per_step": model["calls"] / env_steps,
                        "seconds_per_call": model["seconds"] / max(model["calls"], 1),
                        "flops_per_call": flops, "achieved_gflops": achieved,
                        "reference_matmul_gflops": gflops_ref,
                        "fraction_of_matmul_rate": achieved / gflops_ref},
        "best_dtw": [None if not np.isfinite(v) else float(v) for v in result.best_dtw],
    }
    rows = episode_rows(timer.events, config, record["expert_steps"])
    record["episode_rows"] = rows
    record["extrapolation"] = extrapolate(record, rows)
    record["extrapolation_demo_length"] = extrapolate(
        record, rows, episode_steps=float(np.mean(record["expert_steps"])))
    return record


# ---------------------------------------------------------------------- report
def format_report(record: dict) -> str:
    """The record as the tables this script prints."""
    wall = record["wall_seconds"]
    lines = [f"DTWIL {record['task']} preset {record['preset']}, budget {record['budget']}, "
             f"seed {record['seed']}, {record['threads']} torch thread(s); "
             f"{record['episodes']} episodes, {record['env_steps']} env steps in "
             f"{wall:.1f} s: {record['steps_per_second']:.2f} env steps/s",
             "", f"{'phase':36s} {'seconds':>9s} {'share':>7s} {'calls':>9s} {'ms/call':>9s}"]
    zero = {"seconds": 0.0, "calls": 0, "share": 0.0}
    rows = [(label, record["phases"].get(name, zero)) for name, label in PHASES]
    rows += [(name, p) for name, p in record["phases"].items()
             if name not in dict(PHASES) and name != "other"]
    rows.append(("other (remainder)", record["phases"]["other"]))
    for label, p in rows:
        per = f"{p['seconds'] / p['calls'] * 1e3:9.3f}" if p["calls"] else " " * 9
        lines.append(f"{label:36s} {p['seconds']:9.2f} {p['share'] * 100:6.1f}% "
                     f"{p['calls']:9d} {per}")
    lines.append(f"{'planning, all parts':36s} {record['planning_seconds']:9.2f} "
                 f"{record['planning_seconds'] / wall * 100:6.1f}%")
    lines.append(f"{'wall clock':36s} {wall:9.2f} {100.0:6.1f}%")
    c, m = record["counters"], record["model_calls"]
    if c:
        lines.append("constraint samples: " + ", ".join(f"{k.split('/')[-1]} {v}"
                                                         for k, v in sorted(c.items())))
    lines.append(f"model calls: {m['calls_per_step']:.0f} per env step, "
                 f"{m['seconds_per_call'] * 1e3:.3f} ms each, {m['achieved_gflops']:.1f} "
                 f"GFLOP/s = {m['fraction_of_matmul_rate'] * 100:.0f} % of a large matmul "
                 f"({m['reference_matmul_gflops']:.0f} GFLOP/s)")
    lines += ["", "per alignment episode (what grows with data):",
              f"{'ep':>3s} {'demo':>4s} {'steps':>6s} {'end':>16s} {'data':>7s} {'fit s':>7s} "
              f"{'epochs':>6s} {'risk s':>7s} {'plan s/step':>11s} {'env s/step':>10s} "
              f"{'ckpt s':>7s}"]
    for r in record["episode_rows"]:
        end = "budget" if r["cut_by_budget"] else r["end"]
        lines.append(f"{r['iteration']:3d} {r['expert']:4d} {r['steps']:6d} {end:>16s} "
                     f"{r['transitions']:7d} {r['fit_seconds']:7.2f} {r['fit_epochs']:6d} "
                     f"{r['fall_risk_seconds']:7.2f} {r['plan_seconds_per_step']:11.4f} "
                     f"{r['env_seconds_per_step']:10.4f} {r['checkpoint_seconds']:7.3f}")
    x = record["extrapolation"]
    lines += ["", f"extrapolated to {x['env_steps']} env steps ({x['episodes']} episodes of "
              f"{x['mean_episode_steps']:.0f} steps): {x['total_hours']:.2f} h, of which "
              f"planning {x['planning_hours']:.2f} h, fitting {x['fit_hours']:.2f} h; "
              f"{x['growing_share'] * 100:.0f} % in the parts that grow with data"]
    x = record.get("extrapolation_demo_length")
    if x is not None:
        lines.append(f"with episodes as long as the demos ({x['mean_episode_steps']:.0f} steps, "
                     f"{x['episodes']} episodes): {x['total_hours']:.2f} h, of which planning "
                     f"{x['planning_hours']:.2f} h, fitting {x['fit_hours']:.2f} h")
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    try:
        record = run(args)
    except ACILError as exc:
        print(f"dtwil_run.py: error: {exc}", file=sys.stderr)
        return 2
    prefix = "OMP_NUM_THREADS=1 " if os.environ.get("OMP_NUM_THREADS") == "1" else ""
    record = {"command": prefix + "python benchmarks/dtwil_run.py "
              + " ".join(shlex.quote(a) for a in argv), **record}
    print(format_report(record))
    if args.json:
        import json

        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
