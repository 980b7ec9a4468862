"""Surrogate datasets of finished DTWIL cells that an output folder no longer holds.

An exported results tree (``acil reproduce --export``) carries each DTWIL cell's
``surrogate.hdf5``, but a folder can lose it (deleted, or exported before datasets were part of
an export), and a grid resumed from it still has learner cells that train on those surrogates.
Such a DTWIL cell is run again from its seed, and the new file is accepted only when it is the
one the finished cells describe:

* its sha256 equals every sha256 recorded for it: in the DTWIL cell's own ``result.json``
  (``surrogate_sha256``) and in the provenance of each finished learner cell that trained on it;
* the new run's numbers (env steps, iterations, surrogate score and return, best DTW, episode
  lengths) equal the stored ``result.json``'s.

Otherwise the new file is kept beside it as ``surrogate.regenerated.hdf5`` and the cell fails
with :class:`SurrogateMismatchError`, so that nothing trains on surrogates that differ from the
ones the table reports.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from acgym.errors import ACILError
from acil.protocol import Protocol
from acil.reproduce.cells import SURROGATE_FILE, Cell, cpu_record, load_stored, plan

#: Where a regenerated dataset that differs from the recorded one is kept.
MISMATCH_FILE = "surrogate.regenerated.hdf5"
#: The numbers of a DTWIL ``result.json`` that a regenerated run must reproduce exactly.
COMPARED_FIELDS = ("env_steps", "iterations", "n_surrogates", "surrogate_score",
                   "surrogate_return_mean", "best_dtw_mean", "episode_lengths")


class SurrogateMismatchError(ACILError):
    """A regenerated surrogate dataset differs from the one the finished cells recorded."""


def lost_surrogates(out: str | os.PathLike, cells: Sequence[Cell],
                    finished: dict[Cell, dict]) -> list[Cell]:
    """The finished DTWIL cells among ``cells`` whose ``surrogate.hdf5`` is missing from
    ``out`` (in ``cells``' order): a cell is selected when it is asked for (``dtwil``) or
    when a selected cell reads it, and either way its dataset is part of its result."""
    return [c for c in cells if c.kind == "dtwil" and c in finished
            and not (Path(out) / c.folder / SURROGATE_FILE).exists()]


def recorded_hashes(protocol: Protocol, out: str | os.PathLike, cell: Cell) -> dict[str, str]:
    """Every sha256 recorded for DTWIL ``cell``'s dataset: ``{where: sha256}``, where is the
    recording cell's folder (its own ``result.json``, and each finished learner cell that
    trained on it)."""
    source = f"{cell.folder}/{SURROGATE_FILE}"
    found = {}
    own = load_stored(out, cell)
    if own and own.get("surrogate_sha256"):
        found[cell.folder] = own["surrogate_sha256"]
    for other in plan(protocol):
        if other.needs() != cell:
            continue
        stored = load_stored(out, other)
        for record in ((stored or {}).get("provenance") or {}).get("data") or []:
            if Path(record.get("source", "")).as_posix() == source and record.get("sha256"):
                found[other.folder] = record["sha256"]
    return found


def accept_regenerated(protocol: Protocol, out: str | os.PathLike, cell: Cell,
                       stored: dict[str, Any], payload: dict[str, Any]) -> str:
    """Check the dataset a regenerated run of ``cell`` just wrote (``payload``: that run's
    result, with the new file's ``surrogate_sha256``) against the stored result ``stored`` and
    every recorded sha256; returns the new sha256.

    Raises:
        SurrogateMismatchError: a number or a hash differs; the new file is then moved to
            ``surrogate.regenerated.hdf5``, so that the cell's dataset stays missing.
    """
    folder = Path(out) / cell.folder
    path = folder / SURROGATE_FILE
    digest = payload["surrogate_sha256"]
    numbers = [f"{k}: stored {_short(stored.get(k))}, now {_short(payload.get(k))}"
               for k in COMPARED_FIELDS if k in stored and stored.get(k) != payload.get(k)]
    hashes = [f"{where} recorded {sha[:12]}"
              for where, sha in recorded_hashes(protocol, out, cell).items() if sha != digest]
    if numbers or hashes:
        os.replace(path, folder / MISMATCH_FILE)
        raise SurrogateMismatchError(
            f"{cell.name}: the regenerated surrogates are not the ones its results describe "
            f"(new sha256 {digest[:12]}; {'; '.join((numbers + hashes)[:3])}); kept as "
            f"{folder / MISMATCH_FILE}{_other_cpu(stored)}. The cells trained on the lost "
            "file cannot be extended with this one: restore the original surrogate.hdf5, or "
            "remove the DTWIL cell's result.json and those of the finished cells that read "
            "its surrogates, so that all of them run again")
    return digest


def _other_cpu(stored: dict[str, Any]) -> str:
    """A note when ``stored`` was made on another processor than this one (or on one it does
    not record)."""
    then, now = (stored.get("provenance") or {}).get("cpu"), cpu_record()
    if then == now:
        return ""
    made_on = (f"{then['model']}, {then['torch_capability']}" if then
               else "a processor it does not record")
    return (f"; the stored run was made on {made_on}, this one on {now['model']}, "
            f"{now['torch_capability']}: another processor can give other bits")


def _short(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 40 else text[:37] + "..."
