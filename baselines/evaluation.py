"""Evaluation of any SB3-style policy on a constrained task: return, success, ``d_dtw``.

The env is the task's constrained env (:func:`acgym.make_constrained_env`, projection mode), so
a policy trained on infeasible (original) demonstrations is scored "projected": every action it
proposes is projected onto the feasible set before the simulator sees it. Episode ``k`` starts
from ``env.reset(seed=seed + k)`` (random initial states, reproducible).

Example:
    >>> from baselines.evaluation import evaluate_policy
    >>> result = evaluate_policy(policy, "M+B", n_episodes=20, seed=100,
    ...                          expert_trajectories=dataset)    # doctest: +SKIP
    >>> result.summary()["success_mean"]                          # doctest: +SKIP
"""

from __future__ import annotations

import inspect
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from acgym.dtw import MinMaxNormalizer, d_dtw_rollouts, metric_normalizer
from acgym.errors import ACILError
from acgym.tasks import score_metric
from baselines.inference import deterministic_actor

#: Seed offset used by the learners' periodic evaluation, so that evaluation episodes are
#: disjoint from the training env's seeds (training envs are seeded with ``seed``).
EVAL_SEED_OFFSET = 10_000


@dataclass
class EvalResult:
    """Per-episode results of :func:`evaluate_policy`.

    Attributes:
        returns: ``(n,)`` undiscounted episode returns (the env's reward).
        lengths: ``(n,)`` steps per episode.
        successes: ``(n,)`` float 0/1, whether ``info["success"]`` was true on some step; None
            when the env reports no ``success``.
        d_dtw: ``(n,)`` ``d_dtw`` of each rollout against the experts; None without experts.
        projection_rate: fraction of all executed actions that the wrapper projected.
        rollouts: ``n`` observation sequences, each ``(T_k + 1, obs_dim)``.
        seeds: ``(n,)`` the reset seed of each episode.
        score_metric: ``"success"`` or ``"return"``, what :attr:`score` reports (the task's
            :attr:`acgym.tasks.TaskSpec.score`); None: the success rate where the env reports
            success, else the mean return.
        ends: ``n`` strings, how each episode ended: ``"terminated"``, ``"truncated"`` (the
            env's time limit) or ``"max_steps"`` (``evaluate_policy``'s own limit); a
            termination is followed by the boolean ``info`` entries that were true on its last
            step, e.g. ``"terminated: arm_contact, joint_limit"`` on Wipe
            (:func:`episode_end`).
    """

    returns: np.ndarray
    lengths: np.ndarray
    successes: np.ndarray | None
    d_dtw: np.ndarray | None
    projection_rate: float
    rollouts: list[np.ndarray] = field(repr=False, default_factory=list)
    seeds: np.ndarray | None = None
    score_metric: str | None = None
    ends: list[str] = field(default_factory=list)

    @property
    def n_episodes(self) -> int:
        """Number of episodes ``n``."""
        return int(len(self.returns))

    @property
    def score(self) -> float:
        """The paper's "return" column: the success rate on Maze2d, the mean return on the
        other tasks (:attr:`score_metric`)."""
        if self.score_metric == "return":
            return float(np.mean(self.returns))
        if self.successes is not None:
            return float(np.mean(self.successes))
        return float(np.mean(self.returns))

    def summary(self) -> dict[str, float]:
        """Means and stds (over episodes) as plain floats; ``nan`` for missing metrics."""

        def ms(x: np.ndarray | None) -> tuple[float, float]:
            if x is None or len(x) == 0:
                return float("nan"), float("nan")
            return float(np.mean(x)), float(np.std(x))

        out: dict[str, float] = {"n_episodes": float(self.n_episodes)}
        for name, values in (("return", self.returns), ("success", self.successes),
                             ("d_dtw", self.d_dtw), ("length", self.lengths)):
            out[f"{name}_mean"], out[f"{name}_std"] = ms(values)
        out["score"] = self.score
        out["projection_rate"] = float(self.projection_rate)
        return out

    def per_episode(self) -> dict[str, list | None]:
        """Every episode's ``returns``, ``successes``, ``d_dtw``, ``lengths`` and ``ends`` as
        plain lists (None for a missing metric), as a cell's ``result.json`` stores them."""
        return {"returns": self.returns.tolist(),
                "successes": None if self.successes is None else self.successes.tolist(),
                "d_dtw": None if self.d_dtw is None else self.d_dtw.tolist(),
                "lengths": self.lengths.tolist(),
                "ends": list(self.ends)}

    def end_counts(self) -> dict[str, int]:
        """How many episodes ended each way (:attr:`ends`), most frequent first."""
        counts = Counter(self.ends)
        return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def episode_end(terminated: bool, truncated: bool, info: dict) -> str:
    """How an episode ended, from its last ``step``: ``"terminated"`` plus the names of the
    ``info`` entries that are boolean and true (the env's own reasons, such as Wipe's
    ``arm_contact`` and ``joint_limit``, or ``success``), ``"truncated"``, or ``"max_steps"``
    when neither (the caller stopped it)."""
    if terminated:
        reasons = sorted(k for k, v in info.items()
                         if isinstance(v, (bool, np.bool_)) and v and k != "TimeLimit.truncated")
        return "terminated" + (f": {', '.join(reasons)}" if reasons else "")
    if truncated:
        return "truncated"
    return "max_steps"


