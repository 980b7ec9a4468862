"""acil: the application layer of ACIL.

The libraries below it are :mod:`acgym` (tasks, constraints, DTW, datasets), :mod:`surrogate`
(DTWIL) and :mod:`baselines` (the imitation learners). This package holds what turns them into
experiments: the ``acil`` command line (:mod:`acil.cli`), the demo (:mod:`acil.demo`), the
comparison grid (:mod:`acil.compare`), the benchmark protocols (``acil/protocols/*.toml``,
:mod:`acil.protocol`) and their reproduction (:mod:`acil.reproduce`), and statistics for the
result tables (:mod:`acil.stats`).
"""

from acgym import __version__

__all__ = ["__version__"]
