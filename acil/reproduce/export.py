"""Copy the small files of finished cells out of an output folder (for a results tree in git).

Only what the report reads and what a reader checks it against: the protocol file, each cell's
``result.json``, its learning curve ``evals.csv``, for learner cells the training log
``progress.csv`` (the learner's own metrics, e.g. discriminator accuracy, learned reward and
episode lengths: what the diagnosis of a failed cell reads; about 15 KB) and, for DTWIL cells,
``episodes.csv`` (one row per alignment episode) and the surrogate dataset ``surrogate.hdf5``
(0.1-2 MB), which the learner cells on surrogate data read: run again on another processor, a
DTWIL cell need not give the same file (:mod:`acil.reproduce.surrogates`), so a tree that is
to be gone on from must carry it. Never models, checkpoints or replay buffers: their content
hashes are in the provenance.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from acil.protocol import Protocol
from acil.reproduce.cells import RESULT_FILE, SURROGATE_FILE, load_stored, plan

#: Files copied from a learner cell's folder and from a DTWIL cell's folder.
LEARNER_FILES = (RESULT_FILE, "evals.csv", "progress.csv")
DTWIL_FILES = (RESULT_FILE, "dtwil/episodes.csv", SURROGATE_FILE)


def export_cells(protocol: Protocol, out: str | os.PathLike, dest: str | os.PathLike
                 ) -> list[Path]:
    """Copy the finished cells' small files from ``out`` to ``dest`` (same layout); returns
    the files written (unchanged files are not rewritten).

    A cell a live process holds is left out (a finished DTWIL cell making its lost surrogates
    again rewrites its ``episodes.csv`` as it goes), and so is a DTWIL cell without its
    ``surrogate.hdf5`` (lost, or a regenerated one that differed and was set aside with the new
    run's log beside it): ``dest`` keeps what it had of them."""
    from acil.claims import live_claim

    out, dest = Path(out), Path(dest)
    written = []
    dest.mkdir(parents=True, exist_ok=True)
    copies = [(out / "protocol.toml", dest / "protocol.toml")]
    for cell in plan(protocol):
        folder = out / cell.folder
        if load_stored(out, cell) is None or live_claim(folder) is not None:
            continue
        if cell.kind == "dtwil" and not (folder / SURROGATE_FILE).exists():
            continue
        names = DTWIL_FILES if cell.kind == "dtwil" else LEARNER_FILES
        copies += [(folder / n, dest / cell.folder / n) for n in names]
    for src, dst in copies:
        if not src.exists():
            continue
        if dst.exists() and dst.read_bytes() == src.read_bytes():
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        written.append(dst)
    return written


def update_manifest(protocol: Protocol, dest: str | os.PathLike,
                    manifest: str | os.PathLike) -> int:
    """List every exported file under ``dest`` in the results manifest ``manifest`` (a JSON
    object whose ``files`` are entries with path, task, method, data, protocol, settings,
    budget, seed, command, sha256 and size; paths relative to the manifest's parent's parent,
    the repository root). Entries under ``dest`` are replaced; others are kept. Returns the
    number of entries written for ``dest``."""
    import json

    from acgym.io_utils import atomic_path
    from acil.reproduce.cells import content_hash

    manifest, dest = Path(manifest), Path(dest)
    root = manifest.resolve().parent.parent
    content = json.loads(manifest.read_text()) if manifest.exists() else {"files": []}
    prefix = dest.resolve().relative_to(root).as_posix().rstrip("/") + "/"
    kept = [e for e in content.get("files", []) if not e["path"].startswith(prefix)]
    cells = {cell.folder: cell for cell in plan(protocol)}
    new = []
    for file in sorted(p for p in dest.rglob("*") if p.is_file()):
        rel = file.relative_to(dest).as_posix()
        folder = rel.rsplit("/", 1)[0].removesuffix("/dtwil")
        cell = cells.get(folder)
        entry = {"path": file.resolve().relative_to(root).as_posix(),
                 "task": cell.task if cell else "all",
                 "method": (cell.method or "dtwil") if cell else "protocol",
                 "data": (cell.data or "surrogate") if cell else "-",
                 "protocol": protocol.version,
                 "settings": "the protocol's, resolved in result.json's provenance" if cell
                 else f"{protocol.path.name} as the cells were made with it",
                 "budget": protocol.env_steps if not cell or cell.method != "bc"
                 else protocol.bc_batches,
                 "seed": cell.seed if cell else None,
                 "command": f"acil reproduce {protocol.path.stem} --out OUT"
                 + (f" --only {cell.task},{cell.method or 'dtwil'}" if cell else "")
                 + f"; acil reproduce {protocol.path.stem} --out OUT --export {prefix[:-1]}",
                 "used_by": f"docs/results/{protocol.path.stem}.md",
                 "sha256": content_hash(file),
                 "size": file.stat().st_size}
        new.append(entry)
    content["files"] = kept + new
    with atomic_path(manifest) as tmp:
        Path(tmp).write_text(json.dumps(content, indent=1) + "\n")
    return len(new)
