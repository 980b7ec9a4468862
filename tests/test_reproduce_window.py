"""acil reproduce --time-limit: durations, the scheduling rule played forward on estimates, and a
grid call that starts only what fits and defers the rest with what reads it."""

from __future__ import annotations

import pytest
from test_reproduce import TINY

from acgym.errors import ACILError
from acil.protocol import load_protocol
from acil.reproduce import Cell, reproduce
from acil.reproduce import run as run_module
from acil.reproduce.window import SpeedRecord, parse_duration, simulate


@pytest.mark.parametrize("text,minutes", [("150", 150.0), ("150m", 150.0), ("2.5h", 150.0),
                                          ("2h30m", 150.0), ("90s", 1.5), ("1h 5min", 65.0)])
def test_durations(text, minutes):
    assert parse_duration(text) == pytest.approx(minutes)


@pytest.mark.parametrize("text", ["", "soon", "2x", "h", "-5", "0m", "2h30"])
def test_bad_durations_are_refused_with_the_fix(text):
    with pytest.raises(ACILError, match="--time-limit"):
        parse_duration(text)


def test_the_rule_played_forward_starts_what_fits_and_defers_what_reads_a_deferred_cell():
    """Two workers, 100 minutes: A (60) and C (50) start at once; B reads A and waits for it,
    then fits (60 + 30); D (70) no longer fits when a worker frees at 50; E's cost is unknown;
    F reads D."""
    needs = {"B": "A", "F": "D"}
    minutes = {"A": 60.0, "B": 30.0, "C": 50.0, "D": 70.0, "E": None, "F": 1.0}
    started, deferred = simulate(list("ABCDEF"), minutes, needs.get, set(), 2, 100.0)
    assert started == ["A", "B", "C"] and deferred == ["D", "E", "F"]
    # B's input already finished before the call: it starts at once, so D fits beside it
    started, deferred = simulate(list("BCD"), minutes, needs.get, {"A"}, 2, 100.0)
    assert started == ["B", "C", "D"] and deferred == []
    # one worker: everything in plan order, as long as it fits
    started, deferred = simulate(list("ACD"), minutes, needs.get, set(), 1, 115.0)
    assert started == ["A", "C"] and deferred == ["D"]


def test_the_time_left_of_a_cell_counts_its_checkpoint(tmp_path, monkeypatch):
    p = load_protocol("table1")
    dtwil = Cell("dtwil", "M+B", 0)
    assert run_module.CallEstimates(p, tmp_path, {}).expected(dtwil) == 90  # acil/costs.toml
    episodes = tmp_path / dtwil.folder / "dtwil" / "episodes.csv"
    episodes.parent.mkdir(parents=True)
    episodes.write_text("iteration,expert,steps\n0,0,20000\n1,1,5000\n")
    assert run_module.CallEstimates(p, tmp_path, {}).expected(dtwil) == 90  # no checkpoint: a log
    (episodes.parent / "state.json").write_text("{}")
    assert run_module.CallEstimates(p, tmp_path, {}).expected(dtwil) == pytest.approx(45)
    unknown = Cell("learner", "W+B", 0, "gail", "original")
    monkeypatch.setattr(run_module, "_recorded_costs", lambda: {"learners": {}})
    assert run_module.CallEstimates(p, tmp_path, {}).expected(unknown) is None


def _tiny(tmp_path, monkeypatch, minutes=None, wall_s=0.0):
    """The tiny grid with DTWIL expected to take 90 minutes and every learner one minute (or
    ``minutes[method]``); no cell really runs (each start is recorded, and reports
    ``wall_s``)."""
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    minutes = minutes or {}
    monkeypatch.setattr(run_module, "estimate_minutes", lambda protocol, cell, finished: 90.0
                        if cell.kind == "dtwil" else minutes.get(cell.method, 1.0))
    ran: list[str] = []

    def fake_execute(protocol_path, cell, out, progress=False):
        ran.append(cell.name)
        return {"cell": cell, "status": "done", "wall_s": wall_s}

    monkeypatch.setattr(run_module, "execute_cell", fake_execute)
    return path, ran


def test_a_call_starts_only_what_fits_and_defers_the_rest(tmp_path, monkeypatch):
    path, ran = _tiny(tmp_path, monkeypatch)
    lines: list[str] = []
    statuses = {s["cell"].name: s for s in reproduce(str(path), tmp_path / "out",
                                                      time_limit=30, log=lines.append)}
    assert ran == ["M+B bc/original seed 0", "M+B gaifo/original seed 0"]
    dtwil = statuses["M+B DTWIL surrogates seed 0"]
    assert dtwil["status"] == "deferred"
    assert dtwil["error"].startswith("expected 1 h 30 min, ") and "left of the time limit" in \
        dtwil["error"]
    for name in ("M+B bc/surrogate seed 0", "M+B gaifo/surrogate seed 0"):
        assert statuses[name] == {"cell": statuses[name]["cell"], "status": "deferred",
                                  "error": "needs M+B DTWIL surrogates seed 0, which was "
                                           "deferred"}
    assert any(line.startswith("deferred: M+B DTWIL surrogates seed 0 (expected 1 h 30 min")
               for line in lines)
    assert run_module.main_exit_code(list(statuses.values())) == 1
    assert not (tmp_path / "out/dtwil/M-B/seed0/result.json").exists()


