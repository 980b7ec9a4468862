"""Where a learner's environment comes from, and how a saved learner gets it back.

* :class:`EnvSource`: what the learner was given as ``env``: an ACIL task id or label (already
  constrained), any registered Gymnasium id or an env instance, plus an optional user
  :class:`~acgym.constraints.Constraint` that it wraps around them with
  :class:`~acgym.wrappers.ActionConstraintWrapper` (projection mode). Every action a learner
  executes goes through that wrapper, so it is feasible.
* :class:`ReplayableEnv`: records every ``reset`` and ``step`` of the training env. Pickled, it
  keeps that record instead of the simulator; unpickled, it builds a fresh env from its
  :class:`EnvSource` and replays the record, which brings a deterministic env (MuJoCo,
  classic control, Maze2d) back to the same state, episode in progress included. That is how a
  saved learner resumes exactly where it stopped.
* :func:`make_vec_env`: SB3's ``make_vec_env`` over a source (``Monitor`` around each
  :class:`ReplayableEnv`).

Example:
    >>> import gymnasium as gym
    >>> from acgym.constraints import Box
    >>> source = EnvSource("Pendulum-v1", constraint=Box(1, 0.5))
    >>> env = source.make()                  # ActionConstraintWrapper(gym.make("Pendulum-v1"))
    >>> env.action_space.shape
    (1,)
"""

from __future__ import annotations

import contextlib
import contextvars
import copy
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np

from acgym.errors import ACILError
from baselines.settings import SettingsError


def constraint_wrapper(env: gym.Env) -> Any:
    """The :class:`~acgym.wrappers.ActionConstraintWrapper` inside ``env`` (None if none)."""
    from acgym.wrappers import ActionConstraintWrapper

    while True:
        if isinstance(env, ActionConstraintWrapper):
            return env
        if not isinstance(env, gym.Wrapper):
            return None
        env = env.env


class EnvSource:
    """An env id or instance, with the constraint to wrap around it.

    Args:
        env: an ACIL task id or label (``"ACIL/Maze2d-MB-v0"``, ``"M+B"``: built constrained),
            a registered Gymnasium id (``"Pendulum-v1"``), or a ``gymnasium.Env`` (used as it is
            for training; copies for evaluation are rebuilt from its ``spec``).
        constraint: a constraint to enforce with ``ActionConstraintWrapper`` (None: the env's
            own, if any). Not allowed with an ACIL task (it has its own) or an env that already
            holds a constraint wrapper.
        owner: who asks, for error messages.

    Raises:
        SettingsError: an unknown id, a wrong type, or a second constraint.
    """

    def __init__(self, env: str | gym.Env, constraint: Any = None, owner: str = "learner"
                 ) -> None:
        import acgym
        from acgym.constraints import Constraint
        from acgym.errors import UnknownTaskError

        if constraint is not None and not isinstance(constraint, Constraint):
            raise SettingsError(f"{owner}: constraint must be an acgym Constraint (e.g. "
                                f"acgym.constraints.Box(1, 0.5)), got {type(constraint).__name__}")
        self.constraint = constraint
        self.id: str | None = None
        self.spec: Any = None
        self.task: str | None = None
        self._instance: gym.Env | None = None
        self._own_constraint: Any = None  # the constraint inside a given instance's wrapper
        if isinstance(env, str):
            try:
                task = acgym.get_task(env)
            except UnknownTaskError:
                task = None
            if task is not None:
                if constraint is not None:
                    raise SettingsError(
                        f"{owner}: {task.label} ({task.id}) has its own constraint "
                        f"({task.formula}); for another one give its base env {task.base_id!r} "
                        "with constraint=...")
                self.id = self.task = task.id
            elif env in gym.registry:
                self.id = env
            else:
                raise SettingsError(
                    f"{owner}: unknown env {env!r}: neither an ACIL task (ids "
                    f"{sorted(acgym.TASKS)} or their labels) nor a registered Gymnasium id")
        elif isinstance(env, gym.Env):
            if constraint is not None and constraint_wrapper(env) is not None:
                raise SettingsError(f"{owner}: the env already holds an ActionConstraintWrapper; "
                                    "leave constraint=None or pass the unwrapped env")
            self._instance = env
            wrapper = constraint_wrapper(env)
            self._own_constraint = None if wrapper is None else wrapper.constraint
            self.spec = env.spec
            if self.spec is not None and self.spec.id in acgym.TASKS:
                self.task = self.spec.id
        else:
            raise SettingsError(
                f"{owner}: env must be an env id (an ACIL task such as 'M+B', or a registered "
                f"Gymnasium id such as 'Pendulum-v1') or a gymnasium.Env, got "
                f"{type(env).__name__}")

    @property
    def label(self) -> str:
        """The id (or the instance's spec id, or its class name), for messages."""
        if self.id is not None:
            return self.id
        if self.spec is not None:
            return self.spec.id
        return type(self._instance).__name__ if self._instance is not None else "env"

    @property
    def has_instance(self) -> bool:
        """Whether an env instance was given (and not yet taken by :meth:`take`)."""
        return self._instance is not None

    def _wrap(self, env: gym.Env) -> gym.Env:
        if self.constraint is None:
            return env
        from acgym.wrappers import ActionConstraintWrapper

        return ActionConstraintWrapper(env, self.constraint, mode="project")

    def active_constraint(self) -> Any:
        """The constraint the learner's env enforces: the one given, an ACIL task's own, or
        the one inside a given instance's wrapper (None when the env enforces none)."""
        if self.constraint is not None:
            return self.constraint
        if self._own_constraint is not None:
            return self._own_constraint
        if self.task is not None:
            import acgym

            return acgym.get_task(self.task).make_constraint()
        return None

    def make(self) -> gym.Env:
        """A new env (constrained as the source says), never the given instance.

        Raises:
            ACILError: the source is an instance without a ``spec`` to rebuild it from.
        """
        if self.id is not None:
            return self._wrap(gym.make(self.id))
        if self.spec is None:
            raise ACILError(
                f"cannot build another {self.label}: the env instance has no spec (it was not "
                "made with gymnasium.make); register it and pass its id, or pass the env "
                "(evaluation: EvalCallback(eval_env=...); a saved learner: load(path, env=...))")
        try:
            return self._wrap(gym.make(self.spec))
        except Exception as exc:  # noqa: BLE001 - any failure to rebuild has the same fix
            raise ACILError(f"cannot rebuild {self.label} from its spec ({exc}); pass the env "
                            "instead") from exc

    def take(self) -> gym.Env:
        """The given instance the first time (wrapped by the constraint, if any); then, or
        for an id, :meth:`make`."""
        if self._instance is not None:
            env, self._instance = self._instance, None
            return self._wrap(env)
        return self.make()

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        """``(observation_space, action_space)`` of the constrained env (built and closed for
        an id; read off the instance, which is kept, otherwise)."""
        if self._instance is not None:
            return self._instance.observation_space, self._instance.action_space
        env = self.make()
        try:
            return env.observation_space, env.action_space
        finally:
            env.close()

    def replaced_by(self, env: str | gym.Env) -> EnvSource:
        """The source of ``env`` (an id keeps this source's constraint; an instance is taken as
        it is)."""
        keep = isinstance(env, str) and env not in _task_ids()
        return EnvSource(env, self.constraint if keep else None)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_instance"] = None  # an instance is not saved; its spec rebuilds it
        return state


