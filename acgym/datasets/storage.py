"""Re-exports of the dataset storage API, for ``from acgym.datasets.storage import ...``.

Reading, writing, validating and converting demonstration datasets (h5py + JSON, no pickle)
lives in modules with one job each:

* :mod:`acgym.datasets.dataset`: the :class:`Dataset` type and :func:`validate`;
* :mod:`acgym.datasets.episodes`: the one HDF5 episode writer/reader both formats share;
* :mod:`acgym.datasets.hdf5`: plain HDF5 save/load (one file, one ``traj_<00000>`` group each);
* :mod:`acgym.datasets.minari_io`: Minari 0.5 save/load (HDF5 backend);
* :mod:`acgym.datasets.loading`: :func:`resolve`, :func:`load` and :func:`export`.

Every write goes to a temporary file or directory next to the target and is moved into place
with ``os.replace``, so a crash never leaves a half-written dataset. Every load can validate
(:func:`validate`); any problem with a file raises :class:`~acgym.errors.DatasetError` naming
the file and the problem.
"""

from acgym.datasets.dataset import (
    ACTION_ATOL,
    KNOWN_ENTRY_POINTS,
    ConstraintChecker,
    Dataset,
    _as_dataset,
    env_spec_json,
    recorded_constraint_checker,
    validate,
)
from acgym.datasets.episodes import COMPRESSION, LIBVER, space_from_json, space_to_json
from acgym.datasets.hdf5 import PLAIN_FORMAT, PLAIN_FORMAT_VERSION, load_hdf5, save_hdf5
from acgym.datasets.loading import export, load, resolve
from acgym.datasets.minari_io import is_dataset_id, minari_root, save_minari

__all__ = [
    "ACTION_ATOL",
    "COMPRESSION",
    "KNOWN_ENTRY_POINTS",
    "LIBVER",
    "PLAIN_FORMAT",
    "PLAIN_FORMAT_VERSION",
    "ConstraintChecker",
    "Dataset",
    "_as_dataset",
    "env_spec_json",
    "export",
    "is_dataset_id",
    "load",
    "load_hdf5",
    "minari_root",
    "recorded_constraint_checker",
    "resolve",
    "save_hdf5",
    "save_minari",
    "space_from_json",
    "space_to_json",
    "validate",
]
