"""The cells of a protocol's grid, their folders, settings and provenance.

A *cell* is one unit of work whose result is stored on its own:

* ``dtwil`` cells: DTWIL's surrogate generation on one task with one seed, in
  ``OUT/dtwil/<task>/seed<k>/`` (the resumable checkpoint in ``dtwil/``, ``surrogate.hdf5``,
  ``result.json``);
* learner cells: one learner on one task, data kind and seed, in the comparison grid's layout
  ``OUT/runs/<task>/<method>/<data>/seed<k>/`` (:mod:`acil.compare`); a learner on the
  ``surrogate`` data reads the ``dtwil`` cell of the same task and seed.

Every ``result.json`` carries a ``provenance`` record: the protocol's version and hash, the
cell's full resolved settings, the git commit, the package versions, the device and torch
threads, the wall clock and the data it read with their content hashes. A stored cell is
reused only when its protocol version and settings equal the current ones
(:func:`check_stored`).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import platform
import re
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from acgym.errors import ACILError
from acil.protocol import Protocol

RESULT_FILE = "result.json"
#: A DTWIL cell's surrogate dataset, which the learner cells on surrogate data read.
SURROGATE_FILE = "surrogate.hdf5"
#: Packages whose versions a cell records.
PROVENANCE_PACKAGES = ("numpy", "torch", "gymnasium", "gymnasium_robotics", "mujoco",
                       "robosuite", "stable_baselines3", "numba", "h5py", "minari")
#: Stage of each kind of cell: surrogates first, then BC, then the other learners.
STAGES = ("dtwil", "bc", "learners")


class ProtocolMismatchError(ACILError):
    """An output folder holds a cell made under another protocol version or other settings."""


@dataclass(frozen=True)
class Cell:
    """One cell of a protocol's grid.

    Attributes:
        kind: ``"dtwil"`` (surrogate generation) or ``"learner"``.
        task: task label (``"M+B"``).
        seed: the cell's seed (DTWIL's, or the learner's).
        method: learner name (None for ``dtwil`` cells).
        data: ``"original"`` or ``"surrogate"`` (None for ``dtwil`` cells).
    """

    kind: str
    task: str
    seed: int
    method: str | None = None
    data: str | None = None

    @property
    def slug(self) -> str:
        """The task as a folder name (``M-B``)."""
        return self.task.replace("+", "-")

    @property
    def folder(self) -> str:
        """The cell's folder relative to the output folder."""
        if self.kind == "dtwil":
            return f"dtwil/{self.slug}/seed{self.seed}"
        return f"runs/{self.slug}/{self.method}/{self.data}/seed{self.seed}"

    @property
    def stage(self) -> str:
        """``dtwil``, ``bc`` or ``learners`` (:data:`STAGES`)."""
        if self.kind == "dtwil":
            return "dtwil"
        return "bc" if self.method == "bc" else "learners"

    @property
    def name(self) -> str:
        """A short readable name, e.g. ``H+M gail/surrogate seed 1``."""
        if self.kind == "dtwil":
            return f"{self.task} DTWIL surrogates seed {self.seed}"
        return f"{self.task} {self.method}/{self.data} seed {self.seed}"

    def needs(self) -> Cell | None:
        """The cell whose output this one reads (a learner on surrogate data: its DTWIL cell)."""
        if self.kind == "learner" and self.data == "surrogate":
            return Cell("dtwil", self.task, self.seed)
        return None


