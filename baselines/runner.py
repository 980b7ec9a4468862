"""The comparison grid: tasks x methods x data x seeds, resumable, with the paper's table.

Each run lives in ``<out>/runs/<task>/<method>/<data>/seed<k>/`` (``task`` with ``+`` written
``-``): the learner's ``progress.csv`` and TensorBoard events, ``evals.csv`` (the learning
curve), ``best_model.zip`` (SB3 save of the best checkpoint), and ``result.json``, written
atomically when the run has finished. A restarted grid skips every run whose ``result.json``
exists; a failed run leaves ``error.txt`` and is retried next time.

The reported numbers of a run are those of its best checkpoint (by the periodic evaluation's
score), re-evaluated on ``final_episodes`` fresh random initial states (reset seeds
``FINAL_SEED_OFFSET + 1000 * seed + k``, disjoint from the training and periodic-evaluation
seeds). ``d_dtw`` is always measured against the task's *original* expert demonstrations,
whatever the training data, so every method is scored alike.

Methods: ``bc``, ``gail``, ``gaifo``, ``airl``, ``bco``, ``sail``, ``opolo``, ``cfil_s``,
``cfil_sa``, ``difo`` (:data:`WAVE2_LEARNERS`), and ``dtwil``, which *is* ``bc`` trained
on the DTWIL surrogate data (so ``dtwil`` always uses ``data="surrogate"`` and shares its run
with ``bc``/``surrogate``; the table says so).

Example:
    >>> from baselines.runner import CompareConfig, run_grid, write_report
    >>> cfg = CompareConfig(tasks=["M+B"], methods=["bc", "gail"], data=["original"],
    ...                     seeds=[0, 1, 2], out="runs/compare")     # doctest: +SKIP
    >>> run_grid(cfg)                                                 # doctest: +SKIP
    >>> write_report(cfg.out)                                         # doctest: +SKIP
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
import time
import traceback
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from acgym.errors import ACILError, DatasetError

METHODS = ("bc", "gail", "gaifo", "airl", "bco", "dtwil", "sail", "opolo", "cfil_s", "cfil_sa",
           "difo")
#: The second wave of learners (``docs/baselines_wave2.md``): method -> (module, class, kwargs).
WAVE2_LEARNERS = {"sail": ("baselines.sail", "SAIL", {}),
                  "opolo": ("baselines.opolo", "OPOLO", {}),
                  "cfil_s": ("baselines.cfil", "CFIL", {"inputs": "s"}),
                  "cfil_sa": ("baselines.cfil", "CFIL", {"inputs": "sa"}),
                  "difo": ("baselines.difo", "DIFO", {})}
DATA_KINDS = ("original", "surrogate")
#: Display names (rows of the table), in the table's order.
METHOD_NAMES = {"bc": "BC", "bco": "BCO", "gail": "GAIL", "gaifo": "GAIfO", "airl": "AIRL",
                "dtwil": "DTWIL (BC on surrogate)", "sail": "SAIL", "opolo": "OPOLO",
                "cfil_s": "CFIL-s", "cfil_sa": "CFIL-sa", "difo": "DIFO"}
#: Expert dataset of each base env (the "original" data and the ``d_dtw`` reference).
EXPERT_DATASETS = {"ACIL/Maze2d-v0": "acil/maze2d-expert-v0",
                   "ACIL/Hopper-v0": "acil/hopper-expert-v0",
                   "ACIL/HalfCheetah-v0": "acil/halfcheetah-expert-v0",
                   "ACIL/Wipe-v0": "acil/wipe-expert-v0"}
FINAL_SEED_OFFSET = 20_000
RESULT_FILE = "result.json"


@dataclass
class CompareConfig:
    """Everything a grid needs (also the per-run configuration, stored in ``result.json``).

    Attributes:
        tasks: task labels or ids.
        methods: names from :data:`METHODS`.
        data: names from :data:`DATA_KINDS`.
        seeds: learner seeds.
        out: output folder.
        total_timesteps: env-step cap of the online learners (paper: 50K).
        eval_every: env steps between periodic evaluations (online learners).
        eval_episodes: episodes per periodic evaluation.
        final_episodes: episodes of the final evaluation of the best checkpoint.
        bc_epochs: BC epochs (BC and DTWIL).
        bc_eval_every: BC epochs between periodic evaluations.
        generator: ``"ppo"`` or ``"sac"`` (GAIL, GAIfO, AIRL).
        experts: task label -> expert dataset (id or path), overriding
            :data:`EXPERT_DATASETS`.
        surrogates: task label -> surrogate dataset path.
        surrogate_dir: folder searched for surrogate datasets (see :func:`find_surrogate`).
        workers: processes of the local pool (1: run in this process).
        backend: ``"local"`` or ``"ray"``.
        ray_address: Ray cluster address (None: start or join a local one).
        log_formats: SB3 logger formats of each run.
        method_kwargs: method name -> extra constructor kwargs for its learner.
    """

    tasks: Sequence[str] = ("M+B",)
    methods: Sequence[str] = ("bc",)
    data: Sequence[str] = ("original",)
    seeds: Sequence[int] = (0, 1, 2)
    out: str = "runs/compare"
    total_timesteps: int = 50_000
    eval_every: int = 5_000
    eval_episodes: int = 5
    final_episodes: int = 20
    bc_epochs: int = 50
    bc_eval_every: int = 5
    generator: str = "ppo"
    experts: Mapping[str, str] = field(default_factory=dict)
    surrogates: Mapping[str, str] = field(default_factory=dict)
    surrogate_dir: str | None = None
    workers: int = 1
    backend: str = "local"
    ray_address: str | None = None
    log_formats: Sequence[str] = ("csv", "tensorboard")
    method_kwargs: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        import acgym

        self.tasks = [acgym.get_task(t).label for t in self.tasks]
        for m in self.methods:
            if m not in METHODS:
                raise ACILError(f"unknown method {m!r}; choose from {', '.join(METHODS)}")
        for k in self.data:
            if k not in DATA_KINDS:
                raise ACILError(f"unknown data {k!r}; choose from {', '.join(DATA_KINDS)}")
        if self.backend not in ("local", "ray"):
            raise ACILError(f"unknown backend {self.backend!r}; use 'local' or 'ray'")
        if int(self.workers) < 1:
            raise ACILError(f"workers must be >= 1, got {self.workers}")
        if not self.seeds:
            raise ACILError("no seeds given")
        if self.generator not in ("ppo", "sac"):
            raise ACILError(f"unknown generator {self.generator!r}; use 'ppo' or 'sac'")


@dataclass(frozen=True)
class RunSpec:
    """One cell-seed of the grid. ``method`` is the learner (``dtwil`` maps to ``bc``)."""

    task: str
    method: str
    data: str
    seed: int

    @property
    def folder(self) -> str:
        """Relative run folder ``runs/<task>/<method>/<data>/seed<k>``."""
        return f"runs/{self.task.replace('+', '-')}/{self.method}/{self.data}/seed{self.seed}"


def grid(config: CompareConfig) -> list[RunSpec]:
    """The distinct runs of ``config`` (``dtwil`` becomes ``bc`` on surrogate data)."""
    runs: list[RunSpec] = []
    for task in config.tasks:
        for method in config.methods:
            kinds = ["surrogate"] if method == "dtwil" else list(config.data)
            learner = "bc" if method == "dtwil" else method
            for kind in kinds:
                for seed in config.seeds:
                    spec = RunSpec(task, learner, kind, int(seed))
                    if spec not in runs:
                        runs.append(spec)
    return runs


# --------------------------------------------------------------------------- data
def _slugs(label: str) -> list[str]:
    import acgym

    spec = acgym.get_task(label)
    tail = spec.id.split("/")[-1]
    names = [spec.label, spec.label.replace("+", "-"), spec.label.replace("+", "_"), tail,
             tail.lower(), tail.lower().replace("-v0", ""), spec.label.replace("+", "").lower()]
    return list(dict.fromkeys(names))


def find_surrogate(label: str, surrogates: Mapping[str, str] | None = None,
                   surrogate_dir: str | os.PathLike | None = None) -> str:
    """Path of the surrogate dataset of task ``label``.

    Looked up first in ``surrogates`` (label or id -> path), then under ``surrogate_dir`` as
    ``<dir>/<name>``, ``<dir>/<name>/surrogate.hdf5`` or ``<dir>/<name>.hdf5`` with ``name`` the
    label (``M+B``, ``M-B``, ``M_B``) or the id's name (``Maze2d-MB-v0``, lower case too);
    ``acil surrogate --task M+B --out <dir>/M-B`` writes the second form.

    Raises:
        DatasetError: nothing found; the message lists every place tried.
    """
    import acgym

    spec = acgym.get_task(label)
    for key, path in (surrogates or {}).items():
        if acgym.get_task(key).id == spec.id:
            if not os.path.exists(path):
                raise DatasetError(f"surrogate dataset of {spec.label} not found at {path!r} "
                                   "(given with --surrogate)")
            return os.fspath(path)
    tried = []
    if surrogate_dir is not None:
        root = Path(surrogate_dir)
        for name in _slugs(spec.label):
            for cand in (root / name / "surrogate.hdf5", root / name, root / f"{name}.hdf5"):
                tried.append(str(cand))
                if cand.exists():
                    return str(cand)
    where = ("tried: " + ", ".join(tried)) if tried else "no --surrogate-dir was given"
    raise DatasetError(
        f"no DTWIL surrogate dataset for task {spec.label} ({spec.id}); {where}. Make one with "
        f"`acil surrogate --task {spec.label} --out <dir>/{spec.label.replace('+', '-')}` and "
        "pass --surrogate-dir <dir>, or pass --surrogate "
        f"{spec.label}=PATH"
    )


def expert_source(label: str, experts: Mapping[str, str] | None = None) -> str:
    """The expert dataset (id or path) of task ``label``."""
    import acgym

    spec = acgym.get_task(label)
    for key, path in (experts or {}).items():
        if acgym.get_task(key).id == spec.id:
            return os.fspath(path)
    return EXPERT_DATASETS[spec.base_id]


def load_data(spec: RunSpec, config: CompareConfig):
    """``(training demos, original expert demos)`` of a run, as ``Dataset`` objects.

    Raises:
        DatasetError: a dataset is missing or is not for this task.
    """
    import acgym
    import acgym.datasets as d

    task = acgym.get_task(spec.task)
    src = expert_source(spec.task, config.experts)
    try:
        experts = d.load(src)
    except DatasetError as exc:
        raise DatasetError(
            f"expert dataset {src!r} of task {task.label} is missing ({exc}); collect it "
            "(`acil experts collect ...`) or pass --expert LABEL=PATH"
        ) from exc
    if spec.data == "original":
        return experts, experts
    path = find_surrogate(spec.task, config.surrogates, config.surrogate_dir)
    train = d.load(path)
    meta_task = getattr(train.metadata, "task", None)
    if meta_task is not None and acgym.get_task(meta_task).id != task.id:
        raise DatasetError(
            f"surrogate dataset {path!r} is for task {meta_task}, not {task.label}; pass the "
            "right one"
        )
    return train, experts


def check_data(config: CompareConfig) -> None:
    """Fail early (before any run) if a dataset of the grid is missing.

    Raises:
        DatasetError: naming the first missing dataset and how to make it.
    """
    seen = set()
    for spec in grid(config):
        key = (spec.task, spec.data)
        if key not in seen:
            seen.add(key)
            load_data(spec, config)


# --------------------------------------------------------------------------- one run
def _write_json_atomic(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".result-", suffix=".json")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=1, default=float)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def _train_bc(spec: RunSpec, config: CompareConfig, train, experts, run_dir: Path):
    from baselines.bc import BC
    from baselines.protocol import EvalTracker, make_logger

    logger = make_logger(run_dir, config.log_formats)
    kwargs = dict(config.method_kwargs.get("bc", {}))
    bc = BC(train.observation_space, train.action_space, train, seed=spec.seed, logger=logger,
            **kwargs)
    tracker = EvalTracker(spec.task, experts, n_episodes=config.eval_episodes, seed=spec.seed,
                          log_dir=run_dir, logger=logger, save_best=bc.save)
    done = 0
    while done < config.bc_epochs:
        n = min(config.bc_eval_every, config.bc_epochs - done)
        bc.train(n_epochs=n, log_every=10**9)
        done += n
        tracker.evaluate(bc.policy, done)
        logger.dump(bc.n_batches_trained)
    bc.save(run_dir / "final_model.zip")
    logger.close()
    return {"env_steps": 0, "epochs": done, "tracker": tracker,
            "load": lambda p: BC.load_policy(p, device="cpu")}


def _train_online(spec: RunSpec, config: CompareConfig, train, experts, run_dir: Path):
    from stable_baselines3 import PPO, SAC

    kwargs = dict(config.method_kwargs.get(spec.method, {}))
    common = dict(total_timesteps=config.total_timesteps, eval_episodes=config.eval_episodes,
                  expert_trajectories=experts, log_dir=run_dir, log_formats=config.log_formats,
                  seed=spec.seed)
    if spec.method == "bco":
        from baselines.bc import BC
        from baselines.bco import BCO

        learner = BCO(spec.task, train, **common, **kwargs)
        load = lambda p: BC.load_policy(p, device="cpu")  # noqa: E731
    elif spec.method in WAVE2_LEARNERS:
        import importlib

        module, name, extra = WAVE2_LEARNERS[spec.method]
        cls = getattr(importlib.import_module(module), name)
        learner = cls(spec.task, train, eval_every=config.eval_every, **common,
                      **{**extra, **kwargs})
        load = lambda p: cls.load_policy(p, device="cpu")  # noqa: E731
    else:
        from baselines.adversarial import AIRL, GAIL, GAIfO

        cls = {"gail": GAIL, "gaifo": GAIfO, "airl": AIRL}[spec.method]
        kwargs.setdefault("gen_algo", config.generator)
        learner = cls(spec.task, train, eval_every=config.eval_every, **common, **kwargs)
        algo_cls = SAC if kwargs["gen_algo"] == "sac" else PPO
        load = lambda p: algo_cls.load(p, device="cpu")  # noqa: E731
    learner.train()
    learner.close()
    return {"env_steps": int(learner.env_steps), "tracker": learner.tracker, "load": load}


def execute_run(spec: RunSpec, config: CompareConfig) -> dict[str, Any]:
    """Train one run, evaluate its best checkpoint, write ``result.json``; skip if present.

    Returns:
        ``{"status": "done" | "skipped" | "failed", "folder": ..., "error": ...}``.
    """
    import torch

    from baselines.evaluation import evaluate_policy

    torch.set_num_threads(1)
    run_dir = Path(config.out) / spec.folder
    result_path = run_dir / RESULT_FILE
    if result_path.exists():
        return {"status": "skipped", "folder": str(run_dir)}
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("evals.csv", "progress.csv", "error.txt"):
        if (run_dir / stale).exists():
            (run_dir / stale).unlink()
    t0 = time.time()
    try:
        train, experts = load_data(spec, config)
        trainer = _train_bc if spec.method == "bc" else _train_online
        out = trainer(spec, config, train, experts, run_dir)
        tracker = out["tracker"]
        policy = out["load"](str(run_dir / "best_model.zip"))
        final = evaluate_policy(policy, spec.task, n_episodes=config.final_episodes,
                                seed=FINAL_SEED_OFFSET + 1000 * spec.seed,
                                expert_trajectories=experts, normalizer=tracker.normalizer)
        payload = {
            "spec": asdict(spec),
            "config": {k: v for k, v in asdict(config).items()
                       if k not in ("tasks", "methods", "data", "seeds", "workers", "backend",
                                    "ray_address")},
            "train_data": str(getattr(train, "path", None) or getattr(train, "dataset_id", "")),
            "n_train_transitions": int(train.total_steps),
            "env_steps": out["env_steps"],
            "best_step": tracker.best_step,
            "best_eval": tracker.best,
            "final": final.summary(),
            "final_per_episode": {"returns": final.returns.tolist(),
                                  "successes": None if final.successes is None
                                  else final.successes.tolist(),
                                  "d_dtw": None if final.d_dtw is None else final.d_dtw.tolist(),
                                  "lengths": final.lengths.tolist()},
            "wall_time_s": time.time() - t0,
        }
        _write_json_atomic(result_path, payload)
        return {"status": "done", "folder": str(run_dir)}
    except Exception as exc:  # noqa: BLE001 - one failed run must not stop the grid
        (run_dir / "error.txt").write_text(traceback.format_exc())
        return {"status": "failed", "folder": str(run_dir), "error": f"{type(exc).__name__}: "
                f"{exc}"}


# --------------------------------------------------------------------------- the grid
def _execute_packed(args: tuple[RunSpec, CompareConfig]) -> dict[str, Any]:
    return execute_run(*args)


def run_grid(config: CompareConfig, progress: bool = True) -> list[dict[str, Any]]:
    """Run every unfinished run of the grid; returns one status dict per run (grid order).

    Raises:
        DatasetError: a dataset of the grid is missing (checked before anything runs).
        ACILError: ``backend="ray"`` without Ray installed.
    """
    check_data(config)
    specs = grid(config)
    todo = [s for s in specs if not (Path(config.out) / s.folder / RESULT_FILE).exists()]
    statuses = {s: {"status": "skipped", "folder": str(Path(config.out) / s.folder)}
                for s in specs if s not in todo}
    if progress:
        print(f"compare: {len(specs)} runs, {len(specs) - len(todo)} finished, "
              f"{len(todo)} to run ({config.backend}, {config.workers} workers)", flush=True)
    if todo:
        if config.backend == "ray":
            results = _run_ray(todo, config)
        elif config.workers == 1 or len(todo) == 1:
            results = []
            for spec in todo:
                results.append(execute_run(spec, config))
                if progress:
                    print(f"  {results[-1]['status']}: {spec.folder}", flush=True)
        else:
            results = _run_pool(todo, config, progress)
        statuses.update(zip(todo, results))
    out = [statuses[s] | {"run": asdict(s)} for s in specs]
    if progress:
        for r in out:
            if r["status"] == "failed":
                print(f"  failed: {r['folder']}: {r.get('error')}", flush=True)
    return out


def _run_pool(todo: list[RunSpec], config: CompareConfig, progress: bool) -> list[dict]:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(config.workers, len(todo)),
                             mp_context=ctx) as pool:
        futures = [pool.submit(_execute_packed, (s, config)) for s in todo]
        results = []
        for spec, fut in zip(todo, futures):
            results.append(fut.result())
            if progress:
                print(f"  {results[-1]['status']}: {spec.folder}", flush=True)
    return results


def _run_ray(todo: list[RunSpec], config: CompareConfig) -> list[dict]:
    try:
        import ray
    except ImportError as exc:
        raise ACILError(
            "--backend ray needs Ray, which is not installed; pip install 'acil[ray]' (or "
            "'ray>=2.9'), or use the default local backend"
        ) from exc
    if not ray.is_initialized():
        ray.init(address=config.ray_address, ignore_reinit_error=True)
    remote = ray.remote(num_cpus=1)(execute_run)
    return ray.get([remote.remote(s, config) for s in todo])


# --------------------------------------------------------------------------- results
def load_results(out: str | os.PathLike) -> list[dict[str, Any]]:
    """Every ``result.json`` under ``out/runs``."""
    root = Path(out) / "runs"
    results = []
    for path in sorted(root.glob(f"**/{RESULT_FILE}")):
        with open(path) as f:
            payload = json.load(f)
        payload["folder"] = str(path.parent)
        results.append(payload)
    return results


def _row_key(method: str, data: str) -> str:
    if method == "bc" and data == "surrogate":
        return "dtwil"
    return f"{method}:{data}"


def _row_label(key: str, kinds: set[str]) -> str:
    if key == "dtwil":
        return METHOD_NAMES["dtwil"]
    method, data = key.split(":")
    name = METHOD_NAMES[method]
    if method == "bc" and data == "original":
        return "BC (original, projected)"
    return f"{name} ({data})" if len(kinds) > 1 or data != "original" else name


def aggregate(results: Iterable[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """Mean and std over seeds: ``(row key, task) -> {score_mean, score_std, d_dtw_mean,
    d_dtw_std, n_seeds, metric}``; the per-seed values are the final-evaluation means."""
    cells: dict[tuple[str, str], dict[str, list[float]]] = {}
    metrics: dict[str, str] = {}
    for r in results:
        spec, final = r["spec"], r["final"]
        key = (_row_key(spec["method"], spec["data"]), spec["task"])
        c = cells.setdefault(key, {"score": [], "d_dtw": []})
        c["score"].append(float(final["score"]))
        c["d_dtw"].append(float(final.get("d_dtw_mean", math.nan)))
        metrics[spec["task"]] = "success" if not math.isnan(
            float(final.get("success_mean", math.nan))) else "return"
    out = {}
    for key, c in cells.items():
        s, dd = np.asarray(c["score"]), np.asarray(c["d_dtw"])
        out[key] = {"score_mean": float(np.mean(s)), "score_std": float(np.std(s)),
                    "d_dtw_mean": float(np.mean(dd)), "d_dtw_std": float(np.std(dd)),
                    "n_seeds": len(s), "metric": metrics[key[1]]}
    return out


def _fmt(mean: float, std: float, metric: str) -> str:
    if math.isnan(mean):
        return "-"
    digits = 2 if metric == "success" else 0 if abs(mean) >= 100 else 1
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def render_table(results: Sequence[dict[str, Any]], tasks: Sequence[str] | None = None
                 ) -> tuple[str, list[list[str]]]:
    """The paper's layout: a row per method (and data), per task a return (Maze2d: success
    rate) column and a ``d_DTW`` column, cells ``mean ± std`` over seeds.

    Returns:
        ``(markdown, csv_rows)``; ``csv_rows[0]`` is the header.
    """
    agg = aggregate(results)
    order = {"bc": 0, "bco": 1, "gail": 2, "gaifo": 3, "airl": 4, "opolo": 5, "cfil_s": 6,
             "cfil_sa": 7, "sail": 8, "difo": 9}
    task_order = ["M+B", "M+O", "H+B", "H+M", "HC+B", "HC+O", "W+B", "W+L2"]
    present = {t for _, t in agg}
    if tasks is None:
        tasks = sorted(present, key=lambda t: task_order.index(t) if t in task_order else 99)
    kinds = {k.split(":")[1] for k, _ in agg if k != "dtwil"}
    rows = sorted({k for k, _ in agg},
                  key=lambda k: (99, "") if k == "dtwil" else (order.get(k.split(":")[0], 50),
                                                              k.split(":")[1]))
    metric = {t: next((v["metric"] for (_, tt), v in agg.items() if tt == t), "return")
              for t in tasks}
    header = ["method"]
    for t in tasks:
        header += [f"{t} {'success' if metric[t] == 'success' else 'return'}", f"{t} d_DTW"]
    csv_rows = [header + ["seeds"]]
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for key in rows:
        cells, seeds = [_row_label(key, kinds)], set()
        for t in tasks:
            v = agg.get((key, t))
            if v is None:
                cells += ["-", "-"]
                continue
            seeds.add(v["n_seeds"])
            cells += [_fmt(v["score_mean"], v["score_std"], v["metric"]),
                      _fmt(v["d_dtw_mean"], v["d_dtw_std"], "dtw")]
        md.append("| " + " | ".join(cells) + " |")
        csv_rows.append(cells + ["/".join(str(s) for s in sorted(seeds))])
    n = sorted({v["n_seeds"] for v in agg.values()})
    md.append("")
    md.append(f"mean ± std over seeds ({'/'.join(map(str, n))} per cell) of the best checkpoint "
              "re-evaluated from random initial states; Maze2d: success rate. DTWIL = BC "
              "trained on the DTWIL surrogate data; BC (original) is projected at execution.")
    return "\n".join(md) + "\n", csv_rows


def render_wall_clock(results: Sequence[dict[str, Any]]) -> str:
    """Markdown: per (task, method, data) the score beside the wall clock of its runs (mean
    over seeds, minutes) and where the best checkpoint was, so each learner's cost per 50K
    steps sits next to what it bought."""
    agg = aggregate(results)
    cells: dict[tuple[str, str, str], list[dict]] = {}
    for r in results:
        s = r["spec"]
        cells.setdefault((s["task"], s["method"], s["data"]), []).append(r)
    md = ["| task | method | data | score | wall clock (min) | env steps | best checkpoint at "
          "(steps; BC: epoch) | seeds |", "|---|---|---|---|---|---|---|---|"]
    for (task, method, data), runs in sorted(cells.items()):
        v = agg[(_row_key(method, data), task)]
        md.append(f"| {task} | {method} | {data} | "
                  f"{_fmt(v['score_mean'], v['score_std'], v['metric'])} | "
                  f"{np.mean([r['wall_time_s'] for r in runs]) / 60:.1f} | "
                  f"{int(np.mean([r['env_steps'] for r in runs]))} | "
                  f"{'/'.join(str(r['best_step']) for r in runs)} | {len(runs)} |")
    return "\n".join(md) + "\n"


def plot_learning_curves(out: str | os.PathLike, results: Sequence[dict[str, Any]]) -> list[str]:
    """One PNG per task under ``out/plots/``: periodic-evaluation score against env steps
    (mean ± std over seeds) for the online learners; BC rows as horizontal lines at their
    final score. Returns the written paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_task: dict[str, dict[str, list[dict]]] = {}
    for r in results:
        key = _row_key(r["spec"]["method"], r["spec"]["data"])
        by_task.setdefault(r["spec"]["task"], {}).setdefault(key, []).append(r)
    plot_dir = Path(out) / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    kinds = {_row_key(r["spec"]["method"], r["spec"]["data"]).split(":")[-1] for r in results}
    for task, rows in sorted(by_task.items()):
        fig, ax = plt.subplots(figsize=(6, 4))
        for i, (key, runs) in enumerate(sorted(rows.items())):
            label, color = _row_label(key, kinds), f"C{i % 10}"
            if runs[0]["spec"]["method"] == "bc":
                ax.axhline(np.mean([r["final"]["score"] for r in runs]), linestyle="--",
                           label=label, color=color)
                continue
            curves = []
            for r in runs:
                path = Path(r["folder"]) / "evals.csv"
                if path.exists():
                    with open(path) as f:
                        rd = list(csv.DictReader(f))
                    curves.append(([float(x["step"]) for x in rd], [float(x["score"])
                                                                     for x in rd]))
            if not curves:
                continue
            n = min(len(c[0]) for c in curves)
            steps = np.asarray(curves[0][0][:n])
            ys = np.asarray([c[1][:n] for c in curves])
            mean, std = ys.mean(axis=0), ys.std(axis=0)
            ax.plot(steps, mean, marker="o", label=label, color=color)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2, color=color)
        ax.set_xlabel("env steps")
        ax.set_ylabel("success rate" if task.startswith("M") else "return")
        ax.set_title(task)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = plot_dir / f"{task.replace('+', '-')}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(str(path))
    return paths


