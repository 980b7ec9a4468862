"""SB3 callbacks for the learners: periodic evaluation with the best checkpoint kept.

:class:`EvalCallback` is the comparison protocol's model selection as a callback (SB3's
``EvalCallback`` shape): every ``eval_freq`` learner timesteps it scores the policy with
:class:`~baselines.protocol.EvalTracker` on fixed starts (success rate on Maze2d, else mean
return; ties by the lower ``d_dtw``), writes ``evals.csv`` and the ``eval/*`` logger keys, and
saves ``best_model.zip`` (the learner's :meth:`~baselines.learner.Learner.save_policy`) when the
score improves; at the end of ``learn`` it evaluates once more unless it just did.

Example:
    >>> from baselines import GAIL
    >>> from baselines.callbacks import EvalCallback
    >>> callback = EvalCallback(n_eval_episodes=5, eval_freq=5000, start_seed=1_000_000,
    ...                         log_path="runs/gail", best_model_save_path="runs/gail")
    >>> GAIL("M+B", "acil/maze2d-expert-v0").learn(50_000, callback=callback)  # doctest: +SKIP
    >>> callback.tracker.best_step, callback.tracker.best["score"]              # doctest: +SKIP
"""

from __future__ import annotations

import os
import time
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from baselines.protocol import DEFAULT_EVAL_EPISODES, EvalTracker
from baselines.settings import at_least