def _expert_states(expert_trajectories: Any) -> list[np.ndarray]:
    from baselines.common import as_trajectories

    if isinstance(expert_trajectories, Sequence) and expert_trajectories and isinstance(
        expert_trajectories[0], np.ndarray
    ):
        return [np.asarray(e, dtype=np.float64) for e in expert_trajectories]
    return [np.asarray(t.obs, dtype=np.float64) for t in as_trajectories(expert_trajectories)]


def make_eval_env(task: str | gym.Env) -> gym.Env:
    """The constrained env of ``task`` (an id or a paper label), in projection mode.

    An ``gym.Env`` is returned as it is.
    """
    if isinstance(task, gym.Env):
        return task
    import acgym

    spec = acgym.get_task(task)
    return gym.make(spec.id)


def evaluate_policy(
    policy: Any,
    task: str | gym.Env,
    n_episodes: int = 10,
    seed: int = 0,
    expert_trajectories: Any = None,
    deterministic: bool = True,
    *,
    normalizer: MinMaxNormalizer | None = None,
    max_steps: int | None = None,
) -> EvalResult:
    """Run ``n_episodes`` episodes of ``policy`` in the constrained env of ``task``.

    Args:
        policy: anything with SB3's ``predict(obs, deterministic=...) -> (action, state)``
            (a policy or an algorithm); ``obs`` is one ``(obs_dim,)`` observation. If
            ``predict`` takes ``state`` and ``episode_start`` (SB3's signature), they are passed
            as SB3's own evaluation loop does (stateful experts reset on episode starts).
            With ``deterministic=True``, an SB3 policy that
            :func:`baselines.inference.deterministic_actor` covers is run through it (the same
            actions, bit for bit, at a fraction of ``predict``'s cost).
        task: a task id or label (``"ACIL/Maze2d-MB-v0"``, ``"M+B"``), or a built env (used as
            it is, not closed).
        n_episodes: episodes; episode ``k`` is reset with ``seed + k``.
        seed: first reset seed.
        expert_trajectories: demos for ``d_dtw`` (a ``Dataset``, list of ``Trajectory``, id,
            path, or list of ``(T_i, obs_dim)`` arrays); None skips ``d_dtw``.
        deterministic: passed to ``predict``.
        normalizer: ``d_dtw``'s normaliser (default :func:`acgym.dtw.metric_normalizer` of the
            experts).
        max_steps: stop an episode after this many steps (default: the env's own limit).

    Returns:
        An :class:`EvalResult`.

    Raises:
        TypeError: ``policy`` has no ``predict``.
        UnknownTaskError: an unknown task.
        ACILError: expert states of another dimension than the env's observations.
    """
    if not callable(getattr(policy, "predict", None)):
        raise TypeError(
            f"policy must have an SB3-style predict(obs, deterministic=...), got "
            f"{type(policy).__name__}"
        )
    if int(n_episodes) < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    try:
        params = inspect.signature(policy.predict).parameters
        recurrent = "episode_start" in params or any(
            p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    except (TypeError, ValueError):
        recurrent = False
    # SB3 policies: the same actions as predict's, without its per-call overhead
    actor = deterministic_actor(policy) if deterministic else None
    own_env = not isinstance(task, gym.Env)
    env = make_eval_env(task)
    metric = score_metric(task if own_env else env)
    returns, lengths, succ, rollouts, ends = [], [], [], [], []
    has_success = True
    n_proj = n_steps = 0
    try:
        for k in range(int(n_episodes)):
            obs, info = env.reset(seed=int(seed) + k)
            states = [np.asarray(obs, dtype=np.float64)]
            ep_ret, ep_len, ep_succ = 0.0, 0, bool(info.get("success", False))
            has_success = has_success and "success" in info
            state, start = None, True
            while True:
                if actor is not None:
                    action = actor(obs)
                elif recurrent:
                    action, state = policy.predict(obs, state=state,
                                                   episode_start=np.array([start]),
                                                   deterministic=deterministic)
                else:
                    action, _ = policy.predict(obs, deterministic=deterministic)
                start = False
                obs, reward, terminated, truncated, info = env.step(np.asarray(action))
                states.append(np.asarray(obs, dtype=np.float64))
                ep_ret += float(reward)
                ep_len += 1
                rec = info.get("acgym")
                if rec is not None:
                    n_proj += int(bool(rec["projected"]))
                n_steps += 1
                if "success" in info:
                    ep_succ = ep_succ or bool(info["success"])
                else:
                    has_success = False
                if terminated or truncated or (max_steps is not None and ep_len >= max_steps):
                    break
            ends.append(episode_end(terminated, truncated, info))
            returns.append(ep_ret)
            lengths.append(ep_len)
            succ.append(float(ep_succ))
            rollouts.append(np.stack(states))
    finally:
        if own_env:
            env.close()
    d = None
    if expert_trajectories is not None:
        experts = _expert_states(expert_trajectories)
        if experts[0].shape[1] != rollouts[0].shape[1]:
            raise ACILError(
                f"expert states have {experts[0].shape[1]} entries but the env's observations "
                f"have {rollouts[0].shape[1]}; give the demos of this task's environment"
            )
        norm = normalizer if normalizer is not None else metric_normalizer(experts)
        d = d_dtw_rollouts(rollouts, experts, normalizer=norm)
    return EvalResult(
        returns=np.asarray(returns),
        lengths=np.asarray(lengths, dtype=np.int64),
        successes=np.asarray(succ) if has_success else None,
        d_dtw=d,
        projection_rate=n_proj / max(n_steps, 1),
        rollouts=rollouts,
        seeds=np.arange(int(seed), int(seed) + int(n_episodes)),
        score_metric=metric,
        ends=ends,
    )
