"""acil reproduce: the plan, cost estimates, a tiny grid end to end, resume, refusal of cells of
another protocol, the report, and the command line's one-line errors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from acgym.errors import ACILError
from acil.protocol import load_protocol, tomllib
from acil.reproduce import Cell, ProtocolMismatchError, estimate_minutes, plan, reproduce
from acil.reproduce import run as run_module
from acil.reproduce.report import difference_text, write_report
from acil.stats import bootstrap_mean_difference

TINY = """
version = "tiny-v1"
title = "test grid"
tasks = ["M+B"]
methods = ["bc", "gaifo"]
data = ["original", "surrogate"]
seeds = [0]
[budget]
env_steps = 150
bc_batches = 20
[evaluation]
validation_seed = 1_000_000
validation_episodes = 1
test_seed = 2_000_000
test_episodes = 2
eval_every = 100
bc_eval_every = 10
[learners.gaifo]
gen_algo = "ppo"
gen_kwargs = { n_steps = 64, batch_size = 32, n_epochs = 1 }
demo_batch_size = 32
[dtwil.maze2d]
profile = "quick"
planner = { horizon = 3, population = 8, elites = 2, cem_iterations = 1 }
model = { ensemble_size = 2, hidden = 8, n_layers = 1, epochs = 1 }
reductions = ["tiny"]
"""


def test_table1_plan_is_breadth_first_and_filters():
    p = load_protocol("table1")
    cells = plan(p)
    assert len(cells) == 8 * 3 + 8 * 10 * 2 * 3
    seeds = [c.seed for c in cells]
    assert seeds == sorted(seeds), "every cell at seed 0 before any at seed 1"
    assert [c.task for c in cells if c.kind == "dtwil"][:8] == list(p.tasks)
    for seed in p.seeds:
        for task in p.tasks:
            row = [c for c in cells if (c.seed, c.task) == (seed, task)]
            stages = [c.stage for c in row]
            assert stages == sorted(stages, key=["dtwil", "bc", "learners"].index)
            assert row[0].kind == "dtwil" and len(row) == 21
    first_row = [c.name for c in cells[:3]]
    assert first_row == ["M+B DTWIL surrogates seed 0", "M+B bc/original seed 0",
                         "M+B bc/surrogate seed 0"]
    only = plan(p, ["H+M", "bc"])
    assert {(c.kind, c.method, c.data) for c in only} == {
        ("dtwil", None, None), ("learner", "bc", "original"), ("learner", "bc", "surrogate")}
    assert all(c.task == "H+M" for c in only) and len(only) == 9
    assert {c.kind for c in plan(p, ["dtwil"])} == {"dtwil"}
    assert not [c for c in plan(p, ["original"]) if c.kind == "dtwil"]
    first_seed = plan(p, ["seed0"])
    assert first_seed == [c for c in cells if c.seed == 0] and len(first_seed) == 168
    assert [c.name for c in plan(p, ["HC+B", "seed1", "dtwil"])] == [
        "HC+B DTWIL surrogates seed 1"]
    with pytest.raises(ACILError, match="has seeds seed0, seed1, seed2"):
        plan(p, ["seed7"])


def test_estimates_come_from_the_records_or_finished_cells():
    p = load_protocol("table1")
    costs = tomllib.loads((Path(__file__).parents[1] / "acil/costs.toml").read_text())
    for task in ("M+B", "W+B"):  # table1-v1's env_steps are the records' 50K: taken as they are
        assert estimate_minutes(p, Cell("dtwil", task, 0), {}) == costs["dtwil"][task]
    cell = Cell("learner", "H+B", 0, "gail", "original")
    recorded = costs["learners"]["gail"]
    # Wipe: the record plus the simulator over 50K training steps, 5 validation evaluations
    # of 5 episodes and 20 test episodes, each 500 steps
    ms = costs["wipe"]["ms_per_step"]
    wipe = Cell("learner", "W+B", 0, "gail", "original")
    assert estimate_minutes(p, wipe, {}) == pytest.approx(
        recorded + (50_000 + (5 * 5 + 20) * 500) * ms / 60_000)
    wipe_bc = Cell("learner", "W+L2", 0, "bc", "original")  # 10 evaluations, no env steps
    assert estimate_minutes(p, wipe_bc, {}) == pytest.approx(
        costs["learners"]["bc"] + (10 * 5 + 20) * 500 * ms / 60_000)
    # a finished Wipe cell of the method replaces the estimate
    wb = {Cell("learner", "W+B", 0, "bc", "original"): {"wall_time_s": 593.0}}
    assert estimate_minutes(p, wipe_bc, wb) == pytest.approx(593 / 60)
    assert estimate_minutes(p, Cell("learner", "W+B", 0, "nope", "original"), {}) is None
    assert estimate_minutes(p, cell, {}) == recorded  # no H+B cell yet: the record
    finished = {Cell("learner", "H+M", 1, "gail", "original"): {"wall_time_s": 600.0}}
    assert estimate_minutes(p, cell, finished) == 10  # same method on the same env family
    mb = {Cell("dtwil", "M+B", 0): {"wall_time_s": 36 * 60.0}}
    assert estimate_minutes(p, Cell("dtwil", "M+B", 1), mb) == 36  # its own task's cell
    assert estimate_minutes(p, Cell("dtwil", "M+O", 0), mb) == costs["dtwil"]["M+O"]  # not M+B's


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    root = tmp_path_factory.mktemp("reproduce")
    path = root / "tiny.toml"
    path.write_text(TINY)
    out = root / "out"
    statuses = reproduce(str(path), out, workers=1, log=lambda *_: None)
    return path, out, statuses


def test_a_tiny_grid_runs_end_to_end_with_provenance(grid):
    path, out, statuses = grid
    assert [s["status"] for s in statuses] == ["done"] * 5, statuses
    dtwil = json.loads((out / "dtwil/M-B/seed0/result.json").read_text())
    assert (out / "dtwil/M-B/seed0/surrogate.hdf5").exists() and dtwil["env_steps"] == 150
    result = json.loads((out / "runs/M-B/gaifo/surrogate/seed0/result.json").read_text())
    prov = result["provenance"]
    assert prov["protocol"] == "tiny-v1" and len(prov["protocol_sha256"]) == 64
    assert prov["settings"]["learner"]["validation_seed"] == 1_000_000
    assert [d["source"] for d in prov["data"]] == ["acil/maze2d-expert-v0",
                                                   "dtwil/M-B/seed0/surrogate.hdf5"]
    assert all(len(d["sha256"]) == 64 for d in prov["data"])
    assert prov["packages"]["torch"] and "commit" in prov["git"] and prov["wall_s"] > 0
    assert prov["cpu"]["model"] and prov["cpu"]["torch_capability"]
    for record in (prov, dtwil["provenance"]):  # one start each, with the code it ran
        assert [set(v) for v in record["code_versions"]] == [{"commit", "dirty", "started"}]
        assert record["code_versions"][0]["commit"] == record["git"]["commit"]
    assert result["final_seed"] == 2_000_000 and result["final"]["n_episodes"] == 2
    bc = json.loads((out / "runs/M-B/bc/original/seed0/result.json").read_text())
    assert bc["best_step"] in (10, 20)  # chosen on the validation starts, in gradient steps


def test_every_start_of_a_cell_is_recorded_with_its_code(tmp_path, monkeypatch):
    """A resumed cell lists the commit of each start (here two, the second on other code)."""
    from acil.reproduce import cells

    first = cells.record_code_version(tmp_path)
    monkeypatch.setattr(cells, "git_commit", lambda root=None: {"commit": "f" * 40,
                                                                 "dirty": False})
    both = cells.record_code_version(tmp_path)
    assert both[0] == first[0] and both[1]["commit"] == "f" * 40 and len(both) == 2
    p = load_protocol("table1")
    record = cells.provenance(p, Cell("dtwil", "M+B", 0), {}, [], folder=tmp_path)
    assert record["code_versions"] == both
    assert "code_versions" not in cells.provenance(p, Cell("dtwil", "M+B", 0), {}, [])
    again = cells.record_code_version(tmp_path, resumed=False)  # from scratch: only this start
    assert len(again) == 1 and again[0]["commit"] == "f" * 40


def test_a_start_resumes_only_where_the_cell_has_a_checkpoint(tmp_path):
    from acil.compare.execute import CALLBACK_STATE

    dtwil, learner = Cell("dtwil", "M+B", 0), Cell("learner", "M+B", 0, "gail", "original")
    assert not run_module._has_checkpoint(dtwil, tmp_path)
    assert not run_module._has_checkpoint(learner, tmp_path)
    (tmp_path / "dtwil").mkdir()
    (tmp_path / "dtwil" / "state.json").write_text("{}")
    (tmp_path / CALLBACK_STATE).write_text("{}")
    assert run_module._has_checkpoint(dtwil, tmp_path)
    assert run_module._has_checkpoint(learner, tmp_path)


def test_a_finished_grid_is_skipped(grid, monkeypatch):
    path, out, _ = grid
    monkeypatch.setattr(run_module, "execute_cell", lambda *a, **k: pytest.fail("ran again"))
    assert {s["status"] for s in reproduce(str(path), out, log=lambda *_: None)} == {"skipped"}


def test_cells_of_another_protocol_are_refused(grid, tmp_path):
    path, out, _ = grid
    other = tmp_path / "tiny.toml"
    other.write_text(TINY.replace("tiny-v1", "tiny-v2"))
    with pytest.raises(ProtocolMismatchError, match="not tiny-v2"):
        reproduce(str(other), out, log=lambda *_: None)
    edited = tmp_path / "edited.toml"
    edited.write_text(TINY.replace("bc_batches = 20", "bc_batches = 30"))
    with pytest.raises(ProtocolMismatchError, match="another tiny-v1 file"):
        reproduce(str(edited), out, log=lambda *_: None)


def test_a_changed_setting_of_a_stored_cell_is_refused(grid, tmp_path):
    import shutil

    path, out, _ = grid
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    result = copy / "runs/M-B/bc/original/seed0/result.json"
    payload = json.loads(result.read_text())
    payload["provenance"]["settings"]["learner"]["bc_batches"] = 99
    result.write_text(json.dumps(payload))
    with pytest.raises(ProtocolMismatchError, match="bc_batches: stored 99, now 20"):
        reproduce(str(path), copy, log=lambda *_: None)


def test_estimates_learn_from_finished_cells_outside_the_selection(grid, tmp_path):
    import shutil

    path, out, _ = grid
    p = load_protocol(str(path))
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    bc = Cell("learner", "M+B", 0, "bc", "original")
    gaifo = Cell("learner", "M+B", 0, "gaifo", "original")
    basis = run_module.estimate_basis(p, copy, {})  # as for --only dtwil: none selected is done
    assert set(basis) == set(plan(p)) and basis[bc]["wall_time_s"] > 0
    assert estimate_minutes(p, bc, basis) == pytest.approx(basis[bc]["wall_time_s"] / 60)
    result = copy / gaifo.folder / "result.json"
    payload = json.loads(result.read_text())
    payload["provenance"]["settings"]["budget"] = "other"
    result.write_text(json.dumps(payload))
    assert gaifo not in run_module.estimate_basis(p, copy, {})  # left out, refused when run


def test_the_report_renders_the_tables(grid, tmp_path):
    path, out, _ = grid
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs/tiny_notes.md").write_text("# diagnoses\n")
    report = write_report(load_protocol(str(path)), out, docs=tmp_path / "docs")
    md = (tmp_path / "docs/tiny.md").read_text()
    assert "[tiny_notes.md](tiny_notes.md)" in md  # the hand-written page beside it
    assert report["done"] == 5 == report["cells"]
    for heading in ("## Table 1: score", "Projected BC against DTWIL+BC", "with and without",
                    "The surrogate demonstrations", "Wall clock"):
        assert heading in md
    assert "| **DTWIL+BC** |" in md and "0.77 ± 0.04" in md  # the paper's number beside
    cost = md.split("## Cost per cell", 1)[1].split("\n## ", 1)[0]
    assert re.search(r"\| BC \| original \| \d+\.\d \(\d+ %\) \|", cost)  # share recorded
    rates = md.split("## Training throughput", 1)[1].split("\n## ", 1)[0]
    assert re.search(r"\| BC \| original \| - / \d+ \|", rates)  # no env steps; batches/s
    assert re.search(r"\| GAIfO \| original \| \d+ / \d+ \|", rates)
    rows = (tmp_path / "docs/tiny.csv").read_text().splitlines()
    assert rows[0].startswith("task,method,data,seed,score,d_dtw,env_steps,wall_s")
    assert len(rows) == 1 + 5


def test_cli_errors_are_one_line_with_exit_2(capsys, tmp_path):
    from acil.cli import main

    assert main(["reproduce", "table9", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "shipped protocols" in err
    assert main(["reproduce", "smoke", "--out", str(tmp_path), "--only", "Q+Z"]) == 2
    assert "not a task, method, data kind or seed" in capsys.readouterr().err
    assert main(["reproduce", "smoke", "--out", str(tmp_path), "--workers", "0"]) == 2


def test_plan_only_runs_nothing(tmp_path, capsys):
    from acil.cli import main

    assert main(["reproduce", "table1", "--out", str(tmp_path / "t"), "--plan"]) == 0
    out = capsys.readouterr().out
    # every cell has an estimate, Wipe's learners included (acil/costs.toml [wipe])
    assert "504 cells" in out and "unknown cost" not in out and "to run:" in out
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("minutes, text", [
    (None, "?"), (0.5, "30 s"), (0.999, "1 min"), (12.4, "12 min"), (59.7, "1 h 0 min"),
    (200.0, "3 h 20 min"), (539.7, "9 h 0 min")])
def test_durations_read_in_whole_units(minutes, text):
    assert run_module.format_minutes(minutes) == text


def test_bootstrap_interval_of_a_difference():
    d, lo, hi = bootstrap_mean_difference([3.0, 4.0, 5.0], [1.0, 1.5, 2.0], seed=0)
    assert d == pytest.approx(2.5) and lo < d < hi and lo > 0
    assert bootstrap_mean_difference([1.0, 1.0], [0.0, 0.0]) == (1.0, 1.0, 1.0)
    again = bootstrap_mean_difference([3.0, 4.0, 5.0], [1.0, 1.5, 2.0], seed=0)
    assert again == (d, lo, hi)
    from acgym.errors import ACILError

    with pytest.raises(ACILError, match=">= 2 values"):
        bootstrap_mean_difference([1.0], [2.0, 3.0])


def test_the_bc_against_dtwil_interval_waits_for_three_seeds():
    # Maze2d scores are success rates (two decimals), the others returns (no decimals)
    assert difference_text([0.9], [0.8, 0.7], "M+B") == "-"
    two = difference_text([0.92, 0.86], [0.92, 0.84], "M+B")
    assert two == "+0.01 (2 seeds; the interval needs 3)"
    three = difference_text([600.0, 590.0, 610.0], [200.0, 150.0, 180.0], "HC+B")
    d, lo, hi = bootstrap_mean_difference([600.0, 590.0, 610.0], [200.0, 150.0, 180.0], seed=0)
    assert three == f"{d:+.0f} [{lo:+.0f}, {hi:+.0f}]" and lo > 0


def test_a_failed_dtwil_cell_blocks_what_reads_it(tmp_path, monkeypatch):
    path = tmp_path / "bc_only.toml"
    path.write_text(TINY.replace('methods = ["bc", "gaifo"]', 'methods = ["bc"]'))

    def broken(*args, **kwargs):
        raise RuntimeError("planner exploded")

    monkeypatch.setattr(run_module, "run_dtwil_cell", broken)
    statuses = reproduce(str(path), tmp_path / "out", log=lambda *_: None)
    got = {s["cell"].name: s["status"] for s in statuses}
    assert got == {"M+B DTWIL surrogates seed 0": "failed", "M+B bc/original seed 0": "done",
                   "M+B bc/surrogate seed 0": "blocked"}
    assert "planner exploded" in (tmp_path / "out/dtwil/M-B/seed0/error.txt").read_text()


def test_export_copies_only_the_small_files_and_the_report_reads_them(grid, tmp_path):
    from acil.reproduce.export import export_cells

    path, out, _ = grid
    protocol = load_protocol(str(path))
    dest = tmp_path / "results"
    written = export_cells(protocol, out, dest)
    names = {p.name for p in written}
    assert names == {"protocol.toml", "result.json", "evals.csv", "progress.csv",
                     "episodes.csv", "surrogate.hdf5"}
    assert not list(dest.rglob("*.zip")) and not list(dest.rglob("*.npz"))
    assert [p.relative_to(dest).as_posix() for p in dest.rglob("*.hdf5")] == [
        "dtwil/M-B/seed0/surrogate.hdf5"]  # what the learners on surrogate data read
    assert export_cells(protocol, out, dest) == []  # unchanged files are not rewritten
    report = write_report(protocol, dest, docs=tmp_path / "docs", plots=False)
    assert report["done"] == 5


def test_export_leaves_out_running_cells_and_dtwil_cells_without_their_surrogates(grid,
                                                                                   tmp_path):
    """A finished DTWIL cell making its lost surrogates again rewrites its log as it goes: the
    export keeps the tree's copy, as it does for a DTWIL cell whose surrogates are gone."""
    import os
    import shutil
    import socket

    from acil.claims import CLAIM_FILE
    from acil.reproduce.export import export_cells

    path, grid_out, _ = grid
    protocol = load_protocol(str(path))
    out, dest = tmp_path / "out", tmp_path / "results"
    shutil.copytree(grid_out, out)
    export_cells(protocol, out, dest)
    log = "dtwil/M-B/seed0/dtwil/episodes.csv"
    kept = (dest / log).read_bytes()
    (out / log).write_text("iteration,expert,steps\n0,0,17\n")  # a run going on
    claim = out / "dtwil/M-B/seed0" / CLAIM_FILE
    claim.write_text(json.dumps({"host": socket.gethostname(), "pid": os.getpid(),
                                 "started": "now"}))
    assert export_cells(protocol, out, dest) == [] and (dest / log).read_bytes() == kept
    claim.unlink()
    (out / "dtwil/M-B/seed0/surrogate.hdf5").unlink()
    assert export_cells(protocol, out, dest) == [] and (dest / log).read_bytes() == kept
    assert (dest / "dtwil/M-B/seed0/surrogate.hdf5").exists()


