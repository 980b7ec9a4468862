"""The eight action-constrained tasks of the ACIL benchmark and their unconstrained bases.

``import acgym`` registers every id here with Gymnasium, so::

    import gymnasium as gym
    import acgym
    env = gym.make("ACIL/Hopper-HM-v0")            # paper bound (10)
    env = gym.make("ACIL/Maze2d-MB-v0", bound=0.07) # constraint-level ablation

Each constrained id is its base env behind :class:`~acgym.wrappers.ActionConstraintWrapper`.
Observation indices are those of the flat observations of the base envs (``docs/tasks.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym

from acgym.constraints import Box, Constraint, L2Groups, MaxPower, Orthoplex
from acgym.errors import UnknownTaskError


@dataclass(frozen=True)
class BaseEnvSpec:
    """An unconstrained environment the experts act in."""

    id: str
    entry_point: str
    act_dim: int
    max_episode_steps: int | None
    source: str
    kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class TaskSpec:
    """One constrained task: a base env and a constraint family with its paper bound."""

    id: str
    label: str
    """The paper's label, e.g. ``"H+M"``."""
    base_id: str
    constraint_name: str
    default_bound: float | tuple[float, ...]
    formula: str
    obs_indices: tuple[int, ...]
    """Observation entries the constraint reads (empty when none)."""
    build: Callable[..., Constraint] = field(repr=False, compare=False)
    score: str = "return"
    """What the paper's return column reports for this task, and so what every evaluation's
    ``score`` is: ``"success"`` (the success rate, Maze2d) or ``"return"`` (the mean episode
    return; Wipe too, although its env also reports ``info["success"]``)."""

    def make_constraint(self, bound=None) -> Constraint:
        """The constraint at ``bound`` (default: the paper's)."""
        return self.build(self.default_bound if bound is None else bound)


BASE_ENVS: dict[str, BaseEnvSpec] = {
    spec.id: spec
    for spec in (
        BaseEnvSpec("ACIL/Maze2d-v0", "acgym.envs.maze:Maze2dEnv", 2, None,
                    "gymnasium-robotics PointMaze_Medium-v3 (D4RL maze2d-medium protocol)"),
        BaseEnvSpec("ACIL/Hopper-v0", "gymnasium.envs.mujoco.hopper_v5:HopperEnv", 3, 1000,
                    "gymnasium Hopper-v5"),
        BaseEnvSpec("ACIL/HalfCheetah-v0", "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
                    6, 1000, "gymnasium HalfCheetah-v5"),
        BaseEnvSpec("ACIL/Wipe-v0", "acgym.envs.wipe:WipeEnv", 6, None,
                    "robosuite 1.5 Wipe, Panda, OSC pose control"),
    )
}

_W_L2_GROUPS = ((0, 1, 2), (3, 4, 5))