def _task_ids() -> set[str]:
    import acgym

    return set(acgym.TASKS) | {t.label for t in acgym.TASKS.values()}


#: While a saved learner loads: ``None`` (rebuild from the saved sources), or a dict with
#: ``"env"`` (the env to resume in, see :meth:`EnvSource.replaced_by`) or ``"skip": True``
#: (build no env: only the policy is wanted).
_LOADING: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar(
    "baselines_env_loading", default=None)


@contextlib.contextmanager
def loading_envs(env: str | gym.Env | None = None, skip: bool = False) -> Iterator[None]:
    """Context of unpickling a learner: its :class:`ReplayableEnv` objects rebuild from ``env``
    (None: their own sources), or build nothing with ``skip``."""
    token = _LOADING.set({"skip": True} if skip else None if env is None else {"env": env,
                                                                               "sources": {}})
    try:
        yield
    finally:
        _LOADING.reset(token)


class ReplayableEnv(gym.Wrapper):
    """Records resets and actions; a pickled copy rebuilds its env and replays them.

    The record is ``(steps so far, seed, options)`` per reset and every action given to
    ``step``; pickling keeps the record and the :class:`EnvSource` (not the simulator);
    unpickling builds a fresh env and replays the record through it, so the env's state, its
    random generator and the episode in progress are those at pickling time whenever the env
    is deterministic given its reset seeds. Replay costs one env step per recorded step (no
    learning).

    Args:
        source: how to build the env again.
        env: the env to wrap (default ``source.take()``).
    """

    def __init__(self, source: EnvSource, env: gym.Env | None = None) -> None:
        super().__init__(source.take() if env is None else env)
        self.source = source
        self._resets: list[tuple[int, int | None, dict | None]] = []
        self._actions: list[np.ndarray] = []

    @property
    def recorded_steps(self) -> int:
        """Steps recorded (and replayed on unpickling)."""
        return len(self._actions)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self._resets.append((len(self._actions), seed, copy.deepcopy(options)))
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        self._actions.append(np.array(action, copy=True))
        return self.env.step(action)

    def __getstate__(self) -> dict[str, Any]:
        actions = np.stack(self._actions) if self._actions else None
        return {"source": self.source, "resets": list(self._resets), "actions": actions}

    def __setstate__(self, state: dict[str, Any]) -> None:
        loading = _LOADING.get()
        source = state["source"]
        if loading is not None and "env" in loading:
            given = loading["env"]
            key = id(source)
            if key not in loading["sources"]:
                loading["sources"][key] = source.replaced_by(given)
            source = loading["sources"][key]
        actions = [] if state["actions"] is None else list(state["actions"])
        if loading is not None and loading.get("skip"):
            self.env = None  # a policy-only load: no simulator
            self.source, self._resets, self._actions = source, state["resets"], actions
            return
        gym.Wrapper.__init__(self, source.take())
        self.source = source
        self._resets, self._actions = [], []
        position = 0
        for at, seed, options in state["resets"]:
            for k in range(position, at):
                self.step(actions[k])
            position = at
            self.reset(seed=seed, options=copy.deepcopy(options))
        for k in range(position, len(actions)):
            self.step(actions[k])


def make_vec_env(source: EnvSource, n_envs: int = 1, seed: int | None = None):
    """SB3's ``make_vec_env``: ``n_envs`` copies of ``source`` (each a ``Monitor`` around a
    :class:`ReplayableEnv`), reset seeds ``seed + rank``.

    Raises:
        SettingsError: ``n_envs > 1`` with an env instance (one instance is one env).
    """
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env

    if source.has_instance and int(n_envs) > 1:
        raise SettingsError(f"n_envs={n_envs} needs an env id (one instance is one env); pass "
                            "the id, or n_envs=1")
    return sb3_make_vec_env(lambda: ReplayableEnv(source), n_envs=int(n_envs), seed=seed)
