"""Demonstration datasets: trajectory types, Minari / plain HDF5 storage, shipped datasets.

Example:
    >>> import acgym.datasets as d
    >>> ds = d.load("acil/maze2d-expert-v0")
    >>> batch = ds.transitions()  # obs, acts, next_obs, dones, rews, infos
    >>> batch.obs.shape[1], ds.total_steps == len(batch)
    (6, True)

See ``docs/datasets.md`` for the ids, metadata fields, layouts and validation rules.
"""

from acgym.datasets.metadata import DATASET_KINDS, DatasetMetadata
from acgym.datasets.registry import KNOWN_DATASETS, shipped_dataset_root, shipped_datasets
from acgym.datasets.storage import (
    ConstraintChecker,
    Dataset,
    export,
    load,
    load_hdf5,
    minari_root,
    resolve,
    save_hdf5,
    save_minari,
    validate,
)
from acgym.datasets.types import Trajectory, Transitions, flatten_trajectories

__all__ = [
    "DATASET_KINDS",
    "KNOWN_DATASETS",
    "ConstraintChecker",
    "Dataset",
    "DatasetMetadata",
    "Trajectory",
    "Transitions",
    "export",
    "flatten_trajectories",
    "load",
    "load_hdf5",
    "minari_root",
    "resolve",
    "save_hdf5",
    "save_minari",
    "shipped_dataset_root",
    "shipped_datasets",
    "validate",
]