TASKS: dict[str, TaskSpec] = {
    spec.id: spec
    for spec in (
        TaskSpec("ACIL/Maze2d-MB-v0", "M+B", "ACIL/Maze2d-v0", "box", 0.1,
                 "|a_i| <= 0.1", (), lambda b: Box(2, b), score="success"),
        TaskSpec("ACIL/Maze2d-MO-v0", "M+O", "ACIL/Maze2d-v0", "orthoplex", 0.5,
                 "|vx a_1| + |vy a_2| <= 0.5", (2, 3), lambda b: Orthoplex(2, (2, 3), b),
                 score="success"),
        TaskSpec("ACIL/Hopper-HB-v0", "H+B", "ACIL/Hopper-v0", "box", 0.9,
                 "|a_i| <= 0.9", (), lambda b: Box(3, b)),
        TaskSpec("ACIL/Hopper-HM-v0", "H+M", "ACIL/Hopper-v0", "max_power", 10.0,
                 "sum_i max(w_i a_i, 0) <= 10, w = joint velocities", (8, 9, 10),
                 lambda b: MaxPower(3, (8, 9, 10), b)),
        TaskSpec("ACIL/HalfCheetah-HCB-v0", "HC+B", "ACIL/HalfCheetah-v0", "box", 0.5,
                 "|a_i| <= 0.5", (), lambda b: Box(6, b)),
        TaskSpec("ACIL/HalfCheetah-HCO-v0", "HC+O", "ACIL/HalfCheetah-v0", "orthoplex", 10.0,
                 "sum_i |w_i a_i| <= 10, w = joint velocities", tuple(range(11, 17)),
                 lambda b: Orthoplex(6, range(11, 17), b)),
        TaskSpec("ACIL/Wipe-WB-v0", "W+B", "ACIL/Wipe-v0", "box", 0.3,
                 "|a_i| <= 0.3", (), lambda b: Box(6, b)),
        TaskSpec("ACIL/Wipe-WL2-v0", "W+L2", "ACIL/Wipe-v0", "l2_groups", (0.5, 0.05),
                 "a1^2 + a2^2 + a3^2 <= 0.5 and a4^2 + a5^2 + a6^2 <= 0.05", (),
                 lambda b: L2Groups(6, _W_L2_GROUPS, b)),
    )
}

_BY_LABEL = {spec.label: spec for spec in TASKS.values()}
_BY_LABEL["W+L"] = TASKS["ACIL/Wipe-WL2-v0"]  # the paper's tables write "W+L"


def get_task(name: str) -> TaskSpec:
    """Look a task up by id (``"ACIL/Hopper-HM-v0"``) or paper label (``"H+M"``)."""
    if name in TASKS:
        return TASKS[name]
    if name in _BY_LABEL:
        return _BY_LABEL[name]
    raise UnknownTaskError(
        f"unknown task {name!r}; known ids: {sorted(TASKS)}; labels: {sorted(_BY_LABEL)}"
    )


def score_metric(task: str | gym.Env) -> str | None:
    """``"success"`` or ``"return"``: what a benchmark task's ``score`` reports
    (:attr:`TaskSpec.score`).

    ``task`` is a task id or label, a base env id, or an env made from one of them (read from
    its ``spec.id``). None for anything else: the caller then scores by success where the env
    reports it and by return otherwise.
    """
    if isinstance(task, gym.Env):
        spec = getattr(task, "spec", None)
        task = getattr(spec, "id", None)
        if task is None:
            return None
    if task in TASKS or task in _BY_LABEL:
        return get_task(task).score
    scores = {spec.score for spec in TASKS.values() if spec.base_id == task}
    return scores.pop() if len(scores) == 1 else None


def make_constrained_env(task: str, bound=None, mode: str = "project",
                         **base_kwargs) -> gym.Env:
    """Entry point of every constrained id: the base env behind the constraint wrapper.

    Args:
        task: a task id or label.
        bound: the constraint's right-hand side (W+L2: the two squared-norm bounds);
            default the paper's.
        mode: ``"project"`` (infeasible actions are projected) or ``"raise"``.
        **base_kwargs: passed to the base env (e.g. ``horizon`` for Wipe).
    """
    from acgym.wrappers import ActionConstraintWrapper

    spec = get_task(task)
    base = gym.make(spec.base_id, disable_env_checker=True, **base_kwargs)
    return ActionConstraintWrapper(base, spec.make_constraint(bound), mode=mode)


def register_tasks() -> None:
    """Register the twelve ids with Gymnasium (idempotent; called by ``import acgym``)."""
    for spec in BASE_ENVS.values():
        if spec.id not in gym.registry:
            gym.register(spec.id, entry_point=spec.entry_point,
                         max_episode_steps=spec.max_episode_steps, kwargs=dict(spec.kwargs))
    for spec in TASKS.values():
        if spec.id not in gym.registry:
            gym.register(spec.id, entry_point="acgym.tasks:make_constrained_env",
                         kwargs={"task": spec.id})