def test_a_cell_another_process_runs_is_busy_and_blocks_what_reads_it(tmp_path):
    import os
    import socket

    from acil.claims import CLAIM_FILE

    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    out = tmp_path / "out"
    claimed = out / "dtwil/M-B/seed0"
    claimed.mkdir(parents=True)
    (claimed / CLAIM_FILE).write_text(json.dumps(
        {"host": socket.gethostname(), "pid": os.getppid(), "started": "now"}))
    lines: list[str] = []
    statuses = {s["cell"].name: s for s in reproduce(str(path), out, only=["bc"],
                                                      log=lines.append)}
    assert statuses["M+B DTWIL surrogates seed 0"]["status"] == "busy"
    assert statuses["M+B bc/original seed 0"]["status"] == "done"  # reads nothing of it
    blocked = statuses["M+B bc/surrogate seed 0"]
    assert blocked["status"] == "blocked" and "another process is running" in blocked["error"]
    assert not (claimed / "result.json").exists() and (claimed / CLAIM_FILE).exists()
    assert any("busy: M+B DTWIL" in line and CLAIM_FILE in line for line in lines)
    assert f"running now: M+B DTWIL surrogates seed 0 (process {os.getppid()}" in lines[0]
    assert "no checkpoint yet" in lines[0]
    assert run_module.main_exit_code(list(statuses.values())) == 1


