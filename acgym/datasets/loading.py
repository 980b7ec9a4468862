"""Finding and loading a dataset by id or path, and converting between the two formats.

:func:`resolve` maps an id or path to a Minari ``data`` directory or a plain HDF5 file;
:func:`load` reads either; :func:`export` converts between them.
"""

from __future__ import annotations

import os
from pathlib import Path

from acgym.datasets.dataset import ConstraintChecker, Dataset
from acgym.datasets.hdf5 import load_hdf5, save_hdf5
from acgym.datasets.minari_io import (
    _MINARI_DATA_DIR,
    _MINARI_MAIN_FILE,
    _MINARI_METADATA,
    _load_minari_dir,
    is_dataset_id,
    minari_root,
    save_minari,
)
from acgym.errors import DatasetError


def resolve(source: str | os.PathLike, root: str | os.PathLike | None = None) -> Path:
    """Where ``source`` lives: a Minari ``data`` directory or a plain HDF5 file.

    A path that exists is used as is (a Minari dataset directory, its ``data`` directory, its
    ``main_data.hdf5``, or a plain HDF5 file). Otherwise ``source`` must be a dataset id, looked
    up in ``root`` if given, else first among the datasets shipped with acgym
    (:func:`~acgym.datasets.registry.shipped_dataset_root`), then in :func:`minari_root`.

    Raises:
        DatasetError: nothing found; the message lists where it looked.
    """
    from acgym.datasets.registry import shipped_dataset_root

    path = Path(source)
    if path.exists():
        if path.is_file():
            return path.parent if path.name == _MINARI_MAIN_FILE else path
        if (path / _MINARI_DATA_DIR / _MINARI_METADATA).exists():
            return path / _MINARI_DATA_DIR
        if (path / _MINARI_METADATA).exists():
            return path
        raise DatasetError(f"{path}: a directory without a Minari dataset (no data/metadata.json)")
    text = os.fspath(source)
    if not is_dataset_id(text):
        raise DatasetError(
            f"{text}: no such file, and not a dataset id like 'acil/maze2d-expert-v0'"
        )
    roots = [Path(root)] if root is not None else [shipped_dataset_root(), minari_root()]
    for base in roots:
        candidate = base / text / _MINARI_DATA_DIR
        if (candidate / _MINARI_METADATA).exists():
            return candidate
    tried = ", ".join(str(b / text) for b in roots)
    raise DatasetError(f"dataset {text!r} not found (looked in {tried})")


def load(
    source: str | os.PathLike,
    validate: bool = True,
    constraint_checker: ConstraintChecker | None = None,
    root: str | os.PathLike | None = None,
) -> Dataset:
    """Load a dataset by id (shipped or in Minari's root) or by path (Minari or plain HDF5).

    Args:
        source: ``"acil/maze2d-expert-v0"``, a Minari dataset directory, or an ``.hdf5`` file.
        validate: run :func:`~acgym.datasets.dataset.validate` (shapes, finiteness, bounds).
        constraint_checker: check every action against it too (needs ``validate=True``); use it
            for surrogate data with the constraint recorded in ``metadata.constraint``.
        root: look the id up in this root only.

    Returns:
        The :class:`Dataset`.

    Raises:
        DatasetError: not found, unreadable, mismatched or invalid; names the file and problem.

    Example:
        >>> ds = load("acil/maze2d-expert-v0")
        >>> len(ds), ds.metadata.env_id
        (100, 'ACIL/Maze2d-v0')
    """
    path = resolve(source, root)
    if path.is_dir():
        return _load_minari_dir(path, validate, constraint_checker)
    return load_hdf5(path, validate=validate, constraint_checker=constraint_checker)


def export(
    source: str | os.PathLike | Dataset,
    destination: str | os.PathLike,
    format: str = "minari",
    *,
    root: str | os.PathLike | None = None,
    overwrite: bool = False,
) -> Path:
    """Convert a dataset between the Minari and plain HDF5 formats (both ways).

    Args:
        source: a dataset id, path or loaded :class:`Dataset`.
        destination: for ``format="minari"`` a dataset id (written under ``root``, default
            :func:`minari_root`); for ``format="hdf5"`` a file path.
        format: ``"minari"`` or ``"hdf5"``.
        root: Minari root for ``format="minari"``.
        overwrite: replace an existing destination.

    Returns:
        The written dataset directory or file.
    """
    if format not in ("minari", "hdf5"):
        raise ValueError(f"format must be 'minari' or 'hdf5', got {format!r}")
    ds = source if isinstance(source, Dataset) else load(source)
    if format == "minari":
        return save_minari(ds, os.fspath(destination), root=root, overwrite=overwrite)
    if root is not None:
        raise ValueError("root only applies to format='minari'")
    return save_hdf5(ds, destination, overwrite=overwrite)
