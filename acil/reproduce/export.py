"""Copy the small files of finished cells out of an output folder (for a results tree in git).

Only what the report reads and what a reader checks it against: the protocol file, each cell's
``result.json``, its learning curve ``evals.csv`` and, for DTWIL cells, ``episodes.csv`` (one
row per alignment episode). Never models, checkpoints, replay buffers or datasets: their
content hashes are in the provenance.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from acil.protocol import Protocol
from acil.reproduce.cells import RESULT_FILE, load_stored, plan

#: Files copied from a learner cell's folder and from a DTWIL cell's folder.
LEARNER_FILES = (RESULT_FILE, "evals.csv")
DTWIL_FILES = (RESULT_FILE, "dtwil/episodes.csv")


def export_cells(protocol: Protocol, out: str | os.PathLike, dest: str | os.PathLike
                 ) -> list[Path]:
    """Copy the finished cells' small files from ``out`` to ``dest`` (same layout); returns
    the files written (unchanged files are not rewritten)."""
    out, dest = Path(out), Path(dest)
    written = []
    dest.mkdir(parents=True, exist_ok=True)
    copies = [(out / "protocol.toml", dest / "protocol.toml")]
    for cell in plan(protocol):
        if load_stored(out, cell) is None:
            continue
        names = DTWIL_FILES if cell.kind == "dtwil" else LEARNER_FILES
        copies += [(out / cell.folder / n, dest / cell.folder / n) for n in names]
    for src, dst in copies:
        if not src.exists():
            continue
        if dst.exists() and dst.read_bytes() == src.read_bytes():
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        written.append(dst)
    return written