def test_a_long_enough_limit_runs_everything(tmp_path, monkeypatch):
    path, ran = _tiny(tmp_path, monkeypatch)
    statuses = reproduce(str(path), tmp_path / "out", time_limit=120, log=lambda *_: None)
    assert [s["status"] for s in statuses] == ["done"] * 5 and len(ran) == 5
    assert ran[0] == "M+B DTWIL surrogates seed 0"


def test_the_plan_lists_what_would_start(tmp_path, monkeypatch, capsys):
    from acil.cli import main

    path, ran = _tiny(tmp_path, monkeypatch)
    assert main(["reproduce", str(path), "--out", str(tmp_path / "out"), "--plan",
                 "--workers", "2", "--time-limit", "30m"]) == 0
    out = capsys.readouterr().out
    assert ran == [] and not (tmp_path / "out").exists()
    assert ("within a time limit of 30 min on 2 worker(s): 2 of 5 unfinished cell(s) start "
            "(about 2 min of one core); 3 deferred to a later call") in out
    assert "  starts: M+B bc/original seed 0 (1 min)" in out
    assert "  starts: M+B gaifo/original seed 0 (1 min)" in out
    assert ("longer than the whole limit, so no call of it finishes them unless their "
            "checkpoints outlive the machine: 1 cell(s): M+B DTWIL surrogates seed 0 "
            "(1 h 30 min)") in out


def test_a_bad_time_limit_is_one_line_with_exit_2(tmp_path, capsys):
    from acil.cli import main

    assert main(["reproduce", "smoke", "--out", str(tmp_path / "o"), "--time-limit",
                 "soon"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--time-limit 'soon' is not a duration" in err
    assert not (tmp_path / "o").exists()
    with pytest.raises(ACILError, match="time_limit must be positive"):
        reproduce("smoke", tmp_path / "o", time_limit=0, log=lambda *_: None)



def test_the_speed_of_the_machine_scales_an_estimate_by_its_own_kind_only():
    speed = SpeedRecord()
    assert speed.factor([("learner", "gail"), ("learner",)]) == 1.0  # nothing measured yet
    speed.record([("learner", "gail"), ("learner",)], 0.2)
    speed.record([("learner", "gail"), ("learner",)], 0.3)
    speed.record([("learner", "bco"), ("learner",)], 0.5)
    assert speed.factor([("learner", "gail"), ("learner",)]) == 0.3  # the slowest gail cell
    assert speed.factor([("learner", "sail"), ("learner",)]) == 0.5  # the slowest learner
    assert speed.factor([("dtwil", None), ("dtwil",)]) == 1.0  # never a learner's speed


@pytest.mark.parametrize("wall_s,gaifo_runs", [(12.0, True), (60.0, False)])
def test_a_call_learns_the_machine_speed_from_the_cells_it_finishes(tmp_path, monkeypatch,
                                                                    wall_s, gaifo_runs):
    """BC, expected 1 minute, takes 12 s (a machine five times faster than the estimates),
    so GAIfO's 50 minutes become 10 and fit in the 30 left; at 60 s they do not."""
    path, ran = _tiny(tmp_path, monkeypatch, minutes={"bc": 1.0, "gaifo": 50.0}, wall_s=wall_s)
    statuses = {s["cell"].name: s for s in reproduce(str(path), tmp_path / "out",
                                                      only=["original"], time_limit=30,
                                                      log=lambda *_: None)}
    assert ran[0] == "M+B bc/original seed 0"
    gaifo = statuses["M+B gaifo/original seed 0"]
    assert (gaifo["status"] == "done") is gaifo_runs
    if not gaifo_runs:
        assert gaifo["error"].startswith("expected 50 min, ")


def test_a_cell_finished_in_the_call_gives_its_own_wall_clock(tmp_path):
    p = load_protocol("table1")
    costs = run_module._recorded_costs()
    gail_cost, bco_cost = costs["learners"]["gail"], costs["learners"]["bco"]
    estimates = run_module.CallEstimates(p, tmp_path, {})
    gail0 = Cell("learner", "H+B", 0, "gail", "original")
    gail1 = Cell("learner", "H+B", 1, "gail", "original")
    assert estimates.expected(gail0) == pytest.approx(gail_cost)
    estimates.finished(gail0, 120.0, {"wall_time_s": 120.0})
    assert estimates.expected(gail1) == pytest.approx(2.0)  # this call's own cell, unscaled
    bco = Cell("learner", "H+B", 0, "bco", "original")
    assert estimates.expected(bco) == pytest.approx(bco_cost * 2.0 / gail_cost)  # gail's speed
    dtwil = Cell("dtwil", "H+B", 0)
    assert estimates.expected(dtwil) == pytest.approx(costs["dtwil"]["H+B"])  # not a learner's
