"""DTWIL results in the paper's layout: expert, projected BC, surrogate data, DTWIL+BC, d_DTW.

For each finished DTWIL run folder (``acil surrogate --out DIR``; one per seed) of a task:

- **projected BC**: BC on the original expert demos, evaluated behind the projection wrapper;
- **surrogate**: the surrogate demonstrations themselves (their mean return; Maze2d: the share
  that reached the goal);
- **DTWIL+BC**: BC on the surrogate demos;

both BC policies trained with the same number of gradient steps and seed, and evaluated on
``episodes`` episodes from random initial states (episode ``k`` reset with seed
``10_000 + k``), reporting the paper's score (Maze2d: success rate, else return) and
``d_DTW`` against the expert demos (``docs/metrics.md``). Mean +- std over the runs (seeds).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

EVAL_SEED = 10_000
#: BC's gradient steps in the DTWIL table (both columns)
DEFAULT_BC_BATCHES = 10_000


def _bc_policy(env, demos, seed: int, n_batches: int, bc_kwargs: dict | None = None,
               ensemble: int = 1):
    """BC on ``demos``; with ``ensemble`` K > 1 a :class:`~baselines.ensemble.MeanActionEnsemble`
    of K BC policies of seeds ``seed + 1000 * k`` (k = 0..K-1; member 0 is the single BC of
    ``seed``). ``bc_kwargs`` go to :class:`~baselines.bc.BC` (e.g. ``obs_noise``)."""
    from baselines.bc import BC
    from baselines.ensemble import MeanActionEnsemble

    if int(ensemble) < 1:
        raise ValueError(f"ensemble must be >= 1 BC policies, got {ensemble}")
    members = []
    for k in range(int(ensemble)):
        bc = BC(env, demos, seed=seed + 1000 * k, device="cpu", **(bc_kwargs or {}))
        bc.learn(n_batches)  # gradient steps
        members.append(bc.policy)
    return members[0] if len(members) == 1 else MeanActionEnsemble(members)


def bc_summary(env, demos, seed: int, n_batches: int, episodes: int, experts,
               normalizer, bc_kwargs: dict | None = None, ensemble: int = 1) -> dict:
    """Train BC on ``demos`` and evaluate it behind the projection of ``env``'s task on
    ``episodes`` episodes (reset seeds ``EVAL_SEED + k``); the evaluation's summary (``score``,
    ``d_dtw_mean`` against ``experts``, ``projection_rate``, ...). ``bc_kwargs`` and
    ``ensemble``: as :func:`_bc_policy`."""
    from baselines.evaluation import evaluate_policy

    policy = _bc_policy(env, demos, seed, n_batches, bc_kwargs, ensemble)
    return evaluate_policy(policy, env.spec.id, n_episodes=episodes, seed=EVAL_SEED,
                           expert_trajectories=experts, normalizer=normalizer).summary()


def add_bc_arguments(parser) -> None:
    """``--bc-seeds``, ``--bc-batches``, ``--bc KEY=VALUE``, ``--bc-ensemble``, ``--episodes``
    and ``--out`` of the BC scripts (read the BC settings back with :func:`bc_settings`)."""
    parser.add_argument("--bc-seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--bc-batches", type=int, default=DEFAULT_BC_BATCHES)
    parser.add_argument("--bc", action="append", metavar="KEY=VALUE",
                        help="a baselines.bc.BC setting, e.g. --bc obs_noise=0.1 (repeatable)")
    parser.add_argument("--bc-ensemble", type=int, default=1,
                        help="evaluate the mean action of this many BC policies per seed")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", default=None)


#: Packages whose versions change BC's numbers (recorded with each result by the BC scripts).
RESULT_PACKAGES = ("numpy", "torch", "gymnasium", "mujoco", "stable_baselines3")


def package_versions() -> dict[str, str]:
    """``{package: version}`` of :data:`RESULT_PACKAGES` in this environment."""
    import importlib

    return {name: importlib.import_module(name).__version__ for name in RESULT_PACKAGES}


def settings_record(settings: dict, n_batches: int = DEFAULT_BC_BATCHES) -> dict:
    """What a result row records of :func:`bc_settings` and BC's ``n_batches``: ``bc``,
    ``bc_ensemble`` and ``bc_batches`` where they are not the defaults (so default rows keep
    their old keys), and the package versions."""
    out = {}
    if int(n_batches) != DEFAULT_BC_BATCHES:
        out["bc_batches"] = int(n_batches)
    if settings["bc_kwargs"]:
        out["bc"] = dict(settings["bc_kwargs"])
    if settings["ensemble"] != 1:
        out["bc_ensemble"] = settings["ensemble"]
    out["packages"] = package_versions()
    return out


def bc_settings(args) -> dict:
    """The ``bc_kwargs`` and ``ensemble`` of :func:`bc_summary` from :func:`add_bc_arguments`'s
    parsed ``args`` (``--bc`` values parsed as JSON, as ``acil surrogate --planner``)."""
    from acil.settings import parse_settings

    return {"bc_kwargs": parse_settings(args.bc, "--bc"), "ensemble": args.bc_ensemble}


def surrogate_score(returns, success_rate: bool) -> float:
    """The score of surrogate trajectories of returns ``returns`` ``(N,)``: their mean return,
    or for a success-rate task (:attr:`acgym.tasks.TaskSpec.score`: Maze2d, whose sparse
    reward is 1 at the goal) the share with a positive return."""
    returns = np.asarray(returns, dtype=float)
    return float(np.mean(returns > 0)) if success_rate else float(np.mean(returns))


def evaluate_run(run_dir, experts, n_batches: int = DEFAULT_BC_BATCHES,
                 episodes: int = 50) -> dict:
    """Scores of one DTWIL run folder (its seed is read from its checkpoint)."""
    import gymnasium as gym

    import acgym.datasets as datasets
    from acgym.dtw import metric_normalizer

    run_dir = Path(run_dir)
    state = json.loads((run_dir / "dtwil" / "state.json").read_text())
    from acgym.tasks import get_task

    spec = get_task(state["config"]["task"])
    task, seed = spec.id, state["config"]["seed"]
    surrogate = datasets.load(run_dir / "surrogate.hdf5")
    env = gym.make(task)
    normalizer = metric_normalizer([t.obs for t in experts])
    out = {"run": str(run_dir), "seed": seed, "task": task,
           "env_steps": state["run"]["env_steps"]}
    sur_returns = np.array([np.sum(t.rews) for t in surrogate.trajectories])
    out["surrogate_score"] = surrogate_score(sur_returns, spec.score == "success")
    for name, demos in (("projected_bc", experts), ("dtwil_bc", surrogate.trajectories)):
        summary = bc_summary(env, demos, seed, n_batches, episodes, experts, normalizer)
        out[f"{name}_score"] = summary["score"]
        out[f"{name}_d_dtw"] = summary["d_dtw_mean"]
        out[f"{name}_projection_rate"] = summary["projection_rate"]
    env.close()
    return out


def format_table(rows: list[dict], expert_score: float, label: str) -> str:
    """One markdown row per task: mean +- std over the runs."""

    def ms(key):
        v = np.array([r[key] for r in rows], dtype=float)
        return f"{v.mean():.2f} ± {v.std():.2f}" if abs(v.mean()) < 10 else \
            f"{v.mean():.0f} ± {v.std():.0f}"

    return (f"| {label} | {expert_score:.2f} | {ms('projected_bc_score')} | "
            f"{ms('surrogate_score')} | {ms('dtwil_bc_score')} | {ms('projected_bc_d_dtw')} | "
            f"{ms('dtwil_bc_d_dtw')} | {len(rows)} |")


TABLE_HEADER = ("| task | expert | projected BC | surrogate data | DTWIL+BC | d_DTW projected BC "
                "| d_DTW DTWIL+BC | seeds |\n|---|---|---|---|---|---|---|---|")