def plan(protocol: Protocol, only: list[str] | None = None) -> list[Cell]:
    """Every cell of ``protocol`` in run order: breadth first over seeds (every cell at seed 0
    before any at seed 1), then task by task in the protocol's order, each task's DTWIL
    surrogates first, then BC (projected BC, DTWIL+BC), then the other learners, so that a
    task's row of the tables fills in before the next task's.

    Args:
        only: task labels or ids, method names, data kinds, seeds (``seed0``) or ``dtwil``; a
            cell is kept when every *kind* of filter given matches it (``["H+M", "bc"]``: BC on
            H+M, both data kinds, with the DTWIL cells that BC on the surrogates needs;
            ``["seed0"]``: the protocol's first seed only).

    Raises:
        ACILError: a filter that names no task, method, data kind, seed of the protocol or
            ``dtwil``.
    """
    import acgym
    from acgym.errors import UnknownTaskError

    tasks, methods, kinds, seeds, dtwil_only = set(), set(), set(), set(), False
    for item in only or []:
        if item == "dtwil":
            dtwil_only = True
        elif match := re.fullmatch(r"seed(\d+)", item):
            if int(match[1]) not in protocol.seeds:
                raise ACILError(f"--only {item!r}: protocol {protocol.version} has seeds "
                                f"{', '.join(f'seed{s}' for s in protocol.seeds)}")
            seeds.add(int(match[1]))
        elif item in protocol.methods:
            methods.add(item)
        elif item in protocol.data:
            kinds.add(item)
        else:
            try:
                label = acgym.get_task(item).label
            except UnknownTaskError:
                raise ACILError(
                    f"--only {item!r} is not a task, method, data kind or seed of protocol "
                    f"{protocol.version} (tasks: {', '.join(protocol.tasks)}; methods: "
                    f"{', '.join(protocol.methods)}; data: {', '.join(protocol.data)}; seeds: "
                    f"{', '.join(f'seed{s}' for s in protocol.seeds)}; or dtwil)") from None
            if label not in protocol.tasks:
                raise ACILError(f"--only {item!r}: task {label} is not in protocol "
                                f"{protocol.version} ({', '.join(protocol.tasks)})")
            tasks.add(label)
    learner_cells = [Cell("learner", t, s, m, d)
                     for m in protocol.methods for d in protocol.data
                     for s in protocol.seeds for t in protocol.tasks
                     if (not tasks or t in tasks) and (not methods or m in methods)
                     and (not kinds or d in kinds) and (not seeds or s in seeds)]
    if dtwil_only and not methods and not kinds:
        learner_cells = []
    needed = {c.needs() for c in learner_cells} - {None}
    dtwil_cells = [Cell("dtwil", t, s) for s in protocol.seeds for t in protocol.tasks
                   if protocol.needs_surrogates and (not tasks or t in tasks)
                   and (not seeds or s in seeds)
                   and (dtwil_only or Cell("dtwil", t, s) in needed)]
    order = {stage: i for i, stage in enumerate(STAGES)}

    def priority(c: Cell) -> tuple:
        return (c.seed, protocol.tasks.index(c.task), order[c.stage],
                -1 if c.method is None else protocol.methods.index(c.method),
                -1 if c.data is None else protocol.data.index(c.data))

    return sorted(dtwil_cells + learner_cells, key=priority)


# ---------------------------------------------------------------------- settings
def compare_config(protocol: Protocol, cell: Cell, out: str | os.PathLike):
    """The :class:`~acil.compare.CompareConfig` that runs learner ``cell`` as the protocol
    says (validation and test starts, budgets, the learner's settings, the surrogates of the
    cell's own DTWIL seed)."""
    from acil.compare import CompareConfig

    ev = protocol.evaluation(cell.task)
    surrogates = {}
    if cell.data == "surrogate":
        surrogates = {cell.task: str(Path(out) / cell.needs().folder / SURROGATE_FILE)}
    settings = protocol.learner_settings(cell.method)
    generator = settings.get("gen_algo", "ppo")
    return CompareConfig(
        tasks=[cell.task], methods=[cell.method], data=[cell.data], seeds=[cell.seed],
        out=str(out), total_timesteps=protocol.env_steps, eval_every=ev.eval_every,
        eval_episodes=ev.validation_episodes, final_episodes=ev.test_episodes,
        bc_batches=protocol.bc_batches, bc_eval_every=ev.bc_eval_every,
        validation_seed=ev.validation_seed, test_seed=ev.test_seed, generator=generator,
        surrogates=surrogates, workers=1, method_kwargs={cell.method: settings})


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


def cell_settings(protocol: Protocol, cell: Cell) -> dict[str, Any]:
    """Everything the cell's result depends on, fully resolved (code defaults included), as
    plain JSON: the comparison config of a learner cell (paths left out; the data it reads are
    recorded with their hashes instead), the full DTWIL config of a ``dtwil`` cell."""
    if cell.kind == "dtwil":
        return _jsonable({"dtwil": asdict(protocol.dtwil_config(cell.task, cell.seed,
                                                                 device="auto"))})
    config = asdict(compare_config(protocol, cell, out="."))
    for key in ("out", "surrogates", "surrogate_dir", "experts", "workers", "backend",
                "ray_address", "tasks", "methods", "data", "seeds", "checkpoint_every"):
        config.pop(key, None)
    return _jsonable({"learner": config})


