"""One run of the grid: train, keep the best checkpoint, evaluate it, write ``result.json``."""

from __future__ import annotations

import json
import os
import tempfile
import time
import traceback
from dataclasses import asdict
from pathlib import Path
from typing import Any

from acil.compare.config import FINAL_SEED_OFFSET, RESULT_FILE, CompareConfig, RunSpec
from acil.compare.data import load_data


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
                          log_dir=run_dir, logger=logger, save_best=bc.save,
                          start_seed=config.validation_seed)
    by_batches = config.bc_batches is not None
    total = config.bc_batches if by_batches else config.bc_epochs
    done = 0
    while done < total:
        n = min(config.bc_eval_every, total - done)
        if by_batches:
            bc.train(n_batches=n, log_every=10**9)
        else:
            bc.train(n_epochs=n, log_every=10**9)
        done += n
        tracker.evaluate(bc.policy, done)
        logger.dump(bc.n_batches_trained)
    bc.save(run_dir / "final_model.zip")
    logger.close()
    return {"env_steps": 0, "epochs" if not by_batches else "batches": done, "tracker": tracker,
            "load": lambda p: BC.load_policy(p, device="cpu")}


def _train_online(spec: RunSpec, config: CompareConfig, train, experts, run_dir: Path):
    from stable_baselines3 import PPO, SAC

    from baselines.bc import BC
    from baselines.registry import get_learner

    entry = get_learner(spec.method)
    kwargs = {**entry.defaults, **config.method_kwargs.get(spec.method, {})}
    common = dict(total_timesteps=config.total_timesteps, eval_episodes=config.eval_episodes,
                  expert_trajectories=experts, log_dir=run_dir, log_formats=config.log_formats,
                  seed=spec.seed)
    if spec.method != "bco":  # BCO evaluates once per BCO(alpha) iteration
        common["eval_every"] = config.eval_every
    if spec.method in ("gail", "gaifo", "airl"):
        kwargs.setdefault("gen_algo", config.generator)
    cls = entry.cls
    learner = cls(spec.task, train, **common, **kwargs)
    if config.validation_seed is not None:
        learner.tracker.start_seed = int(config.validation_seed)
    if spec.method == "bco":
        load = lambda p: BC.load_policy(p, device="cpu")  # noqa: E731
    elif spec.method in ("gail", "gaifo", "airl"):
        algo_cls = SAC if kwargs["gen_algo"] == "sac" else PPO
        load = lambda p: algo_cls.load(p, device="cpu")  # noqa: E731
    else:
        load = lambda p: cls.load_policy(p, device="cpu")  # noqa: E731
    learner.train()
    learner.close()
    return {"env_steps": int(learner.env_steps), "tracker": learner.tracker, "load": load}


def execute_run(spec: RunSpec, config: CompareConfig,
                extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train one run, evaluate its best checkpoint, write ``result.json``; skip if present.

    ``extra`` is merged into ``result.json`` (e.g. a protocol's provenance).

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
        final_seed = (FINAL_SEED_OFFSET + 1000 * spec.seed if config.test_seed is None
                      else int(config.test_seed))
        final = evaluate_policy(policy, spec.task, n_episodes=config.final_episodes,
                                seed=final_seed,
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
            "final_seed": final_seed,
            "wall_time_s": time.time() - t0,
            **(extra or {}),
        }
        _write_json_atomic(result_path, payload)
        return {"status": "done", "folder": str(run_dir)}
    except Exception as exc:  # noqa: BLE001 - one failed run must not stop the grid
        (run_dir / "error.txt").write_text(traceback.format_exc())
        return {"status": "failed", "folder": str(run_dir), "error": f"{type(exc).__name__}: "
                f"{exc}"}


