"""The paper's training protocol: periodic evaluation, the best checkpoint kept, metrics logged.

* :func:`make_logger`: SB3's ``configure(folder, ["csv", "tensorboard"])`` (or a silent logger
  without a folder).
* :class:`EvalTracker`: evaluates a policy with :func:`~baselines.evaluation.evaluate_policy`
  on fixed evaluation seeds, records ``eval/*`` keys, appends a row to ``evals.csv`` (the
  learning curve), and calls ``save_best`` when the score improves. The learners do not call
  it themselves: :class:`~baselines.callbacks.EvalCallback` wraps it as an SB3 callback.

The "score" is the paper's return column: the success rate on Maze2d, the mean return
elsewhere. Ties are broken by the lower ``d_dtw``.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.logger import HumanOutputFormat, Logger, configure

from baselines.evaluation import EVAL_SEED_OFFSET, EvalResult, evaluate_policy

#: Default env-step budget of every online learner (the paper's 50K).
DEFAULT_TOTAL_TIMESTEPS = 50_000
#: Default number of evaluation episodes at each periodic evaluation.
DEFAULT_EVAL_EPISODES = 5

#: Columns of ``evals.csv`` after ``step``.
EVAL_COLUMNS = ("score", "return_mean", "return_std", "success_mean", "d_dtw_mean", "d_dtw_std",
                "length_mean", "projection_rate")


def make_logger(folder: str | os.PathLike | None,
                formats: Sequence[str] = ("csv", "tensorboard"), stdout: bool = False
                ) -> Logger:
    """An SB3 logger writing ``formats`` into ``folder`` (None: records nothing), and a table
    on standard output with ``stdout``."""
    if folder is None:
        return Logger(folder=None,
                      output_formats=[HumanOutputFormat(sys.stdout)] if stdout else [])
    os.makedirs(folder, exist_ok=True)
    formats = [f for f in formats if f != "stdout"]
    return configure(os.fspath(folder), formats + (["stdout"] if stdout else []))


def better(a: dict[str, float], b: dict[str, float] | None) -> bool:
    """Whether summary ``a`` beats ``b``: higher score, then lower ``d_dtw``."""
    if b is None:
        return True
    if a["score"] != b["score"]:
        return a["score"] > b["score"]
    da, db = a.get("d_dtw_mean", math.nan), b.get("d_dtw_mean", math.nan)
    return (not math.isnan(da)) and (math.isnan(db) or da < db)


class EvalTracker:
    """Periodic evaluation with the best checkpoint kept.

    Args:
        task: task id or label (the constrained env is built per evaluation), or an env
            (used as it is, never closed here).
        expert_trajectories: demos for ``d_dtw`` (None: no ``d_dtw``).
        n_episodes: episodes per evaluation.
        seed: the learner's seed; evaluation episode ``k`` resets with
            ``seed + EVAL_SEED_OFFSET + k`` (the same states at every evaluation).
        start_seed: when given, episode ``k`` resets with ``start_seed + k`` instead, whatever
            the learner's seed (a protocol's fixed validation starts); settable later as the
            :attr:`start_seed` attribute.
        log_dir: folder for ``evals.csv`` (None: not written).
        logger: SB3 logger for the ``eval/*`` keys (optional).
        save_best: called with the path ``log_dir/best_model.zip`` (or None without a folder)
            whenever the score improves.
        deterministic: evaluate the policy's deterministic action.
    """

    def __init__(self, task: Any, expert_trajectories: Any = None, *,
                 n_episodes: int = DEFAULT_EVAL_EPISODES, seed: int = 0,
                 log_dir: str | os.PathLike | None = None, logger: Logger | None = None,
                 save_best: Callable[[str | None], None] | None = None,
                 deterministic: bool = True, start_seed: int | None = None) -> None:
        from acgym.dtw import metric_normalizer
        from baselines.evaluation import _expert_states

        self.task = task
        self.experts = None if expert_trajectories is None else _expert_states(
            expert_trajectories)
        self.normalizer = None if self.experts is None else metric_normalizer(self.experts)
        self.n_episodes = int(n_episodes)
        self.seed = int(seed) + EVAL_SEED_OFFSET
        self.start_seed = None if start_seed is None else int(start_seed)
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.logger = logger
        self.save_best = save_best
        self.deterministic = deterministic
        self.best: dict[str, float] | None = None
        self.best_step: int | None = None
        self.history: list[dict[str, float]] = []
        self.last: EvalResult | None = None

    @property
    def best_path(self) -> str | None:
        """``log_dir/best_model.zip`` (None without a folder)."""
        return None if self.log_dir is None else str(self.log_dir / "best_model.zip")

    def evaluate(self, policy: Any, step: int) -> tuple[dict[str, float], bool]:
        """Evaluate ``policy`` at training step ``step``.

        Returns:
            The summary (:meth:`EvalResult.summary` plus ``step``) and whether it is the best so
            far (then ``save_best`` was called).
        """
        seed = self.seed if self.start_seed is None else self.start_seed
        result = evaluate_policy(policy, self.task, n_episodes=self.n_episodes, seed=seed,
                                 expert_trajectories=self.experts,
                                 deterministic=self.deterministic, normalizer=self.normalizer)
        self.last = result
        summary = {"step": float(step), **result.summary()}
        self.history.append(summary)
        is_best = better(summary, self.best)
        if is_best:
            self.best, self.best_step = summary, int(step)
            if self.save_best is not None:
                self.save_best(self.best_path)
        if self.logger is not None:
            for key in EVAL_COLUMNS:
                self.logger.record(f"eval/{key}", summary[key])
            self.logger.record("eval/best_score", self.best["score"])
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            path = self.log_dir / "evals.csv"
            new = not path.exists()
            with open(path, "a", newline="") as f:
                writer = csv.writer(f)
                if new:
                    writer.writerow(["step", *EVAL_COLUMNS])
                writer.writerow([int(step), *(summary[k] for k in EVAL_COLUMNS)])
        return summary, is_best
