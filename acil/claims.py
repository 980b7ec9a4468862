"""One process per cell: a claim file that several ``acil reproduce`` calls on one ``--out``
respect.

Two calls on the same output folder (two terminals, two ``--only`` selections that overlap,
Ray workers on a shared disk) would otherwise run the same cell at once and write over each
other's checkpoint. Before a cell runs, :func:`claim_cell` creates ``<cell folder>/running.json``
with ``O_CREAT | O_EXCL`` (atomic on a local or NFSv3+ disk), holding the host, the process id
and the start time; the file goes when the cell stops, whatever the outcome. A claim whose
process is gone (same host, no such process id: a killed run) is taken over; a claim of a live
process, or of another host (whose processes cannot be checked from here), makes the cell
:class:`CellBusyError`. A claim this process already holds is held again (``acil reproduce``
claims a learner cell and the comparison run inside it claims the same folder), and the outer
claim removes it.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from acgym.errors import ACILError

CLAIM_FILE = "running.json"


class CellBusyError(ACILError):
    """Another process is running this cell."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _holder(path: Path) -> dict | None:
    """The claim's record, or None when the file vanished or is unreadable (half written)."""
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None


#: Seconds after which an unreadable claim counts as left by a process that died writing it.
TORN_AFTER_S = 10.0


def _is_stale(path: Path, record: dict | None) -> bool:
    if record is None:  # being written right now, or torn by a process that died writing it
        try:
            return time.time() - path.stat().st_mtime > TORN_AFTER_S
        except FileNotFoundError:
            return True
    return record.get("host") == socket.gethostname() and not _alive(int(record.get("pid", -1)))


def live_claim(folder: str | os.PathLike) -> dict | None:
    """The record (``host``, ``pid``, ``started``) of the claim a live process (or one on
    another host) holds on ``folder``, or None when nothing runs it."""
    path = Path(folder) / CLAIM_FILE
    if not path.exists():
        return None
    record = _holder(path)
    return None if record is None or _is_stale(path, record) else record


@contextlib.contextmanager
def claim_cell(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold ``<folder>/running.json`` while the block runs (the folder is created).

    Raises:
        CellBusyError: a live process (or one on another host) holds the claim.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / CLAIM_FILE
    record = {"host": socket.gethostname(), "pid": os.getpid(),
              "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    held = _holder(path)
    if held is not None and (held.get("host"), held.get("pid")) == (record["host"],
                                                                    record["pid"]):
        yield path  # this process's own claim, from an outer block that removes it
        return
    for _ in range(2):  # a second try after removing a stale claim
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _holder(path)
            if not _is_stale(path, holder):
                who = ("another process (its claim is being written)" if holder is None else
                       f"process {holder.get('pid')} on {holder.get('host')}, since "
                       f"{holder.get('started')}")
                raise CellBusyError(f"{folder} is being run by {who}; wait for it, or delete "
                                    f"{path} if that process is gone") from None
            path.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as f:
            json.dump(record, f)
        break
    else:
        raise CellBusyError(f"{folder}: another process claimed it at the same moment")
    try:
        yield path
    finally:
        if _holder(path) == record:  # still ours
            path.unlink(missing_ok=True)
