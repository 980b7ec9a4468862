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


#: Learners that evaluate once per iteration (their callback unit), whatever ``eval_every``.
_EVAL_EACH_ITERATION = ("bco",)


def learner_settings(spec: RunSpec, config: CompareConfig) -> dict[str, Any]:
    """The constructor settings of a run's learner: the registry's defaults, the
    ``--generator`` of the adversarial learners, then ``config.method_kwargs``.

    Raises:
        UnknownSettingError: a setting the learner does not take.
    """
    from baselines.registry import get_learner

    entry = get_learner(spec.method)
    settings = {**entry.defaults, **config.method_kwargs.get(spec.method, {})}
    if "gen_algo" in entry.settings:
        settings.setdefault("gen_algo", config.generator)
    entry.check_settings(settings)
    return settings


def _train(spec: RunSpec, config: CompareConfig, train, experts, run_dir: Path):
    """Build the run's learner, learn with the protocol's :class:`EvalCallback`, save the
    final policy; what :func:`execute_run` needs from it."""
    from baselines.callbacks import EvalCallback
    from baselines.registry import get_learner

    entry = get_learner(spec.method)
    learner = entry.cls(spec.task, train, seed=spec.seed, log_dir=run_dir,
                        log_formats=config.log_formats, **learner_settings(spec, config))
    step_unit = 1
    if not entry.online:  # BC: gradient steps, in batches or in epochs
        if config.bc_batches is not None:
            budget, eval_freq = int(config.bc_batches), int(config.bc_eval_every)
        else:
            step_unit = learner.batches_per_epoch
            budget = int(config.bc_epochs) * step_unit
            eval_freq = int(config.bc_eval_every) * step_unit
    else:
        budget = int(config.total_timesteps)
        eval_freq = 1 if spec.method in _EVAL_EACH_ITERATION else int(config.eval_every)
    # eval_env: the task id, so every evaluation builds its own env, as evaluate_policy does
    callback = EvalCallback(spec.task, n_eval_episodes=config.eval_episodes, eval_freq=eval_freq,
                            start_seed=config.validation_seed, expert_trajectories=experts,
                            log_path=run_dir, best_model_save_path=run_dir, step_unit=step_unit)
    learner.learn(budget, callback=callback)
    learner.save_policy(run_dir / "final_model.zip")
    learner.close()
    return {"env_steps": int(learner.env_steps), "tracker": callback.tracker,
            "load": lambda p: entry.cls.load_policy(p, device="cpu")}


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
        out = _train(spec, config, train, experts, run_dir)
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


