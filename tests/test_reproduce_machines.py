"""Estimates in the terms of the machine a call runs on (acil.reproduce.machines)."""

import pytest

from acil.protocol import load_protocol
from acil.reproduce import Cell, estimate_minutes
from acil.reproduce.machines import MachineSpeed, for_this_machine, machine_of, this_machine

HERE = ("Fast CPU", "AVX512")
SLOW = {"model": "Slow CPU", "torch_capability": "AVX2"}


def result(minutes, cpu=None):
    provenance = {"protocol": "table1-v1"} if cpu is None else {"cpu": dict(cpu)}
    return {"wall_time_s": minutes * 60.0, "provenance": provenance}


def here(minutes):
    return result(minutes, {"model": HERE[0], "torch_capability": HERE[1]})


def dtwil(task, seed):
    return Cell("dtwil", task, seed)


def gail(task, seed, data="original"):
    return Cell("learner", task, seed, "gail", data)


def test_machine_of_reads_the_provenance_and_this_machine_matches_it():
    assert machine_of(here(1)) == HERE
    assert machine_of(result(1, SLOW)) == ("Slow CPU", "AVX2")
    assert machine_of(result(1)) is None  # no processor record: measured elsewhere
    assert machine_of({}) is None
    model, capability = this_machine()
    assert model and capability


def test_a_group_finished_here_keeps_only_its_own_cells():
    basis = {dtwil("M+B", 0): result(40), dtwil("M+B", 1): result(60, SLOW),
             dtwil("M+B", 2): here(20)}
    scaled, speed = for_this_machine(basis, HERE)
    assert set(scaled) == {dtwil("M+B", 2)}
    assert speed.ratios == {("dtwil", "M+B", None, None): pytest.approx(20 / 50)}
    assert estimate_minutes(load_protocol("table1"), dtwil("M+B", 3), scaled) == 20


def test_cells_finished_elsewhere_count_at_the_measured_ratio_of_their_kind():
    basis = {dtwil("M+B", 0): result(40), dtwil("M+B", 1): here(10),  # DTWIL: x0.25
             dtwil("H+B", 0): result(100), dtwil("H+B", 1): here(50),  # x0.5
             dtwil("W+B", 0): result(120),  # not run here: scaled by the median, x0.375
             gail("M+B", 0): result(30), gail("M+B", 1): here(3),  # learners: x0.1
             gail("H+B", 0): result(8)}  # scaled by gail's ratio, not DTWIL's
    scaled, speed = for_this_machine(basis, HERE)
    p = load_protocol("table1")
    assert speed.factor(dtwil("W+B", 1)) == pytest.approx(0.375)
    assert estimate_minutes(p, dtwil("W+B", 1), scaled) == pytest.approx(120 * 0.375)
    assert estimate_minutes(p, gail("H+B", 1), scaled) == pytest.approx(8 * 0.1)
    assert estimate_minutes(p, dtwil("M+B", 2), scaled) == pytest.approx(10)
    # the inputs are copied, never changed in place
    assert basis[dtwil("W+B", 0)]["wall_time_s"] == 120 * 60.0
    line = speed.summary()
    assert "Fast CPU, AVX512" in line and "x0.38 (DTWIL, 2 tasks)" in line
    assert "x0.10 (learners, 1 groups)" in line


def test_a_kind_without_overlap_falls_back_to_the_other_kinds_then_to_one():
    basis = {dtwil("M+B", 0): result(40), dtwil("M+B", 1): here(20), gail("H+B", 0): result(8)}
    scaled, speed = for_this_machine(basis, HERE)
    assert speed.factor(gail("H+B", 1)) == pytest.approx(0.5)  # only DTWIL ran on both
    assert scaled[gail("H+B", 0)]["wall_time_s"] == pytest.approx(8 * 60 * 0.5)
    none, no_speed = for_this_machine({gail("H+B", 0): result(8)}, HERE)
    assert no_speed.factor(gail("H+B", 1)) == 1.0
    assert none[gail("H+B", 0)]["wall_time_s"] == 8 * 60.0
    assert "count as they are" in no_speed.summary()


def test_cells_without_a_wall_clock_pass_through():
    basis = {gail("M+B", 0): {"provenance": {}}, gail("M+B", 1): here(3)}
    scaled, speed = for_this_machine(basis, HERE)
    assert scaled[gail("M+B", 0)] == {"provenance": {}}
    assert speed.ratios == {}
    assert isinstance(speed, MachineSpeed)
