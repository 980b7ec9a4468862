"""The shape every learner has (Stable-Baselines3's), and the machinery behind it.

::

    learner = GAIL(env, demonstrations, seed=0, **settings)
    learner.learn(total_timesteps, callback=None)          # returns the learner
    action, state = learner.predict(obs, deterministic=True)
    learner.save("gail.zip")                               # the whole learner
    learner = GAIL.load("gail.zip", env=None)              # and it continues
    learner.learn(more_timesteps)

* ``env``: an ACIL task id or label, any registered Gymnasium id, or an env instance; with
  ``constraint=`` the learner wraps it in :class:`~acgym.wrappers.ActionConstraintWrapper`
  (:class:`~baselines.envs.EnvSource`), so every executed action is feasible.
* ``learn(total_timesteps)`` takes ``total_timesteps`` *more* timesteps (env steps; BC: gradient
  steps) and never more; counters are never reset (SB3's ``reset_num_timesteps=False``).
  ``callback`` is an SB3 callback (or a list, or a function), called once per learner *unit*
  (:attr:`Learner.callback_unit`): an env step (the off-policy learners), a round (GAIL,
  GAIfO, AIRL), an iteration (SAIL, BCO), a gradient step (BC). ``on_step`` returning False
  stops learning. Evaluation is such a callback
  (:class:`~baselines.callbacks.EvalCallback`); without one nothing is evaluated.
* ``save(path)`` writes the whole learner (policy, reward models, optimisers, replay buffers,
  counters, random generators, and the training env as the record of its resets and actions,
  replayed on load); ``load(path, env=None)`` returns it ready to continue.
  ``save_policy`` / ``load_policy`` write and read only what ``predict`` needs (SB3's own
  save: ``PPO.load``, ``SAC.load``, ``TD3.load``, ``ActorCriticPolicy.load``).
* Randomness: the learner owns its global-RNG stream (Python, numpy, torch): ``learn`` swaps it
  in and out, so what the process does between calls (evaluations, other learners) does not
  change what the learner does, and a loaded learner draws what the saved one would have.
* Settings are checked before any work: an unknown keyword raises
  :class:`~baselines.settings.UnknownSettingError`, a value out of range
  :class:`~baselines.settings.SettingsError` (both ``acgym.errors.ACILError``).
"""

from __future__ import annotations

import functools
import io
import json
import os
import random
import sys
import zipfile
from collections.abc import Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import get_device

from acgym.errors import ACILError
from baselines.envs import EnvSource, loading_envs
from baselines.protocol import make_logger
from baselines.settings import SettingsError, at_least, check_known, known_settings

#: The ``format`` of a saved learner's ``meta.json``.
SAVE_FORMAT = "baselines-learner-v1"
_META, _STATE = "meta.json", "learner.pt"

LearnerT = TypeVar("LearnerT", bound="Learner")
MaybeCallback = Any
"""``None``, an SB3 ``BaseCallback``, a list of them, or ``f(locals, globals) -> bool``."""


# --------------------------------------------------------------------------- global RNG
def capture_global_rng() -> dict[str, Any]:
    """The states of Python's, numpy's and torch's global generators (CUDA's too, if any)."""
    state = {"python": random.getstate(), "numpy": np.random.get_state(),  # noqa: NPY002
             "torch": th.get_rng_state()}
    if th.cuda.is_available() and th.cuda.is_initialized():
        state["cuda"] = th.cuda.get_rng_state_all()
    return state


def restore_global_rng(state: dict[str, Any]) -> None:
    """Set the global generators to ``state`` (from :func:`capture_global_rng`)."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002 - SB3 draws from the global RNG
    th.set_rng_state(state["torch"])
    if "cuda" in state and th.cuda.is_available():
        th.cuda.set_rng_state_all(state["cuda"])


def as_callback(callback: MaybeCallback):
    """An SB3 ``BaseCallback`` of ``callback`` (None: one that does nothing)."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback

    if callback is None:
        return CallbackList([])
    if isinstance(callback, (list, tuple)):
        return CallbackList(list(callback))
    if isinstance(callback, BaseCallback):
        return callback
    if callable(callback):
        return ConvertCallback(callback)
    raise SettingsError(f"callback must be an SB3 BaseCallback, a list of them or a function "
                        f"(locals, globals) -> bool, got {type(callback).__name__}")


def _zip_path(path: str | os.PathLike) -> str:
    path = os.fspath(path)
    return path if os.path.splitext(path)[1] else path + ".zip"