def test_the_progress_of_a_running_cell_comes_from_its_checkpoint(tmp_path):
    from acil.compare.execute import CALLBACK_STATE

    p = load_protocol("table1")
    dtwil, bc = Cell("dtwil", "H+B", 0), Cell("learner", "H+B", 0, "bc", "original")
    gail = Cell("learner", "H+B", 0, "gail", "original")
    for cell in (dtwil, bc, gail):
        assert run_module.cell_progress(p, cell, tmp_path / cell.folder) == "no checkpoint yet"
    episodes = tmp_path / dtwil.folder / "dtwil" / "episodes.csv"
    episodes.parent.mkdir(parents=True)
    episodes.write_text("iteration,expert,steps\n0,0,136\n1,1,1000\n")
    assert run_module.cell_progress(p, dtwil, tmp_path / dtwil.folder) == \
        "no checkpoint yet"  # an exported cell's log, with nothing to resume
    (episodes.parent / "state.json").write_text("{}")
    assert run_module.cell_progress(p, dtwil, tmp_path / dtwil.folder) == \
        "1,136 of 50,000 env steps"
    for cell, step in ((bc, 2000), (gail, 20480)):
        (tmp_path / cell.folder).mkdir(parents=True)
        (tmp_path / cell.folder / CALLBACK_STATE).write_text(json.dumps({"num_timesteps": step}))
    assert run_module.cell_progress(p, bc, tmp_path / bc.folder) == \
        "2,000 of 10,000 gradient steps"
    assert run_module.cell_progress(p, gail, tmp_path / gail.folder) == \
        "20,480 of 50,000 env steps"
    # the plan counts only what the checkpoints have not done: 59 % of GAIL's estimate
    full, part = (run_module.plan_table(p, [gail], {}, 1, out=where)
                  for where in (None, tmp_path))
    minutes = estimate_minutes(p, gail, {})
    assert f"to run: {run_module.format_minutes(minutes)} of one core" in full
    assert f"to run: {run_module.format_minutes(minutes * 29520 / 50000)} of one core" in part
    assert run_module.format_minutes(minutes) != run_module.format_minutes(minutes * 0.59)