def write_report(out: str | os.PathLike, tasks: Sequence[str] | None = None,
                 plots: bool = True) -> dict[str, Any]:
    """Render ``table.md``, ``table.csv``, ``results.csv`` (one row per run),
    ``wall_clock.md`` (score and cost per cell) and the plots from the stored ``result.json``
    files.

    Raises:
        ACILError: no stored results under ``out``.
    """
    results = load_results(out)
    if not results:
        raise ACILError(f"no finished runs (result.json) under {Path(out) / 'runs'}; run the "
                        "grid first")
    md, rows = render_table(results, tasks)
    out = Path(out)
    (out / "table.md").write_text(md)
    (out / "wall_clock.md").write_text(render_wall_clock(results))
    with open(out / "table.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "method", "data", "seed", "score", "return_mean", "success_mean",
                    "d_dtw_mean", "projection_rate", "best_step", "env_steps", "wall_time_s"])
        for r in results:
            s, fin = r["spec"], r["final"]
            w.writerow([s["task"], s["method"], s["data"], s["seed"], fin["score"],
                        fin["return_mean"], fin["success_mean"], fin["d_dtw_mean"],
                        fin["projection_rate"], r["best_step"], r["env_steps"],
                        round(r["wall_time_s"], 1)])
    paths = plot_learning_curves(out, results) if plots else []
    return {"markdown": md, "table_md": str(out / "table.md"), "plots": paths,
            "n_results": len(results)}
