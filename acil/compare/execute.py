"""One run of the grid: train, keep the best checkpoint, evaluate it, write ``result.json``.

A run resumes from its last checkpoint after an interruption (a killed process, a machine that
stops). Checkpoints fall every ``CompareConfig.checkpoint_every`` env steps of an online learner
(default: at every periodic evaluation, ``eval_every``), at every periodic evaluation of BC, on
the first unit boundary after (a round, an iteration, a step). Each writes, in the run folder:

* ``learner_state.zip``: the whole learner (:meth:`~baselines.learner.Learner.save`: nets,
  optimisers, buffers, counters, generators, the env's record);
* ``callback_state.json``: the evaluation callback's state
  (:meth:`~baselines.callbacks.EvalCallback.state_dict`: best summary and step, history, the
  step of the last evaluation), the checkpoint's timestep, the rows of ``evals.csv`` and
  ``progress.csv`` then, the run's wall clock so far and the settings it was made with;
* ``callback_best_model.zip``: ``best_model.zip`` as it was then.

The learner and the copy are written under temporary names first; moving
``callback_state.json`` into place commits the checkpoint (it names the timestep the
temporary files carry, so a restart finishes a commit that was cut short and drops the files
of one that was not). A restart of a run that has no ``result.json`` but a checkpoint loads
the learner (its env rebuilt and replayed), gives the callback its state, cuts ``evals.csv``
back to the checkpoint's rows, puts the checkpoint's ``best_model.zip`` back, keeps the rows of
``progress.csv`` written before it, and learns the rest: ``learn(budget - done)``. On CPU the
``result.json`` is the one an uninterrupted run writes; its ``wall_time_s`` adds up the wall
clock of every attempt (an interrupted attempt up to its last checkpoint: what it did after
that is done, and counted, again), and ``eval_time_s`` the part of it spent evaluating
(``validation``: the periodic evaluations, counted the same way; ``test``: the final one on the
test starts); ``optimizer_steps`` counts the torch optimizer steps of training, every network's
(:class:`~baselines.throughput.OptimizerStepCounter`, carried in the checkpoint; None for a run
resumed from a checkpoint that did not count them). The checkpoint files are deleted once
``result.json`` is written; a checkpoint made with other settings is refused
(:class:`ResumeError`).

How the learner is saved follows when it calls back (its
:attr:`~baselines.learner.Learner.callback_unit`). GAIL, GAIfO, AIRL (a round), SAIL and BCO
(an iteration) call back after the unit's work, so they are saved from inside the callback. BC
(a gradient step) and OPOLO, CFIL, DIFO (an env step, which SB3 stores in the replay buffer
only after its callbacks) call back in the middle of a step, so they learn in ``learn`` calls
that end at the checkpoints and are saved between them; ``learn(a); learn(b)`` is
``learn(a + b)`` for them (with ``train_freq`` of 1 step, SB3's default; with ``k`` steps, give
checkpoints at multiples of ``k``), and the evaluation callback is called at the same points
either way.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import time
import traceback
from dataclasses import asdict
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from acgym.errors import ACILError
from acil.claims import CellBusyError, claim_cell
from acil.compare.config import FINAL_SEED_OFFSET, RESULT_FILE, CompareConfig, RunSpec
from acil.compare.data import load_data

#: The files of a checkpoint (deleted once ``result.json`` is written).
LEARNER_STATE = "learner_state.zip"
CALLBACK_STATE = "callback_state.json"
BEST_COPY = "callback_best_model.zip"
CHECKPOINT_FORMAT = "acil-compare-checkpoint-v1"
#: ``progress.csv`` rows of earlier attempts, put back in front of it when the run ends.
_EARLIER_PROGRESS = ".progress.earlier.csv"
#: Config fields that do not change what a run computes (left out of its fingerprint).
_NOT_SETTINGS = ("tasks", "methods", "data", "seeds", "workers", "backend", "ray_address", "out",
                 "experts", "surrogates", "surrogate_dir", "log_formats", "checkpoint_every")
#: Callback units in the middle of a step: such learners are saved between ``learn`` calls.
_MID_STEP_UNITS = ("env step", "gradient step")


class ResumeError(ACILError):
    """A run folder holds a checkpoint that this run cannot continue from."""


def _write_json_atomic(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".json")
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


# ---------------------------------------------------------------------- checkpoint files
def _pending(run_dir: Path, name: str, step: int) -> Path:
    """The temporary name of checkpoint file ``name`` at timestep ``step``."""
    stem, ext = os.path.splitext(name)
    return run_dir / f".{stem}.{int(step)}{ext}"


def _remove_checkpoint(run_dir: Path) -> None:
    """Delete every checkpoint file of the run (committed or not)."""
    for name in (LEARNER_STATE, CALLBACK_STATE, BEST_COPY, _EARLIER_PROGRESS):
        (run_dir / name).unlink(missing_ok=True)
    for name in (LEARNER_STATE, BEST_COPY):
        stem, ext = os.path.splitext(name)
        for path in run_dir.glob(f".{stem}.*{ext}"):
            path.unlink(missing_ok=True)


def _data_rows(path: Path) -> int:
    """Rows of a CSV file after its header (0 when there is none)."""
    if not path.exists():
        return 0
    with open(path) as f:
        return max(0, sum(1 for _ in f) - 1)


def _keep_rows(path: Path, rows: int) -> list[str]:
    """The header and the first ``rows`` rows of a CSV file, as lines."""
    with open(path) as f:
        return f.readlines()[:rows + 1]


def _concat_csv(first: Path, second: Path, dest: Path) -> None:
    """Write the rows of ``first`` then ``second`` to ``dest``, the columns of both (those of
    ``first`` first; a row leaves the columns it lacks empty)."""
    tables = []
    for path in (first, second):
        if path.exists():
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                tables.append((list(reader.fieldnames or []), list(reader)))
    fields = list(dict.fromkeys(k for names, _ in tables for k in names))
    fd, tmp = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.stem}-", suffix=".csv")
    with os.fdopen(fd, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, restval="")
        writer.writeheader()
        for _, rows in tables:
            writer.writerows(rows)
    os.replace(tmp, dest)


_SHIPPED_DATA = "/acgym/data/datasets/"


def data_source_name(source: str) -> str:
    """Name of a run's training data that does not depend on where the code is checked out.

    A dataset shipped with acgym is named ``acgym:<dataset id>/...`` (the same data in every
    checkout, worktree or installed copy); any other existing path by its real path; anything
    else (a Minari dataset id) as given.
    """
    if os.path.exists(source):
        source = os.path.realpath(source)
    posix = source.replace(os.sep, "/")
    if _SHIPPED_DATA in posix:
        return "acgym:" + posix.rsplit(_SHIPPED_DATA, 1)[1]
    return source


def _train_data_name(train: Any) -> str:
    return data_source_name(str(getattr(train, "path", None) or getattr(train, "dataset_id", "")))


def _fingerprint(spec: RunSpec, config: CompareConfig, train: Any) -> dict[str, Any]:
    """What a run computes depends on: the spec, the settings, the training data."""
    settings = {"spec": asdict(spec),
                "config": {k: v for k, v in asdict(config).items() if k not in _NOT_SETTINGS},
                "train_data": _train_data_name(train),
                "n_train_transitions": int(train.total_steps)}
    return json.loads(json.dumps(settings, default=str))


def _stored_settings(state: dict[str, Any]) -> Any:
    """The settings of a checkpoint, its training data named as :func:`data_source_name` does
    (checkpoints may name shipped data by the absolute path of the checkout that wrote them)."""
    settings = state.get("settings")
    if isinstance(settings, dict) and isinstance(settings.get("train_data"), str):
        settings = {**settings, "train_data": data_source_name(settings["train_data"])}
    return settings


def _first_difference(stored: Any, current: Any, prefix: str = "") -> str | None:
    if isinstance(stored, dict) and isinstance(current, dict):
        for key in sorted(set(stored) | set(current)):
            diff = _first_difference(stored.get(key), current.get(key), f"{prefix}{key}.")
            if diff is not None:
                return diff
        return None
    if stored == current:
        return None
    return f"{prefix.rstrip('.')}: stored {stored!r}, now {current!r}"


def _read_checkpoint(run_dir: Path, fingerprint: dict[str, Any]) -> dict[str, Any] | None:
    """The committed checkpoint of the run (None: there is none; uncommitted files are
    deleted), its files moved into place.

    Raises:
        ResumeError: a checkpoint of another format or of other settings, or one that lost
            its learner.
    """
    path = run_dir / CALLBACK_STATE
    if not path.exists():
        _remove_checkpoint(run_dir)
        return None
    fix = f"delete {LEARNER_STATE} and {CALLBACK_STATE} in {run_dir} to start the run over"
    try:
        state = json.loads(path.read_text())
    except ValueError as exc:
        raise ResumeError(f"{path} does not parse ({exc}); {fix}") from None
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ResumeError(f"{path} is a checkpoint of format {state.get('format')!r}, not "
                          f"{CHECKPOINT_FORMAT!r}; {fix}")
    diff = _first_difference(_stored_settings(state), fingerprint)
    if diff is not None:
        raise ResumeError(f"{run_dir} holds the checkpoint of a run with other settings "
                          f"({diff}); {fix}")
    step = int(state["num_timesteps"])
    for name in (LEARNER_STATE, BEST_COPY):  # finish a commit cut short
        pending = _pending(run_dir, name, step)
        if pending.exists():
            os.replace(pending, run_dir / name)
        stem, ext = os.path.splitext(name)
        for other in run_dir.glob(f".{stem}.*{ext}"):  # files of a commit that did not happen
            other.unlink(missing_ok=True)
    if not (run_dir / LEARNER_STATE).exists():
        raise ResumeError(f"{run_dir} has {CALLBACK_STATE} but no {LEARNER_STATE}; {fix}")
    return state


def _restore_files(run_dir: Path, state: dict[str, Any]) -> None:
    """Put the run's files back as they were at the checkpoint: ``evals.csv`` and
    ``progress.csv`` cut to its rows (the kept ``progress.csv`` rows set aside, to go back in
    front of the resumed ones), its ``best_model.zip``."""
    evals = run_dir / "evals.csv"
    if evals.exists():
        lines = _keep_rows(evals, int(state["evals_rows"]))
        with open(evals, "w") as f:
            f.writelines(lines)
    if (run_dir / BEST_COPY).exists():
        shutil.copyfile(run_dir / BEST_COPY, run_dir / "best_model.zip")
    progress, earlier = run_dir / "progress.csv", run_dir / _EARLIER_PROGRESS
    if progress.exists():
        lines = _keep_rows(progress, int(state["progress_rows"]))
        with open(progress, "w") as f:
            f.writelines(lines)
        if earlier.exists():
            _concat_csv(earlier, progress, earlier)
            progress.unlink()
        else:
            os.replace(progress, earlier)


# ---------------------------------------------------------------------- the callback
class _Checkpoints(BaseCallback):
    """The run's :class:`~baselines.callbacks.EvalCallback`, and its checkpoints.

    Args:
        run_dir: the run folder.
        evaluation: the evaluation callback (called first at every step).
        every: learner timesteps between checkpoints (0: none).
        from_callback: save the learner from inside ``on_step`` (a learner that calls back
            after the unit's work); else :meth:`save` is called between ``learn`` calls.
        record: ``() -> dict``, what else the checkpoint stores (the settings, the wall clock).
        state: the checkpoint this run resumes from (None: a new run).
    """

    def __init__(self, run_dir: Path, evaluation: Any, every: int, from_callback: bool,
                 record: Any, state: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.run_dir, self.evaluation, self.every = run_dir, evaluation, int(every)
        self.from_callback, self.record = from_callback, record
        self.last = 0 if state is None else int(state["num_timesteps"])
        self._copied_best = None if state is None else state["callback"]["best_step"]
        #: Whether the current ``learn`` call is the run's last (then the evaluation callback
        #: sees its end and evaluates once more unless it just did).
        self.final = True

    def due(self) -> bool:
        """Whether a checkpoint is due at the learner's current timestep."""
        return self.every > 0 and self.model.num_timesteps - self.last >= self.every

    def _init_callback(self) -> None:
        self.evaluation.init_callback(self.model)

    def _on_training_start(self) -> None:
        self.evaluation.on_training_start(self.locals, self.globals)

    def _on_step(self) -> bool:
        keep_going = self.evaluation.on_step()
        if self.from_callback and self.due():
            self.save()
        return keep_going

    def _on_training_end(self) -> None:
        if self.final:
            self.evaluation.on_training_end()

    def finish(self, learner: Any) -> None:
        """The end of a run that had nothing left to learn (its final evaluation, unless its
        last checkpoint had it)."""
        self.init_callback(learner)
        self.evaluation.on_training_end()

    def save(self) -> None:
        """Write a checkpoint at the learner's current timestep (see the module docstring)."""
        learner, run_dir = self.model, self.run_dir
        step = int(learner.num_timesteps)
        learner.save(_pending(run_dir, LEARNER_STATE, step))
        best = run_dir / "best_model.zip"
        tracker = self.evaluation.tracker
        copy_best = best.exists() and tracker.best_step != self._copied_best
        if copy_best:
            shutil.copyfile(best, _pending(run_dir, BEST_COPY, step))
        state = {"format": CHECKPOINT_FORMAT, "num_timesteps": step,
                 "callback": self.evaluation.state_dict(),
                 "evals_rows": _data_rows(run_dir / "evals.csv"),
                 "progress_rows": _data_rows(run_dir / "progress.csv"), **self.record()}
        _write_json_atomic(run_dir / CALLBACK_STATE, state)  # the commit
        os.replace(_pending(run_dir, LEARNER_STATE, step), run_dir / LEARNER_STATE)
        if copy_best:
            os.replace(_pending(run_dir, BEST_COPY, step), run_dir / BEST_COPY)
            self._copied_best = tracker.best_step
        self.last = step


# ---------------------------------------------------------------------- training
def _budget(entry: Any, learner: Any, spec: RunSpec, config: CompareConfig
            ) -> tuple[int, int, int, int]:
    """``(budget, eval_freq, step_unit, checkpoint_every)`` in the learner's timesteps."""
    step_unit = 1
    if not entry.online:  # BC: gradient steps, in batches or in epochs
        if config.bc_batches is not None:
            budget, eval_freq = int(config.bc_batches), int(config.bc_eval_every)
        else:
            step_unit = learner.batches_per_epoch
            budget = int(config.bc_epochs) * step_unit
            eval_freq = int(config.bc_eval_every) * step_unit
        every = 0 if config.checkpoint_every == 0 else eval_freq
    else:
        budget = int(config.total_timesteps)
        eval_freq = 1 if spec.method in _EVAL_EACH_ITERATION else int(config.eval_every)
        every = int(config.eval_every if config.checkpoint_every is None
                    else config.checkpoint_every)
    return budget, eval_freq, step_unit, every


def _train(spec: RunSpec, config: CompareConfig, train, experts, run_dir: Path,
           state: dict[str, Any] | None = None, record: Any = dict):
    """Build the run's learner (or load it from checkpoint ``state``), learn with the
    protocol's :class:`EvalCallback` and the checkpoints, save the final policy; what
    :func:`execute_run` needs from it."""
    from baselines.callbacks import EvalCallback
    from baselines.protocol import make_logger
    from baselines.registry import get_learner

    entry = get_learner(spec.method)
    if state is None:
        learner = entry.cls(spec.task, train, seed=spec.seed, log_dir=run_dir,
                            log_formats=config.log_formats, **learner_settings(spec, config))
    else:
        try:
            learner = entry.cls.load(run_dir / LEARNER_STATE)
        except Exception as exc:  # noqa: BLE001 - any unreadable state means the same
            raise ResumeError(f"cannot resume from {run_dir / LEARNER_STATE} ({type(exc).__name__}"
                              f": {exc}); delete {LEARNER_STATE} and {CALLBACK_STATE} there to "
                              "start the run over") from exc
        if learner.num_timesteps != int(state["num_timesteps"]):
            raise ResumeError(f"{run_dir / LEARNER_STATE} is at timestep "
                              f"{learner.num_timesteps}, its {CALLBACK_STATE} at "
                              f"{state['num_timesteps']}; delete both to start the run over")
        learner.set_logger(make_logger(learner.log_dir, learner.log_formats,
                                       stdout=bool(learner.verbose)))
    budget, eval_freq, step_unit, every = _budget(entry, learner, spec, config)
    # eval_env: the task id, so every evaluation builds its own env, as evaluate_policy does
    callback = EvalCallback(spec.task, n_eval_episodes=config.eval_episodes, eval_freq=eval_freq,
                            start_seed=config.validation_seed, expert_trajectories=experts,
                            log_path=run_dir, best_model_save_path=run_dir, step_unit=step_unit)
    if state is not None:
        callback.load_state_dict(state["callback"])
    mid_step = learner.callback_unit in _MID_STEP_UNITS
    checkpoints = _Checkpoints(run_dir, callback, every, not mid_step, record, state)
    if learner.num_timesteps >= budget:
        checkpoints.finish(learner)
    elif not mid_step:  # saved from the callback, at the end of a round or iteration
        learner.learn(budget - learner.num_timesteps, callback=checkpoints)
    else:  # learn calls that end at the checkpoints, saved between them
        while (now := learner.num_timesteps) < budget:
            stop = budget if every == 0 else min(budget, checkpoints.last + every)
            checkpoints.final = stop == budget
            learner.learn(stop - now, callback=checkpoints)
            if learner.num_timesteps == now:
                break
            if checkpoints.due():
                checkpoints.save()
    learner.save_policy(run_dir / "final_model.zip")
    learner.close()
    if (run_dir / _EARLIER_PROGRESS).exists():
        _concat_csv(run_dir / _EARLIER_PROGRESS, run_dir / "progress.csv",
                    run_dir / "progress.csv")
        (run_dir / _EARLIER_PROGRESS).unlink()
    return {"env_steps": int(learner.env_steps), "tracker": callback.tracker,
            "eval_seconds": callback.eval_seconds,
            "load": lambda p: entry.cls.load_policy(p, device="cpu")}


def execute_run(spec: RunSpec, config: CompareConfig,
                extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train one run (or resume it from its checkpoint), evaluate its best checkpoint, write
    ``result.json``; skip if present.

    ``extra`` is merged into ``result.json`` (e.g. a protocol's provenance).

    Only one process runs a run folder at a time (its claim, :mod:`acil.claims`); a
    run another live process holds is left to it.

    Returns:
        ``{"status": "done" | "skipped" | "busy" | "failed", "folder": ..., "error": ...}``.
    """
    import torch

    torch.set_num_threads(1)
    run_dir = Path(config.out) / spec.folder
    try:
        with claim_cell(run_dir):
            return _execute_claimed(spec, config, extra, run_dir)
    except CellBusyError as exc:
        return {"status": "busy", "folder": str(run_dir), "error": str(exc)}


def _execute_claimed(spec: RunSpec, config: CompareConfig, extra: dict[str, Any] | None,
                     run_dir: Path) -> dict[str, Any]:
    """:func:`execute_run` once this process holds the run's claim."""
    from baselines.evaluation import evaluate_policy
    from baselines.throughput import OptimizerStepCounter

    result_path = run_dir / RESULT_FILE
    if result_path.exists():
        _remove_checkpoint(run_dir)  # left by a run stopped right after its result
        return {"status": "skipped", "folder": str(run_dir)}
    (run_dir / "error.txt").unlink(missing_ok=True)
    t0 = time.time()
    try:
        train, experts = load_data(spec, config)
        fingerprint = _fingerprint(spec, config, train)
        state = _read_checkpoint(run_dir, fingerprint)
        if state is None:
            for stale in ("evals.csv", "progress.csv"):
                (run_dir / stale).unlink(missing_ok=True)
        else:
            _restore_files(run_dir, state)
        before = 0.0 if state is None else float(state["elapsed_s"])
        # None: resumed from a checkpoint that did not count them, so the total is unknown
        steps_before = 0 if state is None else state.get("optimizer_steps")
        counter = OptimizerStepCounter(steps_before or 0)

        def optimizer_steps() -> int | None:
            return None if steps_before is None else counter.count

        def record() -> dict[str, Any]:
            return {"elapsed_s": before + time.time() - t0, "settings": fingerprint,
                    "optimizer_steps": optimizer_steps()}

        with counter:
            out = _train(spec, config, train, experts, run_dir, state, record)
        tracker = out["tracker"]
        policy = out["load"](str(run_dir / "best_model.zip"))
        final_seed = (FINAL_SEED_OFFSET + 1000 * spec.seed if config.test_seed is None
                      else int(config.test_seed))
        final_started = time.time()
        final = evaluate_policy(policy, spec.task, n_episodes=config.final_episodes,
                                seed=final_seed,
                                expert_trajectories=experts, normalizer=tracker.normalizer)
        final_seconds = time.time() - final_started
        payload = {
            "spec": asdict(spec),
            "config": {k: v for k, v in asdict(config).items()
                       if k not in ("tasks", "methods", "data", "seeds", "workers", "backend",
                                    "ray_address")},
            "train_data": _train_data_name(train),
            "n_train_transitions": int(train.total_steps),
            "env_steps": out["env_steps"],
            "best_step": tracker.best_step,
            "best_eval": tracker.best,
            "final": final.summary(),
            "final_per_episode": final.per_episode(),
            "final_seed": final_seed,
            "wall_time_s": before + time.time() - t0,
            "eval_time_s": {"validation": out["eval_seconds"], "test": final_seconds},
            "optimizer_steps": optimizer_steps(),
            **(extra or {}),
        }
        _write_json_atomic(result_path, payload)
        _remove_checkpoint(run_dir)
        return {"status": "done", "folder": str(run_dir)}
    except Exception as exc:  # noqa: BLE001 - one failed run must not stop the grid
        (run_dir / "error.txt").write_text(traceback.format_exc())
        return {"status": "failed", "folder": str(run_dir), "error": f"{type(exc).__name__}: "
                f"{exc}"}
