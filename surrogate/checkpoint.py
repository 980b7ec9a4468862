"""DTWIL checkpoints: what a run has done, as plain arrays and JSON, written atomically.

A checkpoint folder holds ``state.json`` (the config and :class:`RunState`), ``model.npz`` (the
dynamics ensemble's weights), ``rollouts.npz`` (every alignment episode), ``surrogates.npz``
(the lowest-DTW rollout per expert trajectory) and ``episodes.csv`` (one row per episode, for
people who would rather look at a table). No pickle: every file is readable without ACIL.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from acgym.datasets import Trajectory
from acgym.errors import ACILError
from acgym.io_utils import atomic_path


@dataclass
class RunState:
    """What a checkpoint holds besides arrays."""

    iteration: int = 0
    env_steps: int = 0
    best_dtw: list = field(default_factory=list)
    """Per expert trajectory: DTW of its best surrogate so far (``inf`` = none yet)."""
    history: list = field(default_factory=list)
    """One record per alignment episode."""


def save_npz(path: Path, arrays: dict) -> None:
    """``np.savez`` of ``arrays`` to ``path``, atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)


def model_arrays(model: torch.nn.Module) -> dict:
    """The model's ``state_dict`` as numpy arrays."""
    return {k: v.detach().cpu().numpy() for k, v in model.state_dict().items()}


def load_model_arrays(model: torch.nn.Module, path: Path) -> None:
    """Load ``model.npz`` written by :func:`model_arrays` into ``model``."""
    with np.load(path) as data:
        model.load_state_dict({k: torch.as_tensor(data[k]) for k in data.files})


def trajs_to_arrays(trajs: dict[int, Trajectory]) -> dict:
    """``{index: Trajectory}`` as flat ``"<index>/<field>"`` arrays."""
    out = {}
    for i, t in trajs.items():
        out[f"{i}/obs"], out[f"{i}/acts"] = t.obs, t.acts
        out[f"{i}/rews"] = t.rews if t.rews is not None else np.zeros(len(t.acts))
        out[f"{i}/terminal"] = np.array(t.terminal)
    return out


def trajs_from_arrays(path: Path) -> dict[int, Trajectory]:
    """The inverse of :func:`trajs_to_arrays`, read from an ``.npz`` file."""
    out: dict[int, Trajectory] = {}
    with np.load(path) as data:
        ids = sorted({int(k.split("/")[0]) for k in data.files})
        for i in ids:
            out[i] = Trajectory(obs=data[f"{i}/obs"], acts=data[f"{i}/acts"],
                                rews=data[f"{i}/rews"], terminal=bool(data[f"{i}/terminal"]))
    return out


def checkpoint_folder(run_dir) -> Path:
    """The folder holding ``state.json``: ``run_dir`` itself or its ``dtwil/`` subfolder.

    Raises:
        ACILError: neither holds a checkpoint.
    """
    run = Path(run_dir)
    if not (run / "state.json").exists() and (run / "dtwil" / "state.json").exists():
        run = run / "dtwil"
    if not (run / "state.json").exists():
        raise ACILError(f"{run_dir} holds no DTWIL checkpoint (no state.json in it or in its "
                        "dtwil/ folder)")
    return run


def load_rollouts(run_dir) -> list[Trajectory]:
    """Every alignment episode of a DTWIL checkpoint folder (``OUT`` or ``OUT/dtwil``), in
    the order they ran."""
    run = Path(run_dir)
    path = run / "rollouts.npz"
    if not path.exists():
        path = run / "dtwil" / "rollouts.npz"
    if not path.exists():
        raise ACILError(f"{run_dir} holds no DTWIL rollouts (no rollouts.npz in it or in its "
                        "dtwil/ folder)")
    return list(trajs_from_arrays(path).values())


def read_state(run: Path) -> tuple[dict, RunState, dict[int, Trajectory], list[Trajectory]]:
    """``(config dict, state, surrogates, rollouts)`` of the checkpoint folder ``run``.

    Raises:
        ACILError: the folder is incomplete (episodes and rollouts disagree).
    """
    saved = json.loads((run / "state.json").read_text())
    state = RunState(**saved["run"])
    state.best_dtw = [math.inf if v is None else v for v in state.best_dtw]
    surrogates = (trajs_from_arrays(run / "surrogates.npz")
                  if (run / "surrogates.npz").exists() else {})
    rollouts = load_rollouts(run) if (run / "rollouts.npz").exists() else []
    if len(rollouts) != len(state.history):
        raise ACILError(f"{run}: {len(state.history)} episodes in state.json but "
                        f"{len(rollouts)} rollouts in rollouts.npz; is the folder complete?")
    return saved["config"], state, surrogates, rollouts


def write_checkpoint(out: Path, config, run: RunState, model, rollouts, surrogates) -> None:
    """Write every file of the checkpoint folder ``out`` (each atomically)."""
    save_npz(out / "model.npz", model_arrays(model))
    save_npz(out / "rollouts.npz", trajs_to_arrays(dict(enumerate(rollouts))))
    save_npz(out / "surrogates.npz", trajs_to_arrays(surrogates))
    payload = {"config": asdict(config), "run": asdict(run)}
    payload["run"]["best_dtw"] = [None if math.isinf(v) else v for v in run.best_dtw]
    with atomic_path(out / "state.json") as tmp:
        Path(tmp).write_text(json.dumps(payload, indent=1))
    lines = ["iteration,expert,steps,return,dtw,improved,t_pg,expert_len,end"]
    lines += [f"{h['iteration']},{h['expert']},{h['steps']},{h['return']:.4f},{h['dtw']:.4f},"
              f"{int(h['improved'])},{h['t_pg']},{h['expert_len']},{h['end']}"
              for h in run.history]
    with atomic_path(out / "episodes.csv") as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")


def config_differences(saved: dict, current: dict, prefix: str = "") -> list[str]:
    """``"key: checkpoint X, now Y"`` for every setting that differs (nested dicts flattened
    to ``planner.horizon`` and so on)."""
    out = []
    for key in sorted(set(saved) | set(current)):
        a, b = saved.get(key), current.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(f"{prefix}{key}: checkpoint {a!r}, now {b!r}")
    return out
