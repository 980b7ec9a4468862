"""The datasets of a grid run: the expert demos of a task and its DTWIL surrogates."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from acgym.errors import DatasetError
from acil.compare.config import EXPERT_DATASETS, CompareConfig, RunSpec, grid


def _slugs(label: str) -> list[str]:
    import acgym

    spec = acgym.get_task(label)
    tail = spec.id.split("/")[-1]
    names = [spec.label, spec.label.replace("+", "-"), spec.label.replace("+", "_"), tail,
             tail.lower(), tail.lower().replace("-v0", ""), spec.label.replace("+", "").lower()]
    return list(dict.fromkeys(names))


def find_surrogate(label: str, surrogates: Mapping[str, str] | None = None,
                   surrogate_dir: str | os.PathLike | None = None) -> str:
    """Path of the surrogate dataset of task ``label``.

    Looked up first in ``surrogates`` (label or id -> path), then under ``surrogate_dir`` as
    ``<dir>/<name>``, ``<dir>/<name>/surrogate.hdf5`` or ``<dir>/<name>.hdf5`` with ``name`` the
    label (``M+B``, ``M-B``, ``M_B``) or the id's name (``Maze2d-MB-v0``, lower case too);
    ``acil surrogate --task M+B --out <dir>/M-B`` writes the second form.

    Raises:
        DatasetError: nothing found; the message lists every place tried.
    """
    import acgym

    spec = acgym.get_task(label)
    for key, path in (surrogates or {}).items():
        if acgym.get_task(key).id == spec.id:
            if not os.path.exists(path):
                raise DatasetError(f"surrogate dataset of {spec.label} not found at {path!r} "
                                   "(given with --surrogate)")
            return os.fspath(path)
    tried = []
    if surrogate_dir is not None:
        root = Path(surrogate_dir)
        for name in _slugs(spec.label):
            for cand in (root / name / "surrogate.hdf5", root / name, root / f"{name}.hdf5"):
                tried.append(str(cand))
                if cand.exists():
                    return str(cand)
    where = ("tried: " + ", ".join(tried)) if tried else "no --surrogate-dir was given"
    raise DatasetError(
        f"no DTWIL surrogate dataset for task {spec.label} ({spec.id}); {where}. Make one with "
        f"`acil surrogate --task {spec.label} --out <dir>/{spec.label.replace('+', '-')}` and "
        "pass --surrogate-dir <dir>, or pass --surrogate "
        f"{spec.label}=PATH"
    )


def expert_source(label: str, experts: Mapping[str, str] | None = None) -> str:
    """The expert dataset (id or path) of task ``label``."""
    import acgym

    spec = acgym.get_task(label)
    for key, path in (experts or {}).items():
        if acgym.get_task(key).id == spec.id:
            return os.fspath(path)
    return EXPERT_DATASETS[spec.base_id]


def load_data(spec: RunSpec, config: CompareConfig):
    """``(training demos, original expert demos)`` of a run, as ``Dataset`` objects.

    Raises:
        DatasetError: a dataset is missing or is not for this task.
    """
    import acgym
    import acgym.datasets as d

    task = acgym.get_task(spec.task)
    src = expert_source(spec.task, config.experts)
    try:
        experts = d.load(src)
    except DatasetError as exc:
        raise DatasetError(
            f"expert dataset {src!r} of task {task.label} is missing ({exc}); collect it "
            "(`acil experts collect ...`) or pass --expert LABEL=PATH"
        ) from exc
    if spec.data == "original":
        return experts, experts
    path = find_surrogate(spec.task, config.surrogates, config.surrogate_dir)
    train = d.load(path)
    meta_task = getattr(train.metadata, "task", None)
    if meta_task is not None and acgym.get_task(meta_task).id != task.id:
        raise DatasetError(
            f"surrogate dataset {path!r} is for task {meta_task}, not {task.label}; pass the "
            "right one"
        )
    return train, experts


def check_data(config: CompareConfig) -> None:
    """Fail early (before any run) if a dataset of the grid is missing.

    Raises:
        DatasetError: naming the first missing dataset and how to make it.
    """
    seen = set()
    for spec in grid(config):
        key = (spec.task, spec.data)
        if key not in seen:
            seen.add(key)
            load_data(spec, config)


