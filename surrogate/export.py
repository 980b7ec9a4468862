"""Write DTWIL's surrogate demonstrations as acgym datasets (Minari and plain HDF5).

The writer refuses an infeasible action: every action is checked against the task's
constraint on the observation it was chosen on before anything is written, and the constraint
is recorded in the metadata so that loading checks it again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from acgym.datasets import DatasetMetadata, Trajectory, save_hdf5, save_minari
from acgym.errors import DatasetError
from acgym.tasks import get_task


def surrogate_dataset_id(task: str) -> str:
    """``acil/<base>-<label>-surrogate-v0``, e.g. ``acil/maze2d-mb-surrogate-v0``."""
    spec = get_task(task)
    base = spec.base_id.split("/")[1].split("-")[0].lower()
    label = spec.label.replace("+", "").lower()
    return f"acil/{base}-{label}-surrogate-v0"


def write_surrogates(result, out_dir, command: str, experts_source: str,
                     overwrite: bool = True) -> dict[str, Path]:
    """Write ``result`` (a :class:`surrogate.dtwil.DTWILResult`) under ``out_dir``.

    Files: ``surrogate.hdf5`` (plain layout) and a Minari root ``minari/`` holding
    :func:`surrogate_dataset_id`. Each trajectory's infos carry its expert index and its DTW to
    that expert (``expert_index``, ``dtw_to_expert``, repeated per step).

    Returns:
        ``{"hdf5": path, "minari": path}``.
    """
    spec = get_task(result.config.task)
    constraint = spec.make_constraint(result.config.bound)
    if not result.surrogates:
        raise DatasetError("DTWIL produced no surrogate trajectory (budget too small?)")
    trajs = []
    for index in sorted(result.surrogates):
        t = result.surrogates[index]
        n = len(t.acts)
        trajs.append(Trajectory(obs=t.obs, acts=t.acts, rews=t.rews, terminal=t.terminal,
                                infos={"expert_index": np.full(n, index, dtype=np.int64),
                                       "dtw_to_expert": np.full(n, result.best_dtw[index])}))

    def checker(obs, acts):
        return np.asarray(constraint.is_feasible(obs if constraint.needs_obs else None, acts,
                                                 atol=1e-8))

    returns = [float(np.sum(t.rews)) for t in trajs]
    meta = DatasetMetadata(
        env_id=spec.base_id, task=spec.label, kind="surrogate", command=command,
        constraint=constraint.to_dict(),
        expert_return=None,
        description=f"DTWIL surrogate demonstrations for {spec.label} ({spec.id}), one per "
                    f"expert trajectory of {experts_source}",
        extra={"experts": experts_source, "budget": result.config.budget,
               "env_steps": result.state.env_steps, "iterations": result.state.iteration,
               "dtw_to_expert": [result.best_dtw[i] for i in sorted(result.surrogates)],
               "returns": returns, "mean_return": float(np.mean(returns))},
    )
    out = Path(out_dir)
    hdf5 = save_hdf5(trajs, out / "surrogate.hdf5", meta, overwrite=overwrite,
                     constraint_checker=checker)
    minari = save_minari(trajs, surrogate_dataset_id(spec.id), meta, out / "minari",
                         overwrite=overwrite, constraint_checker=checker)
    return {"hdf5": hdf5, "minari": minari}