def _exported_without(grid, tmp_path, cell_folder: str) -> Path:
    """The tiny grid exported, its surrogates deleted and one cell's result removed, so that
    the cell must run again on DTWIL surrogates the tree no longer holds."""
    from acil.reproduce.export import export_cells

    path, out, _ = grid
    dest = tmp_path / "exported"
    export_cells(load_protocol(str(path)), out, dest)
    (dest / cell_folder / "result.json").unlink()
    (dest / "dtwil/M-B/seed0/surrogate.hdf5").unlink()  # as in a tree exported without it
    return dest


def test_lost_surrogates_are_made_again_and_must_be_the_recorded_ones(grid, tmp_path):
    from acil.reproduce.cells import content_hash

    path, out, _ = grid
    dtwil_result = json.loads((out / "dtwil/M-B/seed0/result.json").read_text())
    original = content_hash(out / "dtwil/M-B/seed0/surrogate.hdf5")
    assert dtwil_result["surrogate_sha256"] == original
    dest = _exported_without(grid, tmp_path, "runs/M-B/gaifo/surrogate/seed0")
    lines = []
    statuses = reproduce(str(path), dest, log=lines.append)
    got = {s["cell"].name: s["status"] for s in statuses}
    assert got["M+B DTWIL surrogates seed 0"] == "done", got
    assert got["M+B gaifo/surrogate seed 0"] == "done"
    assert any("runs again: M+B DTWIL surrogates seed 0" in line for line in lines)
    assert content_hash(dest / "dtwil/M-B/seed0/surrogate.hdf5") == original
    # the stored result stands: it is the same run's
    assert json.loads((dest / "dtwil/M-B/seed0/result.json").read_text()) == dtwil_result


