"""Running a protocol's grid: plan, show the cost, run the cells stage by stage, resume.

Stages run in order (DTWIL surrogates, then BC, then the other learners); within a stage the
cells run in a local process pool (``workers``) or on a Ray cluster. A finished cell is
skipped, after its provenance is checked against the protocol; an unfinished DTWIL cell
resumes from its checkpoint; a failed cell leaves ``error.txt`` and is retried on the next
call; a cell whose input failed is reported as blocked.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from acgym.errors import ACILError
from acgym.io_utils import atomic_path
from acil.claims import CellBusyError, claim_cell, live_claim
from acil.protocol import Protocol, check_held_out, load_protocol
from acil.reproduce.cells import (
    RESULT_FILE,
    SURROGATE_FILE,
    Cell,
    ProtocolMismatchError,
    cell_settings,
    check_stored,
    compare_config,
    content_hash,
    data_record,
    load_stored,
    plan,
    provenance,
    record_code_version,
)
from acil.reproduce.machines import for_this_machine
from acil.reproduce.surrogates import accept_regenerated, lost_surrogates
from acil.reproduce.window import SpeedRecord, simulate

PROTOCOL_COPY = "protocol.toml"
BACKENDS = ("local", "ray")


# ---------------------------------------------------------------------- the output folder
def prepare_out(protocol: Protocol, out: str | os.PathLike) -> Path:
    """Create ``out`` (or reuse it) for ``protocol``; keep a copy of the protocol file in it.

    Raises:
        ProtocolMismatchError: ``out`` was made for another protocol version.
    """
    out = Path(out)
    copy = out / PROTOCOL_COPY
    if copy.exists():
        stored = load_protocol(copy)
        if stored.version != protocol.version:
            raise ProtocolMismatchError(
                f"{out} holds cells of protocol {stored.version}, not {protocol.version}; "
                "results of two versions never pool: use another --out folder")
        if stored.sha256 != protocol.sha256:
            raise ProtocolMismatchError(
                f"{out} was made with another {protocol.version} file ({copy} differs from "
                f"{protocol.path}); a changed protocol is a new version: bump `version` and "
                "use another --out folder")
        return out
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(copy) as tmp:
        Path(tmp).write_bytes(protocol.path.read_bytes())
    return out


def check_cells(protocol: Protocol, out: Path, cells: Sequence[Cell]) -> dict[Cell, dict]:
    """The finished cells among ``cells`` (cell -> stored result), each checked against the
    protocol before anything runs.

    Raises:
        ProtocolMismatchError: a stored cell of another version or other settings.
    """
    done = {}
    for cell in cells:
        stored = load_stored(out, cell)
        if stored is not None:
            check_stored(protocol, cell, stored)
            done[cell] = stored
    return done


# ---------------------------------------------------------------------- one cell
def _expert_source(task: str) -> str:
    import acgym
    from acil.compare import EXPERT_DATASETS

    return EXPERT_DATASETS[acgym.get_task(task).base_id]


def _write_result(path: Path, payload: dict) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(payload, indent=1, default=float))


def run_dtwil_cell(protocol: Protocol, cell: Cell, out: Path, progress: bool = False) -> dict:
    """DTWIL's surrogate generation for ``cell`` (resumed from its checkpoint when there is
    one), then ``surrogate.hdf5`` and ``result.json``.

    A cell that has finished but lost its ``surrogate.hdf5`` (:mod:`acil.reproduce.surrogates`)
    runs again and keeps its stored result; the new file must be the recorded one.

    Raises:
        SurrogateMismatchError: a regenerated dataset that differs from the recorded one.
    """
    import numpy as np

    import acgym
    import acgym.datasets as datasets
    from acil.dtwil_results import surrogate_score
    from surrogate.dtwil import generate_surrogates
    from surrogate.export import write_surrogates

    folder = out / cell.folder
    stored = load_stored(out, cell)
    config = protocol.dtwil_config(cell.task, cell.seed)
    source = _expert_source(cell.task)
    experts = list(datasets.load(source).trajectories)
    checkpoint = folder / "dtwil"
    result = generate_surrogates(config, experts, checkpoint,
                                 resume=(checkpoint / "state.json").exists(), progress=progress,
                                 log=lambda *a: None)
    write_surrogates(result, folder, command=f"acil reproduce {protocol.path.name} --only "
                     f"{cell.task} dtwil", experts_source=source)
    history = result.state.history
    wall = float(sum(h["fit_seconds"] + h["align_seconds"] for h in history))
    success_rate = acgym.get_task(cell.task).score == "success"
    returns = [float(np.sum(t.rews)) for t in result.surrogates.values()]
    finite = [d for d in result.best_dtw if math.isfinite(d)]
    payload = {
        "cell": {"kind": "dtwil", "task": cell.task, "seed": cell.seed},
        "env_steps": int(result.state.env_steps), "iterations": int(result.state.iteration),
        "n_demos": len(experts), "n_surrogates": len(result.surrogates),
        "surrogate_score": surrogate_score(returns, success_rate) if returns else None,
        "surrogate_return_mean": float(np.mean(returns)) if returns else None,
        "best_dtw_mean": float(np.mean(finite)) if finite else None,
        "episode_lengths": [int(h["steps"]) for h in history],
        "surrogate_sha256": content_hash(folder / SURROGATE_FILE),
        "wall_time_s": wall,
        "provenance": provenance(protocol, cell, cell_settings(protocol, cell),
                                 [data_record(source, out)], wall_s=wall, folder=folder),
    }
    if stored is not None:  # a lost dataset made again: it must be the recorded one
        accept_regenerated(protocol, out, cell, stored, payload)
        return stored
    _write_result(folder / RESULT_FILE, payload)
    return payload


def run_learner_cell(protocol: Protocol, cell: Cell, out: Path) -> dict:
    """One learner cell through the comparison grid's :func:`~acil.compare.execute_run`, with
    the protocol's provenance in its ``result.json``."""
    from acil.compare import RunSpec, execute_run

    config = compare_config(protocol, cell, out)
    data = [data_record(_expert_source(cell.task), out)]
    if cell.data == "surrogate":
        data.append(data_record(config.surrogates[cell.task], out))
    record = provenance(protocol, cell, cell_settings(protocol, cell), data,
                        folder=out / cell.folder)
    status = execute_run(RunSpec(cell.task, cell.method, cell.data, cell.seed), config,
                         extra={"provenance": record})
    if status["status"] == "failed":
        raise ACILError(status.get("error", "failed"))
    path = out / cell.folder / RESULT_FILE
    payload = json.loads(path.read_text())
    payload["provenance"]["wall_s"] = payload.get("wall_time_s")
    _write_result(path, payload)
    return payload