# ---------------------------------------------------------------------- provenance
def git_commit(root: str | os.PathLike | None = None) -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout holding this code."""
    root = Path(root) if root is not None else Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, check=True, timeout=10).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                cwd=root, capture_output=True, text=True, check=True,
                                timeout=10).stdout
        return {"commit": sha, "dirty": bool(status.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def package_versions() -> dict[str, str | None]:
    """``{package: version}`` of :data:`PROVENANCE_PACKAGES` (None: not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PROVENANCE_PACKAGES:
        try:
            out[name] = getattr(importlib.import_module(name), "__version__", "?")
        except ImportError:
            out[name] = None
    return out


def content_hash(path: str | os.PathLike) -> str:
    """sha256 of a file, or of every file under a folder (names and bytes, sorted)."""
    path = Path(path)
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        if path.is_dir():
            digest.update(str(file.relative_to(path)).encode() + b"\0")
        with open(file, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def data_record(source: str | os.PathLike, out: str | os.PathLike) -> dict[str, str]:
    """``{"source": ..., "sha256": ...}`` of a dataset id or path (paths inside ``out`` are
    recorded relative to it)."""
    import acgym.datasets as datasets

    path = datasets.resolve(source)
    try:
        shown = str(Path(path).resolve().relative_to(Path(out).resolve()))
    except ValueError:
        shown = str(source)
    return {"source": shown, "sha256": content_hash(path)}


#: A cell folder's record of every start of the cell (the first run, then each resume).
CODE_VERSIONS_FILE = "code_versions.json"


def record_code_version(folder: str | os.PathLike, resumed: bool = True
                        ) -> list[dict[str, Any]]:
    """Record this start of a cell in ``folder/code_versions.json`` (atomically): the commit,
    whether the tree was dirty, and the UTC time. A start that resumes a checkpoint is appended,
    so a cell resumed on other code shows every commit it ran under, not only the last; a start
    from scratch (``resumed=False``) replaces the list, since nothing earlier reaches the result.
    Returns the whole list."""
    path = Path(folder) / CODE_VERSIONS_FILE
    starts = json.loads(path.read_text()) if resumed and path.exists() else []
    starts.append({**git_commit(), "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(starts, indent=1))
    os.replace(tmp, path)
    return starts


def cpu_record() -> dict[str, str]:
    """``{"model": ..., "torch_capability": ...}``: the processor and the vector instruction
    set torch's CPU kernels dispatch to (``"AVX512"``, ``"AVX2"``, ...). A run is the same bit
    for bit on one machine; on a processor whose kernels round differently (another
    instruction set, another BLAS path) the same cell gives other bits."""
    import torch

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"model": model, "torch_capability": torch.backends.cpu.get_cpu_capability()}


def provenance(protocol: Protocol, cell: Cell, settings: dict[str, Any],
               data: list[dict[str, str]], wall_s: float | None = None,
               folder: str | os.PathLike | None = None) -> dict[str, Any]:
    """The provenance record stored in a cell's ``result.json``; with the cell's ``folder``,
    also ``code_versions``: every start of the cell (:func:`record_code_version`)."""
    import torch

    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu"
    record = {"protocol": protocol.version, "protocol_sha256": protocol.sha256,
              "cell": asdict(cell), "settings": settings, "git": git_commit(),
              "packages": package_versions(), "device": device, "cpu": cpu_record(),
              "torch_threads": torch.get_num_threads(), "host": platform.node(),
              "data": data, "wall_s": wall_s}
    versions = None if folder is None else Path(folder) / CODE_VERSIONS_FILE
    if versions is not None and versions.exists():
        record["code_versions"] = json.loads(versions.read_text())
    return record


def load_stored(out: str | os.PathLike, cell: Cell) -> dict[str, Any] | None:
    """The cell's stored ``result.json`` (None when it has not finished)."""
    path = Path(out) / cell.folder / RESULT_FILE
    if not path.exists():
        return None
    return json.loads(path.read_text())


def check_stored(protocol: Protocol, cell: Cell, stored: dict[str, Any]) -> None:
    """Refuse a stored cell of another protocol version or other settings.

    Raises:
        ProtocolMismatchError: naming the cell, the stored version or the first setting that
            differs, and what to do.
    """
    prov = stored.get("provenance")
    where = f"{cell.name} ({cell.folder})"
    if prov is None:
        raise ProtocolMismatchError(f"{where} holds a result without provenance (not made by "
                                    "acil reproduce); use another --out folder")
    if prov.get("protocol") != protocol.version:
        raise ProtocolMismatchError(f"{where} was made under protocol {prov.get('protocol')}, "
                                    f"not {protocol.version}; results of two versions never "
                                    "pool: use another --out folder")
    current = cell_settings(protocol, cell)
    diffs = _differences(prov.get("settings") or {}, current)
    if diffs:
        raise ProtocolMismatchError(
            f"{where} was made with other settings under the same version {protocol.version} "
            f"({'; '.join(diffs[:3])}); a changed setting is a new protocol version: bump "
            "`version` and use another --out folder")


def _differences(stored: Any, current: Any, prefix: str = "") -> list[str]:
    """``"key: stored X, now Y"`` for every stored setting whose value changed. A setting the
    stored cell does not record is one added to the code after it ran (with a default that
    keeps the earlier behaviour), and is not a difference."""
    if isinstance(stored, dict) and isinstance(current, dict):
        out = []
        for key in sorted(stored):
            if key not in current:
                out.append(f"{prefix}{key}: stored {stored[key]!r}, now absent")
            else:
                out += _differences(stored[key], current[key], f"{prefix}{key}.")
        return out
    if stored == current:
        return []
    return [f"{prefix.rstrip('.')}: stored {stored!r}, now {current!r}"]