def test_a_lost_surrogate_file_is_made_again_when_its_cell_is_asked_for(grid, tmp_path):
    from acil.reproduce.cells import content_hash

    path, out, _ = grid
    original = content_hash(out / "dtwil/M-B/seed0/surrogate.hdf5")
    dest = _exported_without(grid, tmp_path, "runs/M-B/gaifo/surrogate/seed0")
    lines = []
    statuses = reproduce(str(path), dest, only=["dtwil"], log=lines.append)
    assert [(s["cell"].name, s["status"]) for s in statuses] == [
        ("M+B DTWIL surrogates seed 0", "done")]  # no reader waits for it: asked for itself
    assert any("runs again: M+B DTWIL surrogates seed 0" in line for line in lines)
    assert content_hash(dest / "dtwil/M-B/seed0/surrogate.hdf5") == original


def test_regenerated_surrogates_that_differ_are_refused(grid, tmp_path):
    path, _, _ = grid
    dest = _exported_without(grid, tmp_path, "runs/M-B/gaifo/surrogate/seed0")
    stored_path = dest / "dtwil/M-B/seed0/result.json"
    stored = json.loads(stored_path.read_text())
    stored["best_dtw_mean"] += 1.0  # as if the lost run had found other surrogates
    stored_path.write_text(json.dumps(stored))
    statuses = reproduce(str(path), dest, log=lambda *_: None)
    got = {s["cell"].name: s for s in statuses}
    assert got["M+B DTWIL surrogates seed 0"]["status"] == "failed"
    assert "SurrogateMismatchError" in got["M+B DTWIL surrogates seed 0"]["error"]
    assert "best_dtw_mean" in got["M+B DTWIL surrogates seed 0"]["error"]
    assert got["M+B gaifo/surrogate seed 0"]["status"] == "blocked"
    assert not (dest / "dtwil/M-B/seed0/surrogate.hdf5").exists()
    assert (dest / "dtwil/M-B/seed0/surrogate.regenerated.hdf5").exists()


