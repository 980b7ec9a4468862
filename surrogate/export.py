"""Write DTWIL's surrogate demonstrations as acgym datasets (Minari and plain HDF5).

The writer refuses an infeasible action: every action is checked against the task's
constraint on the observation it was chosen on before anything is written, and the constraint
is recorded in the metadata so that loading checks it again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acgym.datasets import DatasetMetadata, Trajectory, save_hdf5, save_minari
from acgym.errors import ACILError, DatasetError
from acgym.tasks import get_task


def surrogate_dataset_id(task: str, top_k: int = 1) -> str:
    """``acil/<base>-<label>-surrogate-v0``, e.g. ``acil/maze2d-mb-surrogate-v0``; with
    ``top_k > 1``, ``acil/<base>-<label>-surrogate-top<k>-v0``."""
    spec = get_task(task)
    base = spec.base_id.split("/")[1].split("-")[0].lower()
    label = spec.label.replace("+", "").lower()
    suffix = "" if top_k == 1 else f"-top{top_k}"
    return f"acil/{base}-{label}-surrogate{suffix}-v0"


def top_rollouts(result, k: int) -> list[tuple[int, float, Trajectory]]:
    """The ``k`` lowest-DTW alignment rollouts of each expert trajectory of ``result`` (a
    :class:`surrogate.dtwil.DTWILResult` holding its rollouts, e.g. from
    :func:`surrogate.dtwil.load_result`).

    With ``k = 1`` these are the run's surrogates (Algorithm 1 keeps the first of equal
    DTWs, and so does this). An expert trajectory with fewer than ``k`` rollouts gives all it
    has.

    Returns:
        ``(expert_index, dtw, trajectory)`` tuples, by expert index and then by DTW.
    """
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise ACILError(f"top_k must be a positive integer, got {k!r}")
    history = result.state.history
    if len(result.rollouts) != len(history):
        raise ACILError(f"the run holds {len(result.rollouts)} rollouts for {len(history)} "
                        "episodes; load it with surrogate.dtwil.load_result(RUN_DIR)")
    by_expert: dict[int, list[int]] = {}
    for i, h in enumerate(history):
        by_expert.setdefault(int(h["expert"]), []).append(i)
    chosen = []
    for e in sorted(by_expert):
        best = sorted(by_expert[e], key=lambda i: history[i]["dtw"])[:k]  # stable: ties by order
        chosen += [(e, float(history[i]["dtw"]), result.rollouts[i]) for i in best]
    return chosen


def _chosen(result, top_k: int) -> list[tuple[int, float, Trajectory]]:
    if not result.surrogates:
        raise DatasetError("DTWIL produced no surrogate trajectory (budget too small?)")
    if top_k == 1:
        return [(i, result.best_dtw[i], result.surrogates[i]) for i in sorted(result.surrogates)]
    return top_rollouts(result, top_k)


def _identity(result) -> tuple[str | None, str | None, str, object]:
    """``(env id, task label or None, readable name, constraint)`` of a result."""
    if result.config.task is not None:
        spec = get_task(result.config.task)
        return spec.base_id, spec.label, f"{spec.label} ({spec.id})", \
            spec.make_constraint(result.config.bound)
    if result.constraint is None:
        raise DatasetError("this DTWIL result records no constraint; it cannot be checked "
                           "feasible on export")
    return result.env_id, None, result.env_id or "a user env", result.constraint


def _surrogate_trajectories(result, top_k: int):
    """The chosen trajectories with their expert index and DTW in their infos, the metadata
    and the feasibility checker of an export."""
    env_id, label, name, constraint = _identity(result)
    chosen = _chosen(result, top_k)
    trajs = []
    for index, distance, t in chosen:
        n = len(t.acts)
        trajs.append(Trajectory(obs=t.obs, acts=t.acts, rews=t.rews, terminal=t.terminal,
                                infos={"expert_index": np.full(n, index, dtype=np.int64),
                                       "dtw_to_expert": np.full(n, distance)}))

    def checker(obs, acts):
        return np.asarray(constraint.is_feasible(obs if constraint.needs_obs else None, acts,
                                                 atol=1e-8))

    return trajs, chosen, env_id, label, name, constraint, checker


def _metadata(result, chosen, trajs, env_id, label, name, constraint, command: str,
              experts_source: str, top_k: int) -> DatasetMetadata:
    returns = [float(np.sum(t.rews)) for t in trajs]
    kept = "one" if top_k == 1 else f"the {top_k} lowest-DTW rollouts"
    return DatasetMetadata(
        env_id=env_id, task=label, kind="surrogate", command=command,
        constraint=constraint.to_dict(),
        expert_return=None,
        description=f"DTWIL surrogate demonstrations for {name}, {kept} per expert trajectory "
                    f"of {experts_source}",
        extra={"experts": experts_source, "budget": result.config.budget,
               "env_steps": result.state.env_steps, "iterations": result.state.iteration,
               "dtw_to_expert": [d for _, d, _ in chosen], "top_k": top_k,
               "returns": returns, "mean_return": float(np.mean(returns))},
    )


def surrogate_dataset(result, top_k: int = 1):
    """``result``'s surrogates (one per expert trajectory, or the ``top_k`` lowest-DTW
    rollouts of each) as an in-memory :class:`acgym.datasets.Dataset`.

    Raises:
        DatasetError: no surrogate yet, or an infeasible action (never expected).
    """
    from acgym.datasets.storage import _as_dataset

    trajs, chosen, env_id, label, name, constraint, checker = _surrogate_trajectories(
        result, top_k)
    for k, t in enumerate(trajs):
        if not bool(np.all(checker(t.obs[:-1], t.acts))):
            raise DatasetError(f"surrogate {k} holds an infeasible action")
    meta = _metadata(result, chosen, trajs, env_id, label, name, constraint,
                     command="surrogate.DTWILResult.to_dataset", experts_source="the "
                     "given demonstrations", top_k=top_k)
    return _as_dataset(trajs, meta, getattr(result, "observation_space", None),
                       getattr(result, "action_space", None), None, None)


def save_surrogates(result, path, top_k: int = 1, command: str | None = None,
                    experts_source: str = "the given demonstrations",
                    overwrite: bool = True) -> Path:
    """Write ``result``'s surrogates to a plain HDF5 file (``path`` ending in ``.hdf5`` or
    ``.h5``) or a Minari dataset (``path`` a dataset id ``namespace/name-vN``, written under
    ``MINARI_DATASETS_PATH`` or ``~/.minari/datasets``); returns where it wrote.

    Raises:
        DatasetError: no surrogate yet, or the file exists and ``overwrite`` is False.
    """
    from acgym.datasets.storage import is_dataset_id, minari_root

    trajs, chosen, env_id, label, name, constraint, checker = _surrogate_trajectories(
        result, top_k)
    meta = _metadata(result, chosen, trajs, env_id, label, name, constraint,
                     command or "surrogate.DTWILResult.save", experts_source, top_k)
    text = str(path)
    spaces = {"observation_space": getattr(result, "observation_space", None),
              "action_space": getattr(result, "action_space", None)}
    if text.endswith((".hdf5", ".h5")):
        return save_hdf5(trajs, Path(text), meta, overwrite=overwrite,
                         constraint_checker=checker, **spaces)
    if is_dataset_id(text):
        return save_minari(trajs, text, meta, minari_root(), overwrite=overwrite,
                           constraint_checker=checker, **spaces)
    raise DatasetError(f"save() takes a .hdf5/.h5 file or a Minari dataset id "
                       f"(namespace/name-vN), got {text!r}")


def write_surrogates(result, out_dir, command: str, experts_source: str,
                     overwrite: bool = True, top_k: int = 1) -> dict[str, Path]:
    """Write ``result`` (a :class:`surrogate.dtwil.DTWILResult`) under ``out_dir``.

    Files: ``surrogate.hdf5`` (plain layout) and a Minari root ``minari/`` holding
    :func:`surrogate_dataset_id`. Each trajectory's infos carry its expert index and its DTW to
    that expert (``expert_index``, ``dtw_to_expert``, repeated per step).

    With ``top_k > 1`` (not the paper's: its Algorithm 1 keeps one surrogate per expert
    trajectory) the dataset holds the ``top_k`` lowest-DTW rollouts of each expert trajectory
    (:func:`top_rollouts`), in ``surrogate_top<k>.hdf5`` and
    ``surrogate_dataset_id(task, top_k)``; ``result`` must hold its rollouts.

    Returns:
        ``{"hdf5": path, "minari": path}``.
    """
    spec = get_task(result.config.task)
    trajs, chosen, env_id, label, name, constraint, checker = _surrogate_trajectories(
        result, top_k)
    meta = _metadata(result, chosen, trajs, env_id, label, name, constraint, command,
                     experts_source, top_k)
    out = Path(out_dir)
    name = "surrogate.hdf5" if top_k == 1 else f"surrogate_top{top_k}.hdf5"
    hdf5 = save_hdf5(trajs, out / name, meta, overwrite=overwrite, constraint_checker=checker)
    minari = save_minari(trajs, surrogate_dataset_id(spec.id, top_k), meta, out / "minari",
                         overwrite=overwrite, constraint_checker=checker)
    return {"hdf5": hdf5, "minari": minari}
