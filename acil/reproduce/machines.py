"""Cost estimates for the machine a call runs on, from cells finished on several machines.

An output folder that lives longer than one machine (a grid resumed on the next lent or batch
machine, an exported tree) holds cells whose wall clock was measured on different processors,
several times apart. Each finished cell records its processor in its provenance
(``provenance["cpu"]``, :func:`~acil.reproduce.cells.cpu_record`); cells without that record
count as measured elsewhere. :func:`for_this_machine` turns the finished cells the estimates
learn from into this machine's terms: where a group of cells (same task, method and data) has
cells finished here, only those count; a cell finished elsewhere counts with its wall clock
times this machine's speed ratio (:class:`MachineSpeed`), measured on the groups that have
cells on both. So a call's plan and its time limit start from this machine's speed instead of
re-learning it from the cells the call itself finishes (which
:class:`~acil.reproduce.run.CallEstimates` still does, on top).

A machine is its processor model and the instruction set torch dispatches to: two machines of
the same model count as one. The recorded costs (``acil/costs.toml``), used only where no cell
of the method finished on the env family, are taken as they are.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping
from dataclasses import dataclass, field

from acil.reproduce.cells import Cell, cpu_record

Machine = tuple[str, str]
"""``(processor model, torch CPU capability)``, e.g. ``("AMD EPYC", "AVX512")``."""


def machine_of(result: Mapping) -> Machine | None:
    """The machine a finished cell's ``result.json`` was measured on, or None where its
    provenance has no processor record."""
    cpu = (result.get("provenance") or {}).get("cpu") or {}
    if not cpu.get("model"):
        return None
    return (str(cpu["model"]), str(cpu.get("torch_capability", "")))


def this_machine() -> Machine:
    """The machine this process runs on, as :func:`machine_of` reads a cell's record."""
    cpu = cpu_record()
    return (cpu["model"], cpu["torch_capability"])


def _group(cell: Cell) -> tuple:
    return (cell.kind, cell.task, cell.method, cell.data)


@dataclass
class MachineSpeed:
    """This machine's wall clock over elsewhere's, for cells of the same task, method and data.

    Attributes:
        machine: this machine.
        ratios: per group ``(kind, task, method, data)`` that has finished cells both here
            and elsewhere, the median wall clock here over the median elsewhere.
    """

    machine: Machine
    ratios: dict[tuple, float] = field(default_factory=dict)

    def factor(self, cell: Cell) -> float:
        """The ratio for ``cell``: the median over the groups of its kind and method, else of
        its kind (a DTWIL cell and a learner cell can be off by different factors), else of
        every group; 1.0 when no group has cells on both."""
        for same in (lambda g: g[0] == cell.kind and g[2] == cell.method,
                     lambda g: g[0] == cell.kind,
                     lambda g: True):
            found = [r for g, r in self.ratios.items() if same(g)]
            if found:
                return statistics.median(found)
        return 1.0

    def summary(self) -> str:
        """One line for the plan, e.g. ``estimates for this machine (AMD EPYC, AVX512): cells
        finished elsewhere count x0.41 (DTWIL, 6 tasks), x0.31 (learners, 24 groups)``."""
        name = ", ".join(part for part in self.machine if part)
        if not self.ratios:
            return (f"estimates for this machine ({name}): no cells of the same task, method "
                    "and data finished both here and elsewhere, so cells finished elsewhere "
                    "count as they are")
        parts = []
        for kind, label, unit in (("dtwil", "DTWIL", "tasks"), ("learner", "learners",
                                                                  "groups")):
            found = [r for g, r in self.ratios.items() if g[0] == kind]
            if found:
                parts.append(f"x{statistics.median(found):.2f} ({label}, {len(found)} {unit})")
        return (f"estimates for this machine ({name}): cells finished elsewhere count "
                + ", ".join(parts))


def for_this_machine(basis: Mapping[Cell, Mapping],
                     machine: Machine | None = None) -> tuple[dict[Cell, dict], MachineSpeed]:
    """``basis`` (finished cells and their results) in this machine's terms, and the speed
    ratios used.

    A group (same kind, task, method and data) with cells finished on ``machine`` keeps only
    those; in the other groups each cell's ``wall_time_s`` is scaled by
    :meth:`MachineSpeed.factor`. Results are copied, never changed in place; cells without a
    wall clock pass through.

    Args:
        basis: ``{cell: result}``, e.g. :func:`~acil.reproduce.run.estimate_basis`'s.
        machine: the machine to estimate for (default: :func:`this_machine`).
    """
    machine = this_machine() if machine is None else machine
    here: dict[tuple, list[float]] = {}
    elsewhere: dict[tuple, list[float]] = {}
    for cell, result in basis.items():
        wall = result.get("wall_time_s")
        if wall is None:
            continue
        side = here if machine_of(result) == machine else elsewhere
        side.setdefault(_group(cell), []).append(float(wall))
    speed = MachineSpeed(machine)
    for group, walls in here.items():
        if group in elsewhere and statistics.median(elsewhere[group]) > 0:
            speed.ratios[group] = statistics.median(walls) / statistics.median(elsewhere[group])
    scaled: dict[Cell, dict] = {}
    for cell, result in basis.items():
        wall = result.get("wall_time_s")
        if wall is None or machine_of(result) == machine:
            scaled[cell] = dict(result)
        elif _group(cell) not in here:
            scaled[cell] = {**result, "wall_time_s": float(wall) * speed.factor(cell)}
    return scaled, speed
