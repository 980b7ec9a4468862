"""DTWIL surrogate-demonstration generation (paper Algorithm 1), resumable, on any constrained env.

Each iteration picks the next expert trajectory (round robin), retrains the dynamics ensemble on
the expert transitions plus every rollout so far, aligns one episode in the real constrained
env with :class:`~surrogate.planning.alignment.AlignmentController`, adds the rollout to the
model data, and keeps per expert trajectory the surrogate with the lowest DTW to it. The run
stops when the environment-step budget is spent.

:class:`DTWIL` is the Python entry point, on an ACIL task or on any Gymnasium env with a Box
action space wrapped in :class:`~acgym.wrappers.ActionConstraintWrapper`:

    >>> import gymnasium as gym, acgym
    >>> from surrogate import DTWIL, DTWILConfig
    >>> env = gym.make("ACIL/Maze2d-MB-v0")
    >>> demos = acgym.datasets.load("acil/maze2d-expert-v0").trajectories[:2]
    >>> dtwil = DTWIL(env, demos, config=DTWILConfig.preset("quick", env), seed=0)
    >>> result = dtwil.run(total_timesteps=300)                   # doctest: +SKIP
    >>> result.save("surrogate.hdf5")                              # doctest: +SKIP

With ``checkpoint_dir`` a checkpoint is written after every alignment episode (``state.json``,
``model.npz``, ``rollouts.npz``, ``surrogates.npz``; plain arrays and JSON, no pickle, each
written atomically, :mod:`surrogate.checkpoint`) and a later ``run`` continues from it. Every
random choice is seeded from ``(seed, iteration)``, so an interrupted and resumed run equals an
uninterrupted one. :func:`generate_surrogates` is the same loop for a config naming an ACIL task
(what ``acil surrogate`` runs).
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from acgym.datasets import Trajectory
from acgym.dtw import dtw, metric_normalizer
from acgym.errors import ACILError
from acgym.tasks import get_task
from surrogate.checkpoint import (
    RunState,
    checkpoint_folder,
    config_differences,
    load_model_arrays,
    load_rollouts,
    read_state,
    write_checkpoint,
)
from surrogate.config import (
    ENV_PRESETS,
    HOPPER_POSITION_WEIGHTED,
    PROFILES,
    ConfigError,
    DTWILConfig,
    ModelConfig,
    _env_identity,
    make_config,
)
from surrogate.episode import (
    align_episode,
    fit_fall_risk,
    reset_to_expert_start,
    supports_initial_state,
)
from surrogate.models import ProbabilisticEnsemble
from surrogate.planning.alignment import AlignmentController
from surrogate.planning.termination import termination_fn as task_termination_fn
from surrogate.profiling import TIMER

#: The per-env planner presets under their earlier name (:data:`surrogate.config.ENV_PRESETS`).
TASK_PLANNER_DEFAULTS = ENV_PRESETS

__all__ = ["DTWIL", "ConfigError", "DTWILConfig", "DTWILResult", "ENV_PRESETS",
           "HOPPER_POSITION_WEIGHTED", "ModelConfig", "PROFILES", "TASK_PLANNER_DEFAULTS",
           "align_episode", "generate_surrogates", "load_result", "load_rollouts", "make_config",
           "reset_to_expert_start", "supports_initial_state"]


# ---------------------------------------------------------------------- results
@dataclass
class DTWILResult:
    """What a DTWIL run produced.

    Attributes:
        surrogates: expert trajectory index -> its lowest-DTW surrogate.
        best_dtw: per expert trajectory, the DTW of its surrogate (``inf``: none yet).
        state: iterations, env steps and one record per alignment episode.
        config: the run's settings.
        rollouts: every alignment episode, in the order they ran (``state.history[i]``
            describes ``rollouts[i]``).
        env_id: the env's id (the task's base env for an ACIL task), recorded in datasets.
        constraint: the constraint every surrogate action satisfies (checked on export).
        observation_space, action_space: the env's spaces (recorded in datasets; None: read
            from ``env_id`` when exporting).
    """

    surrogates: dict[int, Trajectory]
    best_dtw: list[float]
    state: RunState
    config: DTWILConfig
    rollouts: list[Trajectory] = field(default_factory=list)
    env_id: str | None = None
    constraint: Any = None
    observation_space: Any = None
    action_space: Any = None

    def to_dataset(self, top_k: int = 1):
        """The surrogates as an :class:`acgym.datasets.Dataset` (one per expert trajectory,
        or the ``top_k`` lowest-DTW rollouts of each), every action checked feasible."""
        from surrogate.export import surrogate_dataset

        return surrogate_dataset(self, top_k=top_k)

    def save(self, path: str | os.PathLike, top_k: int = 1, command: str | None = None,
             experts_source: str = "the given demonstrations", overwrite: bool = True) -> Path:
        """Write the surrogates to ``path``: a plain HDF5 file (``.hdf5``/``.h5``) or a Minari
        dataset id (``namespace/name-vN``, under ``MINARI_DATASETS_PATH``)."""
        from surrogate.export import save_surrogates

        return save_surrogates(self, path, top_k=top_k, command=command,
                               experts_source=experts_source, overwrite=overwrite)


def load_result(run_dir) -> DTWILResult:
    """The :class:`DTWILResult` held by a DTWIL checkpoint folder (``OUT`` or ``OUT/dtwil``),
    as the run returned it, without running anything."""
    run = checkpoint_folder(run_dir)
    config, state, surrogates, rollouts = read_state(run)
    config = DTWILConfig.from_dict(config)
    env_id = constraint = None
    if config.task is not None:
        spec = get_task(config.task)
        env_id, constraint = spec.base_id, spec.make_constraint(config.bound)
    return DTWILResult(surrogates, list(state.best_dtw), state, config, rollouts, env_id,
                       constraint)


# ---------------------------------------------------------------------- the algorithm
def _as_trajectories(demonstrations: Any) -> list[Trajectory]:
    import acgym.datasets as datasets

    if isinstance(demonstrations, (str, os.PathLike)):
        demonstrations = datasets.load(demonstrations)
    trajs = getattr(demonstrations, "trajectories", demonstrations)
    trajs = list(trajs)
    if not trajs or not all(isinstance(t, Trajectory) for t in trajs):
        raise ACILError("DTWIL needs at least one expert trajectory: pass an acgym Dataset, a "
                        "list of Trajectory, or a dataset id or path")
    return trajs


def _constrained_env(env: Any, config: DTWILConfig) -> tuple[gym.Env, Any, str | None, bool]:
    """``(env, constraint, env id, whether this call made the env)``."""
    made = False
    if isinstance(env, str):
        from acgym.errors import UnknownTaskError

        try:
            spec = get_task(env)
        except UnknownTaskError:
            raise ConfigError(f"{env!r} is not an ACIL task id or label; pass your own env "
                              "wrapped in acgym's ActionConstraintWrapper with its constraint "
                              "instead") from None
        env = (gym.make(spec.id, bound=config.bound) if config.bound is not None
               else gym.make(spec.id))
        made = True
    if not isinstance(env, gym.Env):
        raise ConfigError(f"env must be a gymnasium.Env or an ACIL task id, got "
                          f"{type(env).__name__}")
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ConfigError(f"DTWIL needs a Box action space, got {env.action_space}")
    try:
        constraint = env.get_wrapper_attr("constraint")
    except AttributeError:
        raise ConfigError("the env has no action constraint: wrap it in "
                          "acgym.wrappers.ActionConstraintWrapper(env, constraint)") from None
    env_id, _ = _env_identity(env)  # the task's base env for an ACIL id, else the spec id
    return env, constraint, env_id, made


class DTWIL:
    """DTWIL's surrogate generation (Algorithm 1) on one constrained env.

    Args:
        env: an ACIL task id or label, or a Gymnasium env with a Box action space wrapped in
            :class:`~acgym.wrappers.ActionConstraintWrapper` (any constraint, registered or
            not). The env is reset to each demo's first state where its wrapper supports it
            (``supports_initial_state``), else by the demo's recorded reset seed.
        demonstrations: the expert's demos: an :class:`acgym.datasets.Dataset`, a list of
            :class:`~acgym.datasets.Trajectory`, or a dataset id or path.
        config: the settings (default: ``DTWILConfig.preset("quick", env)``).
        seed: overrides ``config.seed`` when given.
        checkpoint_dir: folder of the resumable checkpoint (written after every alignment
            episode; a ``run`` on a folder holding one continues it); None keeps everything in
            memory and writes nothing.
        termination_fn: the env's termination on observations ``(..., obs_dim) -> (...)`` bool,
            for ``planner.termination_penalty``; default: the task's own (Hopper), else none.
        progress: show a progress bar over the env steps.
        tensorboard: log each episode's DTW, return, length and progression under
            ``checkpoint_dir/tb`` (needs ``checkpoint_dir``).
        log: where status lines go (default: nowhere).

    Raises:
        ConfigError: a bad env, config value or demonstration, before any work.
    """

    def __init__(self, env: Any, demonstrations: Any, config: DTWILConfig | None = None, *,
                 seed: int | None = None, checkpoint_dir: str | os.PathLike | None = None,
                 termination_fn: Callable | None = None, progress: bool = False,
                 tensorboard: bool = False, log: Callable[[str], Any] | None = None) -> None:
        if config is None:
            config = DTWILConfig.preset("quick", env)
        if not isinstance(config, DTWILConfig):
            raise ConfigError(f"config must be a DTWILConfig, got {type(config).__name__}")
        if seed is not None:
            config = replace(config, seed=seed)
        self.config = config
        self.experts = _as_trajectories(demonstrations)
        self.env, self.constraint, self.env_id, self._owns_env = _constrained_env(env, config)
        obs_dim = int(np.prod(self.env.observation_space.shape))
        act_dim = int(np.prod(self.env.action_space.shape))
        for k, t in enumerate(self.experts):
            if t.obs.shape[1:] != (obs_dim,) or t.acts.shape[1:] != (act_dim,):
                raise ConfigError(f"demonstration {k} has observations {t.obs.shape[1:]} and "
                                  f"actions {t.acts.shape[1:]}, the env ({obs_dim},) and "
                                  f"({act_dim},)")
        if config.task is not None and termination_fn is None:
            termination_fn = task_termination_fn(get_task(config.task).base_id)
        self.termination_fn = termination_fn
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        if tensorboard and self.checkpoint_dir is None:
            raise ConfigError("tensorboard=True needs a checkpoint_dir to write to")
        self.progress, self.tensorboard = progress, tensorboard
        self.log = log or (lambda *_: None)
        self._state: tuple | None = None

    # ------------------------------------------------------------------ state
    def _start(self) -> tuple:
        """``(model, run state, surrogates, rollouts)``: from the checkpoint when there is
        one, else fresh."""
        config = self.config
        torch.manual_seed(config.seed)
        model = ProbabilisticEnsemble(len(self.experts[0].obs[0]), len(self.experts[0].acts[0]),
                                      config.model.ensemble_size, config.model.hidden,
                                      config.model.n_layers, device=config.device,
                                      seed=config.seed)
        run = RunState(best_dtw=[math.inf] * len(self.experts))
        surrogates: dict[int, Trajectory] = {}
        rollouts: list[Trajectory] = []
        out = self.checkpoint_dir
        if out is not None and (out / "state.json").exists():
            saved_config, run, surrogates, rollouts = read_state(out)
            # fill settings added since the checkpoint was written with their defaults
            saved = json_round_trip(asdict(DTWILConfig.from_dict(saved_config)))
            current = json_round_trip(asdict(config))
            saved_budget = saved["budget"]
            saved["budget"] = current["budget"]  # a larger budget extends the run
            if saved != current:
                diffs = config_differences(saved, current)
                raise ACILError(f"the checkpoint in {out} was made with another config ("
                                + "; ".join(diffs) + "); resume with the same settings (e.g. "
                                "--planner KEY=VALUE) or use a new folder")
            if len(run.best_dtw) != len(self.experts):
                raise ACILError(f"the checkpoint in {out} was made with {len(run.best_dtw)} "
                                f"demonstrations, not {len(self.experts)}")
            if config.budget < run.env_steps:
                raise ACILError(f"the checkpoint in {out} has already used {run.env_steps} env "
                                f"steps, more than the budget {config.budget}; resume with a "
                                f"budget of at least {run.env_steps} (it was {saved_budget})")
            if config.budget != saved_budget:
                self.log(f"budget changed from {saved_budget} to {config.budget} env steps")
            load_model_arrays(model, out / "model.npz")
            self.log(f"resumed at iteration {run.iteration}, {run.env_steps} env steps")
        return model, run, surrogates, rollouts

    # ------------------------------------------------------------------ the loop
    def run(self, total_timesteps: int | None = None, max_iterations: int | None = None,
            callback: Callable[[dict, Trajectory], Any] | None = None) -> DTWILResult:
        """Align episodes until ``total_timesteps`` env steps in all (default: the config's
        budget) or ``max_iterations`` more episodes; returns the result so far. Calling it
        again continues (from memory, or from ``checkpoint_dir``).

        Args:
            callback: called after every alignment episode with its record (iteration,
                expert index, DTW, steps, return, ...) and its rollout; returning ``False``
                stops the run after that episode.
        """
        if total_timesteps is not None:
            if not isinstance(total_timesteps, int) or total_timesteps < 1:
                raise ConfigError(f"total_timesteps must be an integer >= 1, got "
                                  f"{total_timesteps!r}")
            self.config = replace(self.config, budget=total_timesteps)
        if max_iterations is not None and (not isinstance(max_iterations, int)
                                           or max_iterations < 0):
            raise ConfigError(f"max_iterations must be an integer >= 0, got {max_iterations!r}")
        config, experts = self.config, self.experts
        if self._state is None or self.checkpoint_dir is not None:
            if self.checkpoint_dir is not None:
                self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
            self._state = self._start()
        model, run, surrogates, rollouts = self._state
        if config.budget < run.env_steps:
            raise ACILError(f"this run has already used {run.env_steps} env steps, more than "
                            f"total_timesteps={config.budget}")
        metric_norm = metric_normalizer([t.obs for t in experts])
        if config.planner.termination_penalty > 0 and self.termination_fn is None:
            self.log("note: no termination function for this env; termination_penalty has no "
                     "effect")
        bar = writer = None
        if self.progress:
            from tqdm.auto import tqdm

            name = get_task(config.task).label if config.task else (self.env_id or "env")
            bar = tqdm(total=config.budget, initial=run.env_steps, desc=f"DTWIL {name}",
                       unit="step")
        if self.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(self.checkpoint_dir / "tb"))
        done_here = 0
        try:
            while run.env_steps < config.budget and (max_iterations is None
                                                     or done_here < max_iterations):
                record, traj = self._iteration(model, run, surrogates, rollouts, metric_norm,
                                               bar)
                done_here += 1
                if self.checkpoint_dir is not None:
                    with TIMER.phase("checkpoint/files"):
                        write_checkpoint(self.checkpoint_dir, config, run, model, rollouts,
                                         surrogates)
                if writer is not None:
                    with TIMER.phase("checkpoint/tensorboard"):
                        for key in ("dtw", "return", "steps", "t_pg", "model_val_mse"):
                            writer.add_scalar(f"dtwil/{key}", record[key], run.env_steps)
                        writer.add_scalar("dtwil/best_dtw_mean", float(np.mean(
                            [v for v in run.best_dtw if np.isfinite(v)])), run.env_steps)
                        writer.flush()
                if bar is not None:
                    bar.set_postfix(it=record["iteration"], dtw=f"{record['dtw']:.2f}",
                                    ret=f"{record['return']:.1f}")
                if callback is not None and callback(record, traj) is False:
                    break
        finally:
            if bar is not None:
                bar.close()
            if writer is not None:
                writer.close()
        return DTWILResult(dict(surrogates), list(run.best_dtw), copy.deepcopy(run), config,
                           list(rollouts),
                           self.env_id, self.constraint, self.env.observation_space,
                           self.env.action_space)

    def _iteration(self, model, run: RunState, surrogates, rollouts, metric_norm, bar):
        """One iteration of Algorithm 1: refit, align, score, keep the best."""
        config, experts, env, constraint = self.config, self.experts, self.env, self.constraint
        it = run.iteration
        index = it % len(experts)
        expert = experts[index]
        seed = config.seed * 1_000_003 + it
        t0 = time.time()
        data = experts + rollouts
        with TIMER.phase("fit/model"):
            report = model.fit(np.concatenate([t.obs[:-1] for t in data]),
                               np.concatenate([t.acts for t in data]),
                               np.concatenate([t.obs[1:] for t in data]),
                               epochs=config.model.epochs, batch_size=config.model.batch_size,
                               lr=config.model.lr, patience=config.model.patience, seed=seed,
                               max_batches=config.model.max_fit_batches)
        t_fit = time.time() - t0
        with TIMER.phase("fit/fall_risk"):
            fall_risk = fit_fall_risk(config, data, model.device, seed=seed)
        with TIMER.phase("planning/setup"):
            controller = AlignmentController(model, constraint, expert.obs, expert.acts,
                                             config.planner, seed=seed,
                                             termination_fn=self.termination_fn,
                                             fall_risk=fall_risk)
        cap = min(math.ceil(config.episode_cap * len(expert.acts)),
                  config.budget - run.env_steps)
        traj, summary = align_episode(env, controller, expert, cap, seed=seed, progress=bar)
        with TIMER.phase("scoring"):
            feasible = bool(constraint.is_feasible(
                traj.obs[:-1] if constraint.needs_obs else None, traj.acts, atol=1e-8).all())
            if not feasible:
                raise ACILError("internal error: an executed surrogate action is infeasible")
            distance = dtw(metric_norm(traj.obs), metric_norm(expert.obs))
        rollouts.append(traj)
        improved = distance < run.best_dtw[index]
        if improved:
            run.best_dtw[index] = float(distance)
            surrogates[index] = traj
        run.env_steps += summary["steps"]
        run.iteration += 1
        record = {"iteration": it, "expert": index, "dtw": float(distance),
                  "improved": bool(improved), "fit_epochs": report.epochs,
                  "model_val_mse": report.val_mse, "fit_seconds": t_fit,
                  "align_seconds": time.time() - t0 - t_fit, **summary}
        run.history.append(record)
        if TIMER.enabled:  # the per-episode growth: model data size and the totals so far
            TIMER.event("episode", iteration=it, expert=index, steps=summary["steps"],
                        end=summary["end"], transitions=int(sum(len(t.acts) for t in data)),
                        rollout_transitions=int(sum(len(t.acts) for t in rollouts)),
                        fit_epochs=report.epochs, fall_risk=fall_risk is not None)
        return record, traj

    def close(self) -> None:
        """Close the env if this object made it (from a task id)."""
        if self._owns_env:
            self.env.close()


def json_round_trip(value: Any) -> Any:
    """``value`` as JSON would give it back (tuples become lists)."""
    import json

    return json.loads(json.dumps(value))


def generate_surrogates(config: DTWILConfig, experts: Sequence[Trajectory], out_dir,
                        resume: bool = False, progress: bool = True,
                        max_iterations: int | None = None, log=print,
                        tensorboard: bool = True) -> DTWILResult:
    """Run DTWIL on the ACIL task ``config.task`` and checkpoint into ``out_dir`` (what
    ``acil surrogate`` runs; :class:`DTWIL` is the same loop on any env).

    Args:
        config: the run's settings (``config.task`` is required).
        experts: expert trajectories (unconstrained actions).
        out_dir: checkpoint folder; with ``resume=True`` an existing checkpoint is continued
            (its config must match, except that a larger budget extends the run; the last
            episode before the old budget may have been cut by it), without it an existing
            checkpoint is an error.
        max_iterations: stop after this many alignment episodes in this call (for tests and
            for splitting a run); the budget still bounds the total.
        tensorboard: also log each episode's DTW, return, length, progression and the
            model's held-out error to TensorBoard under ``out_dir/tb`` (``episodes.csv`` is
            always written).

    Returns:
        the best surrogate per expert trajectory and the run state.
    """
    if config.task is None:
        raise ConfigError("generate_surrogates needs config.task; for your own env use "
                          "surrogate.DTWIL(env, demonstrations, config)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "state.json").exists() and not resume:
        raise ACILError(f"{out} already holds a DTWIL checkpoint; pass resume=True (--resume) "
                        "to continue it or choose another folder")
    if not experts:
        raise ACILError("DTWIL needs at least one expert trajectory")
    with TIMER.phase("env/make"):
        dtwil = DTWIL(config.task, list(experts), config, checkpoint_dir=out,
                      progress=progress, tensorboard=tensorboard, log=log)
    try:
        return dtwil.run(max_iterations=max_iterations)
    finally:
        dtwil.close()