def is_learner_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` holds a whole learner written by :meth:`Learner.save`."""
    try:
        with zipfile.ZipFile(os.fspath(path)) as zf:
            return _META in zf.namelist() and _STATE in zf.namelist()
    except (zipfile.BadZipFile, FileNotFoundError, IsADirectoryError):
        return False


def _read_learner(path: str, device: Any) -> tuple[dict[str, Any], Learner]:
    with zipfile.ZipFile(path) as zf:
        meta = json.loads(zf.read(_META))
        if meta.get("format") != SAVE_FORMAT:
            raise ACILError(f"{path}: a saved learner of format {meta.get('format')!r}, not "
                            f"{SAVE_FORMAT!r}; save it again with this version")
        data = zf.read(_STATE)
    map_location = device
    if map_location is None and not th.cuda.is_available():
        map_location = "cpu"
    learner = th.load(io.BytesIO(data), map_location=map_location, weights_only=False)
    return meta, learner


# --------------------------------------------------------------------------- base class
class Learner:
    """Base of every learner: the env source, the demonstrations, seeding, the logger, and
    ``learn`` / ``predict`` / ``save`` / ``load``.

    A subclass's ``__init__`` calls :meth:`_setup` and :meth:`_set_demonstrations`, and it
    implements :attr:`num_timesteps`, :attr:`checkpoint` and :meth:`_learn` (the loop to an
    absolute timestep target, calling ``callback.on_step()`` once per unit and stopping when it
    returns False). Keyword settings of every ``__init__`` are checked against the class's known
    settings before the constructor runs.
    """

    #: What ``learn``'s ``total_timesteps`` counts.
    timestep_unit = "env steps"
    #: When the callback's ``on_step`` is called.
    callback_unit = "env step"

    # ----------------------------------------------------------------- settings check
    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None or getattr(init, "_checks_settings", False):
            return

        @functools.wraps(init)
        def checked_init(self, *args: Any, **settings: Any) -> None:
            outermost = not self.__dict__.get("_constructing", False)
            if outermost:
                self._constructing = True
                check_known(type(self).__name__, settings, known_settings(type(self)))
            init(self, *args, **settings)
            if outermost:
                del self._constructing
                self._in_learn = False
                self._global_rng = capture_global_rng()

        checked_init._checks_settings = True
        cls.__init__ = checked_init

    # ----------------------------------------------------------------- construction
    def _setup(self, env: Any, *, seed: int, constraint: Any, device: Any,
               log_dir: str | os.PathLike | None, log_formats: Sequence[str],
               verbose: int) -> None:
        """Seeds (``rng``, ``torch_gen``, torch's global generator), device, the env source
        (:attr:`env_source`; None when ``env`` is None) and the logger."""
        owner = type(self).__name__
        at_least(owner, 0, seed=seed)
        at_least(owner, 0, verbose=verbose)
        self.seed = int(seed)
        self.device = get_device(device)
        self.rng = np.random.default_rng(self.seed)
        th.manual_seed(self.seed)
        self.torch_gen = th.Generator().manual_seed(self.seed)
        self.env_source = None if env is None else EnvSource(env, constraint, owner=owner)
        self.log_dir = None if log_dir is None else os.fspath(log_dir)
        self.log_formats = tuple(log_formats)
        self.verbose = int(verbose)
        self.logger: Logger = make_logger(self.log_dir, self.log_formats,
                                          stdout=bool(self.verbose))

    def _set_demonstrations(self, demonstrations: Any, observation_space: Any,
                            action_space: Any, *, check_action_bounds: bool,
                            expert_actions: str = "raw") -> None:
        """The spaces, the demos as checked ``Transitions`` (:attr:`demos`) and, when they come
        as trajectories, :attr:`expert_trajectories` (the default ``d_dtw`` reference).

        ``expert_actions="projected"`` replaces every demo action by its projection onto the
        env's constraint at the demo's state (what the constrained robot could have applied
        there); ``"raw"`` keeps the actions as recorded.

        Raises:
            DatasetError: demos that do not fit the spaces.
            SettingsError: ``"projected"`` for an env that enforces no constraint.
        """
        from baselines.common import as_trajectories, as_transitions, load_demonstrations

        demonstrations = load_demonstrations(demonstrations)
        self.observation_space, self.action_space = observation_space, action_space
        self.demos = as_transitions(demonstrations, observation_space, action_space,
                                    check_action_bounds=check_action_bounds)
        self.expert_trajectories = None if hasattr(demonstrations, "obs") else \
            as_trajectories(demonstrations)
        if expert_actions == "projected":
            self.demos = self._project_demo_actions(self.demos)

    def _project_demo_actions(self, demos: Any) -> Any:
        """``demos`` with each action projected at its own state by the env's constraint."""
        import dataclasses

        constraint = None if self.env_source is None else self.env_source.active_constraint()
        if constraint is None:
            raise SettingsError(f"{type(self).__name__}: expert_actions='projected' needs an "
                                "env that enforces a constraint (an ACIL task, or constraint=)")
        obs = demos.obs if constraint.needs_obs else None
        acts = np.asarray(constraint.project(obs, demos.acts), dtype=np.asarray(demos.acts).dtype)
        return dataclasses.replace(demos, acts=acts)

    # ----------------------------------------------------------------- what subclasses give
    @property
    def num_timesteps(self) -> int:
        """Timesteps learnt so far (:attr:`timestep_unit`)."""
        raise NotImplementedError

    @property
    def env_steps(self) -> int:
        """Env steps taken so far (evaluation excluded)."""
        return self.num_timesteps

    @property
    def checkpoint(self) -> Any:
        """What :meth:`predict` uses and :meth:`save_policy` writes (an SB3 algorithm or
        policy; None before there is one)."""
        raise NotImplementedError

    def _learn(self, target: int, callback: Any) -> None:
        """Learn until :attr:`num_timesteps` reaches ``target`` (never beyond it)."""
        raise NotImplementedError

    @classmethod
    def _load_checkpoint(cls, path: str, device: Any) -> Any:
        """Read what :meth:`save_policy` wrote (subclasses)."""
        raise NotImplementedError

    def _device_holders(self) -> list[Any]:
        """Objects with a ``device`` attribute to update when loading on another device."""
        return []

    def _after_load(self) -> None:
        """Reattach what pickling dropped (subclasses)."""

    # ----------------------------------------------------------------- protocol
    @property
    def policy(self) -> Any:
        """The SB3 policy (None before there is one)."""
        checkpoint = self.checkpoint
        return getattr(checkpoint, "policy", checkpoint)

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, Any]:
        """SB3's ``predict``: ``observation (obs_dim,)`` or ``(n, obs_dim)`` -> ``(action
        (act_dim,) or (n, act_dim), state)``; the action is the policy's (the env's constraint
        wrapper projects it when it is executed).

        Raises:
            ACILError: no policy yet (BCO before its first iteration).
        """
        checkpoint = self.checkpoint
        if checkpoint is None:
            raise ACILError(f"{type(self).__name__} has no policy yet; call learn() first")
        return checkpoint.predict(observation, state=state, episode_start=episode_start,
                                  deterministic=deterministic)

    def learn(self: LearnerT, total_timesteps: int, callback: MaybeCallback = None
              ) -> LearnerT:
        """Learn for ``total_timesteps`` more timesteps (:attr:`timestep_unit`).

        Args:
            total_timesteps: timesteps to add (>= 1); the learner never goes beyond
                ``num_timesteps + total_timesteps`` (one that learns in rounds stops at the last
                whole round that fits).
            callback: an SB3 callback, a list of them, or ``f(locals, globals) -> bool``; its
                ``on_step`` is called once per :attr:`callback_unit`.

        Returns:
            self.
        """
        at_least(type(self).__name__, 1, total_timesteps=total_timesteps)
        callback = as_callback(callback)
        callback.init_callback(self)
        target = self.num_timesteps + int(total_timesteps)
        with self._own_global_rng():
            callback.on_training_start(locals(), globals())
            self._learn(target, callback)
            callback.on_training_end()
            self._dump_logs(self.num_timesteps)
        return self

    @contextmanager
    def _own_global_rng(self):
        outer = capture_global_rng()
        restore_global_rng(self._global_rng)
        self._in_learn = True
        try:
            yield
        finally:
            self._in_learn = False
            self._global_rng = capture_global_rng()
            restore_global_rng(outer)

    def _dump_logs(self, step: int) -> None:
        """Dump the logger at ``step`` if anything was recorded since the last dump."""
        if self.logger.name_to_value:
            self.logger.dump(step)

    def set_logger(self, logger: Logger) -> None:
        """Record to ``logger`` from now on (subclasses pass it to their SB3 algorithms)."""
        self.logger = logger

    def get_env(self) -> Any:
        """The training env (a VecEnv for the SB3-based learners; None for BC)."""
        return None

    def make_eval_env(self) -> Any:
        """A new env like the training one (same constraint), for evaluation.

        Raises:
            ACILError: the learner was built without an env, or from an instance that cannot
                be rebuilt (then give the callback an ``eval_env``).
        """
        if self.env_source is None:
            raise ACILError(f"{type(self).__name__} was built from spaces, not an env; give "
                            "the evaluation an env (EvalCallback(eval_env=...))")
        return self.env_source.make()

    def close(self) -> None:
        """Close the training env and the logger."""
        env = self.get_env()
        if env is not None:
            env.close()
        self.logger.close()

    # ----------------------------------------------------------------- checkpoints
    def save_policy(self, path: str | os.PathLike) -> None:
        """Write what :meth:`predict` needs with SB3's own save (read it with
        :meth:`load_policy`, or the SB3 class's ``load``)."""
        checkpoint = self.checkpoint
        if checkpoint is None:
            raise ACILError(f"{type(self).__name__} has no policy yet; call learn() first")
        os.makedirs(os.path.dirname(os.path.abspath(os.fspath(path))), exist_ok=True)
        checkpoint.save(os.fspath(path))

    @classmethod
    def load_policy(cls, path: str | os.PathLike, device: str | th.device = "cpu") -> Any:
        """What :meth:`save_policy` wrote (an SB3 algorithm or policy, with ``predict``); a
        whole saved learner (:meth:`save`) gives its checkpoint, with no env built."""
        path = os.fspath(path)
        if is_learner_file(path):
            with loading_envs(skip=True):
                _, learner = _read_learner(path, get_device(device))
            return learner.checkpoint
        return cls._load_checkpoint(path, device)

    def save(self, path: str | os.PathLike) -> None:
        """Save the whole learner (as SB3: ``path`` gets ``.zip`` when it has no suffix).

        What a resumed run needs is kept: the nets and their optimisers, replay / rollout /
        discriminator buffers, counters, the numpy and torch generators, the global-RNG
        stream, and the training env as its record of resets and actions (replayed by
        :meth:`load`). Loggers are not saved (a loaded learner records nothing until
        :meth:`set_logger`).
        """
        path = _zip_path(path)
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        logger = self.logger
        stored_rng = self._global_rng
        if self._in_learn:  # saved from a callback: the stream as it is now
            self._global_rng = capture_global_rng()
        self.set_logger(make_logger(None))
        try:
            buffer = io.BytesIO()
            th.save(self, buffer, pickle_module=_cloudpickle())
        finally:
            self.set_logger(logger)
            self._global_rng = stored_rng
        meta = {"format": SAVE_FORMAT, "class": f"{type(self).__module__}.{type(self).__name__}",
                "num_timesteps": int(self.num_timesteps), "versions": _versions()}
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(_META, json.dumps(meta, indent=1))
            zf.writestr(_STATE, buffer.getvalue())

    @classmethod
    def load(cls: type[LearnerT], path: str | os.PathLike, env: Any = None,
             device: str | th.device | None = None) -> LearnerT:
        """A learner saved by :meth:`save`, ready to continue.

        Args:
            path: the file (``.zip`` added when missing, as SB3).
            env: the env to continue in (None: rebuilt from the saved id or spec). An id is
                wrapped with the learner's own constraint; an instance is used as it is. Either
                way the saved record of resets and actions is replayed through it first.
            device: the torch device to load on (default: the saved one; CPU without CUDA).

        Raises:
            ACILError: not a saved learner, or one of another class.
        """
        path = os.fspath(path)
        if not os.path.exists(path) and os.path.exists(path + ".zip"):
            path += ".zip"
        if not is_learner_file(path):
            raise ACILError(f"{path} is not a learner saved by Learner.save (a policy file? "
                            "read it with load_policy)")
        with loading_envs(env):
            meta, learner = _read_learner(path, None if device is None else get_device(device))
        if not isinstance(learner, cls):
            raise ACILError(f"{path} holds a {meta['class']}, not a {cls.__name__}; load it "
                            f"with {meta['class'].rsplit('.', 1)[-1]}.load")
        if env is not None and learner.env_source is not None:
            learner.env_source = learner.env_source.replaced_by(env)
        if device is not None:
            learner._set_device(get_device(device))
        learner._after_load()
        return learner

    def _set_device(self, device: th.device) -> None:
        self.device = device
        for holder in self._device_holders():
            if holder is not None:
                holder.device = device


def _cloudpickle():
    import cloudpickle

    return cloudpickle


def _versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3

    return {"python": sys.version.split()[0], "torch": th.__version__,
            "numpy": np.__version__, "stable_baselines3": stable_baselines3.__version__,
            "gymnasium": gymnasium.__version__}