def test_a_recorded_hash_that_differs_refuses_the_regenerated_file(grid, tmp_path):
    from acil.reproduce.surrogates import SurrogateMismatchError, accept_regenerated

    path, out, _ = grid
    protocol = load_protocol(str(path))
    cell = Cell("dtwil", "M+B", 0)
    folder = tmp_path / cell.folder
    folder.mkdir(parents=True)
    (folder / "surrogate.hdf5").write_bytes((out / cell.folder / "surrogate.hdf5").read_bytes())
    stored = json.loads((out / cell.folder / "result.json").read_text())
    learner = tmp_path / "runs/M-B/bc/surrogate/seed0"
    learner.mkdir(parents=True)
    (learner / "result.json").write_text(json.dumps({"provenance": {"data": [
        {"source": "dtwil/M-B/seed0/surrogate.hdf5", "sha256": "0" * 64}]}}))
    (folder / "result.json").write_text(json.dumps(stored))
    with pytest.raises(SurrogateMismatchError, match="runs/M-B/bc/surrogate/seed0 recorded"):
        accept_regenerated(protocol, tmp_path, cell, stored, dict(stored))
    assert (folder / "surrogate.regenerated.hdf5").exists()


def test_a_mismatch_says_when_the_stored_run_was_made_on_another_processor():
    from acil.reproduce.cells import cpu_record
    from acil.reproduce.surrogates import _other_cpu

    now = cpu_record()
    assert _other_cpu({"provenance": {"cpu": now}}) == ""
    other = {"model": "Some CPU", "torch_capability": "AVX2"}
    assert "made on Some CPU, AVX2" in _other_cpu({"provenance": {"cpu": other}})
    assert "a processor it does not record" in _other_cpu({"provenance": {}})


def test_an_exported_tree_goes_on_with_its_surrogates(grid, tmp_path):
    from acil.reproduce.export import export_cells

    path, out, _ = grid
    dest = tmp_path / "exported"
    export_cells(load_protocol(str(path)), out, dest)
    (dest / "runs/M-B/gaifo/surrogate/seed0/result.json").unlink()
    statuses = reproduce(str(path), dest, log=lambda *_: None)
    got = {s["cell"].name: s["status"] for s in statuses}
    assert got["M+B DTWIL surrogates seed 0"] == "skipped"  # its dataset came with the tree
    assert got["M+B gaifo/surrogate seed 0"] == "done"