def _has_checkpoint(cell: Cell, folder: Path) -> bool:
    """Whether the cell's next start resumes a checkpoint (DTWIL's ``dtwil/state.json``, a
    learner run's ``callback_state.json``) rather than starting over."""
    from acil.compare.execute import CALLBACK_STATE

    if cell.kind == "dtwil":
        return (folder / "dtwil" / "state.json").exists()
    return (folder / CALLBACK_STATE).exists()


def execute_cell(protocol_path: str, cell: Cell, out: str, progress: bool = False) -> dict:
    """Run one cell in this process (the unit the pool and Ray run), holding its claim
    (:mod:`acil.claims`); returns a status dict ``{"cell", "status": "done" |
    "skipped" | "busy" | "failed", "error", "wall_s"}`` ("skipped": another call finished it
    meanwhile; "busy": another process runs it now). Uses one torch thread."""
    import torch

    torch.set_num_threads(1)
    protocol = load_protocol(protocol_path)
    out_path = Path(out)
    folder = out_path / cell.folder
    t0 = time.time()
    try:
        with claim_cell(folder):
            if (folder / RESULT_FILE).exists() and not (  # finished by another call
                    cell.kind == "dtwil" and not (folder / SURROGATE_FILE).exists()):
                return {"cell": cell, "status": "skipped", "wall_s": 0.0}
            record_code_version(folder, resumed=_has_checkpoint(cell, folder))
            if cell.kind == "dtwil":
                run_dtwil_cell(protocol, cell, out_path, progress=progress)
            else:
                run_learner_cell(protocol, cell, out_path)
            (folder / "error.txt").unlink(missing_ok=True)
        return {"cell": cell, "status": "done", "wall_s": time.time() - t0}
    except CellBusyError as exc:  # running in another process: not this call's failure
        return {"cell": cell, "status": "busy", "error": str(exc), "wall_s": 0.0}
    except Exception as exc:  # noqa: BLE001 - one failed cell must not stop the grid
        (folder / "error.txt").write_text(traceback.format_exc())
        return {"cell": cell, "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                "wall_s": time.time() - t0}


# ---------------------------------------------------------------------- cost estimates
def _recorded_costs() -> dict[str, dict[str, float]]:
    from acil.protocol import tomllib

    return tomllib.loads((Path(__file__).resolve().parents[1] / "costs.toml").read_text())


def finished_minutes(protocol: Protocol, cell: Cell,
                     finished: dict[Cell, dict]) -> float | None:
    """The median wall clock (minutes) of the ``finished`` cells of the same task, method and
    data as ``cell``, else (learner cells) of the same method and data on the same env family;
    None when none has one. A DTWIL cell is estimated from its own task only: within a family
    its cost differs by task (``acil/costs.toml``: M+O's constraint handling makes it about
    three times M+B's)."""
    def same(other: Cell, family_only: bool) -> bool:
        if other.kind != cell.kind or other.method != cell.method or other.data != cell.data:
            return False
        if family_only:
            return protocol.family(other.task) == protocol.family(cell.task)
        return other.task == cell.task

    for family_only in (False,) if cell.kind == "dtwil" else (False, True):
        walls = [r.get("wall_time_s") for c, r in finished.items() if same(c, family_only)]
        walls = [w for w in walls if w is not None]
        if walls:
            return statistics.median(walls) / 60
    return None


def estimate_minutes(protocol: Protocol, cell: Cell, finished: dict[Cell, dict]) -> float | None:
    """Expected wall clock of ``cell`` (minutes): the median of finished cells of the same
    task, method and data in this output folder, else of the same method on the same env
    family (:func:`finished_minutes`), else the recorded cost (``acil/costs.toml``) scaled to
    the protocol's budget (a Wipe learner: plus Wipe's simulator time, :func:`wipe_sim_minutes`,
    since the learners' records are of the MuJoCo and Maze2d tasks); None when nothing is
    known."""
    minutes = finished_minutes(protocol, cell, finished)
    if minutes is not None:
        return minutes
    costs = _recorded_costs()
    if cell.kind == "dtwil":
        minutes = costs.get("dtwil", {}).get(cell.task)
        return None if minutes is None else minutes * protocol.env_steps / 50_000
    minutes = costs.get("learners", {}).get(cell.method)
    if minutes is None:
        return None
    scale = protocol.bc_batches / 10_000 if cell.method == "bc" else protocol.env_steps / 50_000
    if protocol.family(cell.task) == "wipe":
        sim = wipe_sim_minutes(protocol, cell, costs.get("wipe", {}))
        return None if sim is None else minutes * scale + sim
    return minutes * scale


def wipe_sim_minutes(protocol: Protocol, cell: Cell, wipe: dict[str, float]) -> float | None:
    """Minutes of Wipe simulator time in a learner ``cell``: its training env steps (none for
    BC) and full-length validation and test episodes, at ``wipe["ms_per_step"]``
    (``acil/costs.toml``); None without that record."""
    if "ms_per_step" not in wipe or "episode_steps" not in wipe:
        return None
    ev = protocol.evaluation(cell.task)
    if cell.method == "bc":
        train, evaluations = 0, protocol.bc_batches // ev.bc_eval_every
    else:
        train, evaluations = protocol.env_steps, protocol.env_steps // ev.eval_every
    episodes = evaluations * ev.validation_episodes + ev.test_episodes
    return (train + episodes * wipe["episode_steps"]) * wipe["ms_per_step"] / 60_000


def format_minutes(minutes: float | None) -> str:
    """``"3 h 20 min"``, ``"12 min"``, ``"40 s"`` or ``"?"``."""
    if minutes is None:
        return "?"
    if round(minutes * 60) < 60:
        return f"{minutes * 60:.0f} s"
    whole = round(minutes)  # rounded once, so 539.7 reads "9 h 0 min", never "8 h 60 min"
    if whole < 60:
        return f"{whole} min"
    return f"{whole // 60} h {whole % 60} min"


def checkpoint_progress(protocol: Protocol, cell: Cell,
                        folder: Path) -> tuple[int, int, str] | None:
    """``(done, budget, unit)`` of an unfinished cell by its last checkpoint (DTWIL: the env
    steps of its alignment episodes so far; a learner: its checkpoint's timestep, in gradient
    steps for BC), or None without a checkpoint to resume (an exported DTWIL cell keeps its
    ``episodes.csv`` but not its checkpoint, and runs again from the start)."""
    from acil.compare.execute import CALLBACK_STATE

    if cell.kind == "dtwil":
        episodes = folder / "dtwil" / "episodes.csv"
        if episodes.exists() and (folder / "dtwil" / "state.json").exists():
            import csv

            with open(episodes, newline="") as f:
                steps = sum(int(row["steps"]) for row in csv.DictReader(f))
            return steps, protocol.env_steps, "env steps"
    elif (folder / CALLBACK_STATE).exists():
        state = json.loads((folder / CALLBACK_STATE).read_text())
        unit, budget = (("gradient steps", protocol.bc_batches) if cell.method == "bc"
                        else ("env steps", protocol.env_steps))
        return int(state["num_timesteps"]), budget, unit
    return None


def cell_progress(protocol: Protocol, cell: Cell, folder: Path) -> str:
    """How far an unfinished cell got by its last checkpoint: ``"34,261 of 50,000 env steps"``,
    or ``"no checkpoint yet"``."""
    progress = checkpoint_progress(protocol, cell, folder)
    if progress is None:
        return "no checkpoint yet"
    done, budget, unit = progress
    return f"{done:,} of {budget:,} {unit}"


def share_left(protocol: Protocol, cell: Cell, out: Path) -> float:
    """The share of an unfinished cell's budget its checkpoint has not done (1.0 without
    one)."""
    progress = checkpoint_progress(protocol, cell, out / cell.folder)
    if progress is None:
        return 1.0
    done, budget, _ = progress
    return max(0.0, 1.0 - done / budget)


def minutes_left(protocol: Protocol, cell: Cell, finished: dict[Cell, dict],
                 out: Path) -> float | None:
    """:func:`estimate_minutes` times the share of the cell's budget its checkpoint in ``out``
    has not done (:func:`share_left`); None when nothing is known."""
    minutes = estimate_minutes(protocol, cell, finished)
    return None if minutes is None else minutes * share_left(protocol, cell, out)


class CallEstimates:
    """The expected remaining wall clock of cells during one call under a time limit: each cell's
    estimate (:func:`estimate_minutes`) times the share of its budget its checkpoint has not
    done, learnt from the cells the call finishes, since estimates made elsewhere (other
    machines, other load) can be several times off: a cell of the same task, method and data
    (or env family) finished in this call gives its own wall clock; otherwise the estimate from
    before the call is scaled by this machine's speed
    (:class:`~acil.reproduce.window.SpeedRecord`: the slowest ratio of wall clock to estimate
    among this call's cells of the same method, else of the same kind, DTWIL or learner)."""

    def __init__(self, protocol: Protocol, out: Path, finished_before: dict[Cell, dict]):
        self.protocol, self.out = protocol, out
        self.before = dict(finished_before)
        self.here: dict[Cell, dict] = {}
        self.speed = SpeedRecord()
        self._prior: dict[Cell, float] = {}

    @staticmethod
    def groups(cell: Cell) -> list[tuple]:
        return [(cell.kind, cell.method), (cell.kind,)]

    def expected(self, cell: Cell) -> float | None:
        """Minutes still ahead of ``cell`` on this machine, or None when unknown."""
        share = share_left(self.protocol, cell, self.out)
        local = finished_minutes(self.protocol, cell, self.here)
        if local is not None:
            return local * share
        prior = estimate_minutes(self.protocol, cell, self.before)
        if prior is None:
            return None
        self._prior[cell] = prior * share
        return prior * share * self.speed.factor(self.groups(cell))

    def finished(self, cell: Cell, wall_s: float, result: dict) -> None:
        """Learn from a cell this call ran to its end in ``wall_s`` seconds."""
        self.here[cell] = result
        prior = self._prior.pop(cell, None)
        if prior and wall_s > 0:
            self.speed.record(self.groups(cell), wall_s / 60 / prior)


def running_cells(protocol: Protocol, cells: Sequence[Cell], out: Path,
                  finished: dict[Cell, dict]) -> list[str]:
    """One line per unfinished cell a live process holds (:func:`~acil.claims.live_claim`):
    the cell, its process and how far its last checkpoint got."""
    lines = []
    for cell in cells:
        if cell in finished or (holder := live_claim(out / cell.folder)) is None:
            continue
        lines.append(f"  running now: {cell.name} (process {holder.get('pid')} on "
                     f"{holder.get('host')}, since {holder.get('started')}): "
                     f"{cell_progress(protocol, cell, out / cell.folder)}")
    return lines


def estimate_basis(protocol: Protocol, out: Path, finished: dict[Cell, dict]) -> dict[Cell, dict]:
    """The finished cells the estimates learn from: ``finished`` (the selected cells, checked)
    and every other finished cell of the protocol in ``out`` that passes the same check, so a
    call with ``--only`` (seed 1, say) is estimated from the cells outside it (seed 0's)."""
    basis = dict(finished)
    for cell in plan(protocol, None):
        if cell in basis or (stored := load_stored(out, cell)) is None:
            continue
        try:
            check_stored(protocol, cell, stored)
        except ProtocolMismatchError:
            continue  # refused when that cell is selected, not here
        basis[cell] = stored
    return basis


def plan_table(protocol: Protocol, cells: Sequence[Cell], finished: dict[Cell, dict],
               workers: int, basis: dict[Cell, dict] | None = None,
               out: Path | None = None) -> str:
    """The grid's plan, one line per stage and method: cells, finished, estimated cost
    (estimated from ``basis``, :func:`estimate_basis`, by default ``finished``; with ``out``,
    only the share of each budget its checkpoint there has not done, :func:`share_left`)."""
    basis = finished if basis is None else basis
    rows: dict[tuple[str, str], list[Cell]] = {}
    for cell in cells:
        key = (cell.stage, "DTWIL surrogates" if cell.kind == "dtwil"
               else f"{cell.method} on {cell.data}")
        rows.setdefault(key, []).append(cell)
    lines = [f"protocol {protocol.version} ({protocol.path.name}): {len(cells)} cells, "
             f"{len(finished)} finished",
             f"  {'stage':9s} {'what':28s} {'cells':>5s} {'done':>5s} {'estimated':>12s}"]
    total, unknown = 0.0, 0
    for (stage, what), group in rows.items():
        todo = [c for c in group if c not in finished]
        est = [estimate_minutes(protocol, c, basis) if out is None
               else minutes_left(protocol, c, basis, out) for c in todo]
        known = sum(e for e in est if e is not None)
        unknown += sum(e is None for e in est)
        total += known
        shown = format_minutes(known) + (" + ?" if any(e is None for e in est) else "")
        lines.append(f"  {stage:9s} {what:28s} {len(group):5d} {len(group) - len(todo):5d} "
                     f"{shown:>12s}")
    lines.append(f"  to run: {format_minutes(total)} of one core"
                 + (f" plus {unknown} cell(s) of unknown cost" if unknown else "")
                 + f"; about {format_minutes(total / max(1, workers))} wall clock on "
                 f"{workers} worker(s)")
    return "\n".join(lines)


def window_plan(protocol: Protocol, cells: Sequence[Cell], out: Path,
                finished: dict[Cell, dict], workers: int, time_limit: float,
                basis: dict[Cell, dict] | None = None) -> list[str]:
    """The plan's lines for a time limit: the cells a call would start within ``time_limit``
    minutes if each took its estimate (:func:`~acil.reproduce.window.simulate`, estimated from
    ``basis``, by default ``finished``). A cell another process runs now is left to it, and
    what reads it waits beyond this call."""
    unfinished = [c for c in cells if c not in finished]
    busy = {c for c in unfinished if live_claim(out / c.folder) is not None}
    pending = [c for c in unfinished if c not in busy]
    basis = finished if basis is None else basis
    estimates = CallEstimates(protocol, out, basis)  # nothing learnt yet: the estimates
    minutes = {c: estimates.expected(c) for c in pending}
    started, deferred = simulate(pending, minutes, Cell.needs, set(finished), workers,
                                 time_limit)
    core = sum(minutes[c] for c in started)
    lines = [f"within a time limit of {format_minutes(time_limit)} on {workers} worker(s): "
             f"{len(started)} of {len(unfinished)} unfinished cell(s) start (about "
             f"{format_minutes(core)} of one core); {len(deferred)} deferred to a later call"
             + (f"; {len(busy)} running in another process" if busy else "")]
    lines += [f"  starts: {c.name} ({format_minutes(minutes[c])})" for c in started]
    too_long = [c for c in pending if minutes[c] is not None and minutes[c] > time_limit]
    unknown = [c for c in pending if minutes[c] is None]
    if too_long:
        shown = ", ".join(f"{c.name} ({format_minutes(minutes[c])})" for c in too_long[:6])
        more = f" and {len(too_long) - 6} more" if len(too_long) > 6 else ""
        lines.append(f"longer than the whole limit, so no call of it finishes them unless "
                     f"their checkpoints outlive the machine: {len(too_long)} cell(s): "
                     f"{shown}{more}")
    if unknown:
        lines.append(f"of unknown cost, so never started under a time limit: {len(unknown)} "
                     f"cell(s) (run them once without one)")
    return lines


# ---------------------------------------------------------------------- the grid
class _Scheduler:
    """Hands out cells in plan order to free workers: a cell whose input (its DTWIL cell) is
    still running waits, one whose input failed is blocked. ``deferral(cell)`` says why a
    ready cell may not start now (it does not fit the time left, :mod:`~acil.reproduce.window`)
    or None; such a cell is deferred, with every cell that reads it, and reported to
    ``on_defer(cell, why)``."""

    def __init__(self, cells: list[Cell], finished: dict[Cell, dict],
                 deferral: Callable[[Cell], str | None] | None = None,
                 on_defer: Callable[[Cell, str], None] | None = None):
        self.pending = [c for c in cells if c not in finished]
        self.finished = set(finished)
        self.failed: set[Cell] = set()
        self.running: set[Cell] = set()
        self.deferred: set[Cell] = set()
        self._deferral = deferral
        self._on_defer = on_defer

    def blocked(self) -> list[Cell]:
        """Pending cells whose input failed (removed from the queue)."""
        out = [c for c in self.pending if c.needs() in self.failed]
        self.pending = [c for c in self.pending if c not in out]
        return out

    def _defer(self, cell: Cell, why: str) -> None:
        self.pending.remove(cell)
        self.deferred.add(cell)
        if self._on_defer is not None:
            self._on_defer(cell, why)

    def next_ready(self) -> Cell | None:
        for cell in list(self.pending):
            need = cell.needs()
            if need in self.deferred:
                self._defer(cell, f"needs {need.name}, which was deferred")
            elif need is None or need in self.finished:
                why = None if self._deferral is None else self._deferral(cell)
                if why is not None:
                    self._defer(cell, why)
                    continue
                self.pending.remove(cell)
                self.running.add(cell)
                return cell
        return None

    def done(self, cell: Cell, ok: bool) -> None:
        self.running.discard(cell)
        (self.finished if ok else self.failed).add(cell)

    def leftover(self) -> list[Cell]:
        """The cells still pending once nothing runs: their inputs will not come."""
        out, self.pending = self.pending, []
        return out


def _run_local(protocol: Protocol, scheduler: _Scheduler, out: Path, workers: int,
               on_done: Callable[[dict], None]) -> None:
    if workers == 1:
        while (cell := scheduler.next_ready()) is not None:
            on_done(execute_cell(str(protocol.path), cell, str(out)))
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {}
        while True:
            while len(futures) < workers and (cell := scheduler.next_ready()) is not None:
                futures[pool.submit(execute_cell, str(protocol.path), cell, str(out))] = cell
            if not futures:
                return
            ready, _ = wait(list(futures), return_when=FIRST_COMPLETED)
            for future in ready:
                futures.pop(future)
                on_done(future.result())


def _run_ray(protocol: Protocol, scheduler: _Scheduler, out: Path, address: str | None,
             workers: int, on_done: Callable[[dict], None]) -> None:
    try:
        import ray
    except ImportError as exc:
        raise ACILError("--backend ray needs Ray, which is not installed; pip install "
                        "'acil[ray]' (or 'ray>=2.9'), or use the default local backend") from exc
    if not ray.is_initialized():
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    slots = max(int(workers), int(ray.cluster_resources().get("CPU", 1)))
    remote = ray.remote(num_cpus=1)(execute_cell)
    pending: dict[Any, Cell] = {}
    while True:
        while len(pending) < slots and (cell := scheduler.next_ready()) is not None:
            pending[remote.remote(str(protocol.path), cell, str(out))] = cell
        if not pending:
            return
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            pending.pop(ref)
            on_done(ray.get(ref))


def reproduce(protocol: Protocol | str, out: str | os.PathLike, only: list[str] | None = None,
              workers: int = 1, backend: str = "local", address: str | None = None,
              dry_run: bool = False, time_limit: float | None = None,
              log: Callable[[str], None] = print) -> list[dict]:
    """Run every unfinished cell of ``protocol`` (or those ``only`` selects) into ``out``.

    With ``time_limit`` (minutes from the call's start), a cell starts only while its expected
    remaining wall clock fits in the time left (:mod:`~acil.reproduce.window`); the others are
    ``deferred`` to a later call, with the cells that read them. With ``dry_run``, the plan
    also lists the cells that would start.

    Everything that can be checked is checked before any cell runs: the protocol, the output
    folder's protocol, every finished cell's provenance, the held-out starts against the demos'
    reset seeds.

    Returns:
        One status dict per cell in plan order (``status``: ``done``, ``skipped``,
        ``failed``, ``blocked`` or ``deferred``).

    Raises:
        ProtocolError, ProtocolMismatchError, ACILError: bad input, before any work.
    """
    import acgym.datasets as datasets

    t_call = time.time()
    if isinstance(protocol, str):
        protocol = load_protocol(protocol)
    if time_limit is not None and not float(time_limit) > 0:
        raise ACILError(f"time_limit must be positive minutes, got {time_limit}")
    if backend not in BACKENDS:
        raise ACILError(f"unknown backend {backend!r}; use {' or '.join(BACKENDS)}")
    if int(workers) < 1:
        raise ACILError(f"--workers must be >= 1, got {workers}")
    cells = plan(protocol, only)
    if not cells:
        raise ACILError("--only selects no cell of protocol " + protocol.version)
    for task in dict.fromkeys(c.task for c in cells):
        demos = datasets.load(_expert_source(task)).trajectories
        check_held_out(protocol, task, [t.seed for t in demos])
    out = Path(out)
    if not dry_run or (out / PROTOCOL_COPY).exists():
        prepare_out(protocol, out)  # with an existing copy: only checks it
    finished = check_cells(protocol, out, cells)
    lost = lost_surrogates(out, cells, finished)
    for cell in lost:
        finished.pop(cell)
    basis, speed = for_this_machine(estimate_basis(protocol, out, finished))
    lines = ([plan_table(protocol, cells, finished, workers, basis, out), speed.summary()]
             + running_cells(protocol, cells, out, finished)
             + [f"runs again: {c.name}, finished but its {SURROGATE_FILE} is missing; "
                "the new file must be the one recorded" for c in lost])
    if time_limit is not None:
        lines += window_plan(protocol, cells, out, finished, workers, time_limit, basis)
    log("\n".join(lines))
    statuses = {c: {"cell": c, "status": "skipped"} for c in finished}
    if dry_run:
        return [statuses.get(c, {"cell": c, "status": "planned"}) for c in cells]
    t_start = time.time()
    remaining = {c: minutes_left(protocol, c, basis, out) for c in cells if c not in finished}

    def on_done(status: dict) -> None:
        cell = status["cell"]
        statuses[cell] = status
        if status["status"] in ("done", "skipped"):
            finished[cell] = load_stored(out, cell) or {}
        remaining.pop(cell, None)
        left = sum(v for v in remaining.values() if v is not None) / max(1, workers)
        n_done = sum(s["status"] in ("done", "skipped") for s in statuses.values())
        line = (f"[{n_done}/{len(cells)}] {status['status']}: {cell.name} "
                f"({format_minutes(status.get('wall_s', 0) / 60)}); elapsed "
                f"{format_minutes((time.time() - t_start) / 60)}, ETA "
                f"{format_minutes(left)}")
        if status["status"] == "failed":
            line += f"\n    {status.get('error')} (see {out / cell.folder / 'error.txt'})"
        elif status["status"] == "busy":
            line += f"\n    {status.get('error')}"
        log(line)

    estimates = CallEstimates(protocol, out, basis)

    def deferral(cell: Cell) -> str | None:
        if time_limit is None:
            return None
        left = time_limit - (time.time() - t_call) / 60
        expected = estimates.expected(cell)
        if expected is None:
            return f"its cost is unknown, {format_minutes(max(left, 0))} left of the time limit"
        if expected > left:
            return (f"expected {format_minutes(expected)}, {format_minutes(max(left, 0))} left "
                    "of the time limit")
        return None

    def defer(cell: Cell, why: str) -> None:
        statuses[cell] = {"cell": cell, "status": "deferred", "error": why}
        remaining.pop(cell, None)
        log(f"deferred: {cell.name} ({why})")

    scheduler = _Scheduler(cells, finished, deferral=deferral, on_defer=defer)

    def on_cell(status: dict) -> None:
        scheduler.done(status["cell"], status["status"] in ("done", "skipped"))
        on_done(status)
        if status["status"] == "done":
            estimates.finished(status["cell"], status.get("wall_s", 0.0),
                               finished.get(status["cell"], {}))
        for cell in scheduler.blocked():
            block(cell)

    def block(cell: Cell) -> None:
        need = cell.needs()
        why = ("which another process is running" if statuses.get(need, {}).get("status")
               == "busy" else "which did not finish")
        statuses[cell] = {"cell": cell, "status": "blocked", "error": f"needs {need.name}, {why}"}
        remaining.pop(cell, None)
        log(f"blocked: {cell.name} (needs {need.name}, {why})")

    if backend == "ray":
        _run_ray(protocol, scheduler, out, address, workers, on_cell)
    else:
        _run_local(protocol, scheduler, out, workers, on_cell)
    for cell in scheduler.leftover():
        block(cell)
    return [statuses[c] for c in cells]


def main_exit_code(statuses: list[dict]) -> int:
    """0 when every cell finished (now or before), else 1 (a cell failed, was blocked or was
    deferred)."""
    return 0 if all(s["status"] in ("done", "skipped") for s in statuses) else 1
