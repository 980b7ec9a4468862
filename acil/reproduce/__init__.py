"""``acil reproduce``: a protocol's whole grid as one resumable command, and its report.

* :mod:`~acil.reproduce.cells`: the cells of a grid, their folders, settings and provenance;
* :mod:`~acil.reproduce.run`: planning, cost estimates, running the stages (local pool or
  Ray), resuming;
* :mod:`~acil.reproduce.window`: a time limit for one call, starting only the cells that fit;
* :mod:`~acil.reproduce.surrogates`: DTWIL surrogates an output folder lost (an exported
  tree may lack them), made again and checked against the recorded ones;
* :mod:`~acil.reproduce.export`: the small files of finished cells, for a results tree in git;
* :mod:`~acil.reproduce.report`: ``table1.md`` / ``table1.csv`` and the learning curves;
* :mod:`~acil.reproduce.paper`: the paper's numbers printed beside ours.

Example:
    >>> from acil.protocol import load_protocol
    >>> from acil.reproduce import reproduce, write_report
    >>> reproduce("smoke", out="runs/smoke", workers=2)           # doctest: +SKIP
    >>> write_report(load_protocol("smoke"), "runs/smoke",
    ...              docs="runs/smoke/report")                   # doctest: +SKIP
"""

from acil.reproduce.cells import Cell, ProtocolMismatchError, cell_settings, plan
from acil.reproduce.report import write_report
from acil.reproduce.run import estimate_minutes, execute_cell, plan_table, reproduce

__all__ = ["Cell", "ProtocolMismatchError", "cell_settings", "estimate_minutes", "execute_cell",
           "plan", "plan_table", "reproduce", "write_report"]