class EvalCallback(BaseCallback):
    """Periodic evaluation of a learner, the best checkpoint kept.

    Args:
        eval_env: where to evaluate: an ACIL task id or label, an env (used as it is, not
            closed), or None: a new copy of the learner's own constrained env
            (:meth:`~baselines.learner.Learner.make_eval_env`), closed after each ``learn``.
        n_eval_episodes: episodes per evaluation.
        eval_freq: learner timesteps between evaluations (0: only at the end of ``learn``).
            The learner calls ``on_step`` once per unit (an env step, a round, an iteration, a
            gradient step: :attr:`~baselines.learner.Learner.callback_unit`), so an evaluation
            falls on the first unit boundary ``eval_freq`` timesteps after the previous one.
        start_seed: episode ``k`` of every evaluation resets with ``start_seed + k`` (a
            protocol's fixed validation starts); None: ``learner.seed + EVAL_SEED_OFFSET + k``.
        expert_trajectories: the ``d_dtw`` reference (None: the learner's demonstrations when
            they were given as trajectories).
        log_path: folder of ``evals.csv`` (None: not written).
        best_model_save_path: folder of ``best_model.zip`` (None: not saved).
        deterministic: evaluate the deterministic action.
        step_unit: learner timesteps per recorded step (e.g. the gradient steps of one BC epoch,
            so ``evals.csv`` and :attr:`EvalTracker.best_step` count epochs).
        verbose: 1 prints one line per evaluation.

    Attributes:
        tracker: the :class:`~baselines.protocol.EvalTracker` (``best``, ``best_step``,
            ``history``, ``normalizer``, ``last``), built at the first ``learn``.
        eval_seconds: wall-clock seconds spent in the evaluations so far (saving the best
            checkpoint included), kept across a resume; None when resumed from a state that did
            not record it.
    """

    def __init__(self, eval_env: Any = None, *, n_eval_episodes: int = DEFAULT_EVAL_EPISODES,
                 eval_freq: int = 5000, start_seed: int | None = None,
                 expert_trajectories: Any = None, log_path: str | os.PathLike | None = None,
                 best_model_save_path: str | os.PathLike | None = None,
                 deterministic: bool = True, step_unit: int = 1, verbose: int = 0) -> None:
        at_least("EvalCallback", 1, n_eval_episodes=n_eval_episodes, step_unit=step_unit)
        at_least("EvalCallback", 0, eval_freq=eval_freq)
        if start_seed is not None:
            at_least("EvalCallback", 0, start_seed=start_seed)
        super().__init__(verbose=verbose)
        self.eval_env = eval_env
        self.n_eval_episodes = int(n_eval_episodes)
        self.eval_freq = int(eval_freq)
        self.start_seed = None if start_seed is None else int(start_seed)
        self.expert_trajectories = expert_trajectories
        self.log_path = None if log_path is None else os.fspath(log_path)
        self.best_model_save_path = (None if best_model_save_path is None
                                     else os.fspath(best_model_save_path))
        self.deterministic = bool(deterministic)
        self.step_unit = int(step_unit)
        self.tracker: EvalTracker | None = None
        self._env: Any = None
        self._owns_env = False
        self._last_eval: int | None = None
        self._loaded: dict[str, Any] | None = None
        self.eval_seconds: float | None = 0.0

    def _init_callback(self) -> None:
        if self.tracker is None:
            experts = self.expert_trajectories
            if experts is None:
                experts = getattr(self.model, "expert_trajectories", None)
            self.tracker = EvalTracker(
                None, experts, n_episodes=self.n_eval_episodes, seed=self.model.seed,
                log_dir=self.log_path, logger=None, save_best=self._save_best,
                deterministic=self.deterministic, start_seed=self.start_seed)
        if self._loaded is not None:
            state, self._loaded = self._loaded, None
            self.tracker.best = None if state["best"] is None else dict(state["best"])
            self.tracker.best_step = state["best_step"]
            self.tracker.history = [dict(summary) for summary in state["history"]]

    def state_dict(self) -> dict[str, Any]:
        """What a resumed run needs to go on evaluating as this one would, as plain JSON
        values: the tracker's ``best`` summary, ``best_step`` and ``history``, the timestep
        of the last evaluation (``last_eval``) and :attr:`eval_seconds`. The files it wrote
        (``evals.csv``, ``best_model.zip``) are not part of it."""
        tracker = self.tracker
        return {"best": None if tracker is None or tracker.best is None else dict(tracker.best),
                "best_step": None if tracker is None else tracker.best_step,
                "history": [] if tracker is None else [dict(s) for s in tracker.history],
                "last_eval": self._last_eval, "eval_seconds": self.eval_seconds}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from ``state`` (from :meth:`state_dict`); the tracker takes it when it is
        built, at the next ``learn``."""
        self._last_eval = None if state["last_eval"] is None else int(state["last_eval"])
        seconds = state.get("eval_seconds")
        self.eval_seconds = None if seconds is None else float(seconds)
        self._loaded = {"best": state["best"], "best_step": state["best_step"],
                        "history": list(state["history"])}
        if self.tracker is not None:
            self._init_callback()

    def _save_best(self, _path: str | None) -> None:
        if self.best_model_save_path is not None:
            self.model.save_policy(os.path.join(self.best_model_save_path, "best_model.zip"))

    def _eval_env(self) -> Any:
        if self._env is None:
            if self.eval_env is None:
                self._env, self._owns_env = self.model.make_eval_env(), True
            else:
                self._env, self._owns_env = self.eval_env, False
        return self._env

    def evaluate(self) -> dict[str, float]:
        """Evaluate the learner now (keeping the best checkpoint); returns the summary."""
        started = time.perf_counter()
        self.num_timesteps = self.model.num_timesteps
        self.tracker.task = self._eval_env()
        self.tracker.logger = self.model.logger
        summary, is_best = self.tracker.evaluate(self.model, self.num_timesteps // self.step_unit)
        self._last_eval = self.num_timesteps
        if self.eval_seconds is not None:
            self.eval_seconds += time.perf_counter() - started
        self.model.logger.dump(self.num_timesteps)
        if self.verbose >= 1:
            print(f"eval at {self.num_timesteps}: score {summary['score']:.3f}"
                  f"{' (best)' if is_best else ''}", flush=True)
        return summary

    def _on_step(self) -> bool:
        last = 0 if self._last_eval is None else self._last_eval
        if self.eval_freq > 0 and self.num_timesteps - last >= self.eval_freq:
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        self.num_timesteps = self.model.num_timesteps
        if self._last_eval != self.num_timesteps or self.tracker.best is None:
            self.evaluate()
        if self._owns_env and self._env is not None:
            self._env.close()
            self._env = None
