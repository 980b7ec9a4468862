"""A cell's claim file keeps two processes off one cell, and a dead process's claim is taken
over."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest

from acil.claims import CLAIM_FILE, TORN_AFTER_S, CellBusyError, claim_cell


def dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def write_claim(folder, **record):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CLAIM_FILE).write_text(json.dumps(record))


def test_the_claim_names_this_process_and_goes_with_the_block(tmp_path):
    folder = tmp_path / "cell"
    with claim_cell(folder) as path:
        record = json.loads(path.read_text())
        assert record["pid"] == os.getpid() and record["host"] == socket.gethostname()
    assert not path.exists()
    with pytest.raises(RuntimeError, match="boom"), claim_cell(folder):
        raise RuntimeError("boom")
    assert not (folder / CLAIM_FILE).exists()


def test_a_live_claim_or_one_of_another_host_makes_the_cell_busy(tmp_path):
    live = tmp_path / "live"
    write_claim(live, host=socket.gethostname(), pid=os.getppid(), started="then")
    with pytest.raises(CellBusyError, match=rf"process {os.getppid()} on .*delete .*{CLAIM_FILE}"):
        with claim_cell(live):
            pytest.fail("ran a claimed cell")
    assert json.loads((live / CLAIM_FILE).read_text())["started"] == "then"  # left alone
    other = tmp_path / "other"
    write_claim(other, host="not-" + socket.gethostname(), pid=dead_pid(), started="then")
    with pytest.raises(CellBusyError, match="on not-"):
        with claim_cell(other):
            pytest.fail("ran a claimed cell")


def test_the_claim_of_a_dead_process_is_taken_over(tmp_path):
    folder = tmp_path / "cell"
    write_claim(folder, host=socket.gethostname(), pid=dead_pid(), started="then")
    with claim_cell(folder) as path:
        assert json.loads(path.read_text())["pid"] == os.getpid()
    assert not path.exists()


def test_an_unreadable_claim_is_busy_while_fresh_and_stale_once_old(tmp_path):
    folder = tmp_path / "cell"
    folder.mkdir()
    (folder / CLAIM_FILE).write_text("")  # a claim being written
    with pytest.raises(CellBusyError, match="being written"):
        with claim_cell(folder):
            pytest.fail("ran a claimed cell")
    old = time.time() - 2 * TORN_AFTER_S
    os.utime(folder / CLAIM_FILE, (old, old))  # torn by a process that died writing it
    with claim_cell(folder) as path:
        assert json.loads(path.read_text())["pid"] == os.getpid()


def test_a_claim_replaced_meanwhile_is_not_removed(tmp_path):
    folder = tmp_path / "cell"
    with claim_cell(folder) as path:
        path.write_text(json.dumps({"host": "elsewhere", "pid": 1, "started": "now"}))
    assert json.loads(path.read_text())["host"] == "elsewhere"


def test_this_process_holds_its_own_claim_again_and_the_outer_block_removes_it(tmp_path):
    folder = tmp_path / "cell"
    with claim_cell(folder) as outer:
        with claim_cell(folder) as inner:
            assert inner == outer
        assert outer.exists()  # the inner block leaves it
    assert not outer.exists()


def test_a_comparison_run_another_process_holds_is_busy_and_untouched(tmp_path):
    from acil.compare import CompareConfig, RunSpec, execute_run

    spec = RunSpec("M+B", "bc", "original", 0)
    config = CompareConfig(tasks=["M+B"], methods=["bc"], data=["original"], seeds=[0],
                           out=str(tmp_path), log_formats=["csv"])
    folder = tmp_path / spec.folder
    write_claim(folder, host=socket.gethostname(), pid=os.getppid(), started="then")
    status = execute_run(spec, config)
    assert status["status"] == "busy" and str(os.getppid()) in status["error"]
    assert sorted(p.name for p in folder.iterdir()) == [CLAIM_FILE]
