"""surrogate.profiling: exclusive phase times, nothing while off, no effect on a DTWIL run;
and benchmarks/dtwil_run.py's input checks and record."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

import acgym.datasets as datasets
import surrogate.profiling as profiling
from acgym.errors import ACILError
from surrogate.dtwil import generate_surrogates, make_config
from surrogate.profiling import TIMER, PhaseTimer, profile

ROOT = Path(__file__).resolve().parents[1]


class FakeClock:
    """``perf_counter`` stand-in: each call returns the next of the given times."""

    def __init__(self, times):
        self.times = list(times)

    def __call__(self):
        return self.times.pop(0)


def test_phases_are_exclusive_and_add_up(monkeypatch):
    timer = PhaseTimer(enabled=True)
    # enter outer at 0, enter inner at 1, leave inner at 4, enter inner at 5, leave at 6,
    # leave outer at 10: inner 3 + 1, outer 1 + 1 + 4 (its own time only)
    monkeypatch.setattr(profiling.time, "perf_counter", FakeClock([0, 1, 4, 5, 6, 10]))
    with timer.phase("outer"):
        with timer.phase("inner"):
            pass
        with timer.phase("inner"):
            pass
    assert timer.seconds == {"outer": 6.0, "inner": 4.0}
    assert timer.calls == {"outer": 1, "inner": 2}
    assert timer.total() == 10.0 and timer.total("inn") == 4.0
    timer.count("samples", 3)
    timer.count("samples", 2)
    timer.event("episode", steps=7)
    assert timer.counters == {"samples": 5}
    assert timer.events == [{"event": "episode", "steps": 7, "seconds": timer.seconds,
                             "calls": timer.calls, "counters": timer.counters}]
    assert timer.events[0]["seconds"] is not timer.seconds  # a snapshot, not a view


def test_an_exception_leaves_the_phase_and_propagates(monkeypatch):
    timer = PhaseTimer(enabled=True)
    monkeypatch.setattr(profiling.time, "perf_counter", FakeClock([0, 2, 3, 5]))
    with pytest.raises(ValueError, match="boom"):
        with timer.phase("outer"):
            with timer.phase("inner"):
                raise ValueError("boom")
    assert timer.seconds == {"outer": 4.0, "inner": 1.0} and timer._stack == []


def test_off_it_records_nothing_and_reads_no_clock(monkeypatch):
    timer = PhaseTimer()

    def no_clock():
        raise AssertionError("the clock was read while the timer was off")

    monkeypatch.setattr(profiling.time, "perf_counter", no_clock)
    assert timer.phase("a") is timer.phase("b")  # one shared do-nothing context manager
    with timer.phase("a"):
        timer.count("n", 4)
        timer.event("episode", steps=1)
    assert (timer.seconds, timer.calls, timer.counters, timer.events) == ({}, {}, {}, [])
    assert not TIMER.enabled


def test_profile_switches_the_module_timer_on_for_its_block_only():
    with profile() as timer:
        assert timer is TIMER and TIMER.enabled
        with TIMER.phase("x"):
            pass
        with pytest.raises(ACILError, match="already active"):
            with profile():
                pass
    assert not TIMER.enabled and TIMER.calls == {"x": 1}
    with profile():  # starts from zero
        pass
    assert TIMER.calls == {}


def _config(task, budget):
    return make_config(
        task, "quick", budget=budget, seed=2, device="cpu", episode_cap=1.0,
        planner={"horizon": 4, "population": 16, "elites": 4, "cem_iterations": 2},
        model={"ensemble_size": 2, "hidden": 16, "n_layers": 1, "epochs": 2},
    )


def _experts(source, n, length):
    from acgym.datasets import Trajectory

    return [Trajectory(obs=d.obs[: length + 1], acts=d.acts[:length], rews=d.rews[:length])
            for d in list(datasets.load(source).trajectories)[:n]]


@pytest.mark.parametrize("task, source", [("M+O", "acil/maze2d-expert-v0"),
                                          ("H+M", "acil/hopper-expert-v0")])
def test_the_timer_does_not_change_a_run(task, source, tmp_path):
    """The same seed gives bit-identical rollouts, surrogates and model weights with the timer
    on and off (M+O: rejection sampling and projection; H+M: termination penalty)."""
    torch.set_num_threads(1)
    experts = _experts(source, 2, 12)
    config = _config(task, budget=36)
    off = generate_surrogates(config, experts, tmp_path / "off", progress=False,
                              tensorboard=False)
    with profile() as timer:
        on = generate_surrogates(config, experts, tmp_path / "on", progress=False,
                                 tensorboard=False)
    assert on.state.history and on.state.env_steps == off.state.env_steps == 36
    strip = [{k: v for k, v in h.items() if "seconds" not in k} for h in on.state.history]
    assert strip == [{k: v for k, v in h.items() if "seconds" not in k}
                     for h in off.state.history]
    assert on.best_dtw == off.best_dtw
    for a, b in zip(on.rollouts, off.rollouts, strict=True):
        for field in ("obs", "acts", "rews"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert sorted(on.surrogates) == sorted(off.surrogates)
    with np.load(tmp_path / "on" / "model.npz") as x, np.load(tmp_path / "off" / "model.npz") as y:
        assert x.files == y.files
        for k in x.files:
            np.testing.assert_array_equal(x[k], y[k])
    # what the timer saw
    for name in ("planning/model", "planning/dtw", "planning/cem", "planning/objective",
                 "planning/controller", "planning/setup", "fit/model", "env/step",
                 "env/reset", "env/make", "scoring", "checkpoint/files"):
        assert timer.calls.get(name, 0) > 0, name
    assert timer.calls["env/step"] == 36
    assert timer.calls["planning/projection"] > 0  # ERC's expert action, the executed action
    assert timer.calls["planning/model"] == 36 * 2 * 4  # steps x CEM iterations x horizon
    if task == "M+O":
        assert timer.calls["planning/constraint"] > 0
        assert timer.counters["constraint/checked"] > 0
    else:
        assert timer.calls["planning/termination"] >= 36 * 2  # once more with a fall risk
    episodes = [e for e in timer.events if e["event"] == "episode"]
    assert [e["iteration"] for e in episodes] == list(range(on.state.iteration))
    # the two 12-step demos, then each episode's rollout added (at most 12 steps each:
    # episode_cap=1; a Hopper episode ends sooner when it falls)
    steps = [h["steps"] for h in on.state.history]
    assert [e["steps"] for e in episodes] == steps
    assert [e["transitions"] for e in episodes] == [24 + sum(steps[:k])
                                                    for k in range(len(steps))]
    assert all(e["seconds"]["fit/model"] >= 0 for e in episodes)


def _load_benchmark():
    spec = importlib.util.spec_from_file_location("dtwil_run", ROOT / "benchmarks" /
                                                  "dtwil_run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("argv, match", [
    (["--task", "X+Y", "--preset", "quick", "--budget", "10"], "unknown task 'X\\+Y'"),
    (["--task", "M+B", "--preset", "huge", "--budget", "10"], "unknown preset 'huge'"),
    (["--task", "M+B", "--preset", "quick", "--budget", "0"], "--budget must be at least 1"),
    (["--task", "M+B", "--preset", "quick", "--budget", "5", "--planner", "horizn=3"],
     "unknown planner setting"),
])
def test_the_benchmark_refuses_bad_input_in_one_line(argv, match, capsys, monkeypatch):
    import acil.cli
    import surrogate.dtwil

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the input was checked")

    monkeypatch.setattr(acil.cli, "_load_experts", no_work)
    monkeypatch.setattr(surrogate.dtwil, "generate_surrogates", no_work)
    bench = _load_benchmark()
    assert bench.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dtwil_run.py: error: ") and "\n" not in err
    assert re.search(match, err)


def test_the_benchmark_record_adds_up(tmp_path, capsys):
    torch.set_num_threads(1)
    bench = _load_benchmark()
    path = tmp_path / "r.json"
    argv = ["--task", "M+B", "--preset", "quick", "--budget", "40", "--n-experts", "1",
            "--planner", "horizon=4", "--planner", "population=10", "--planner", "elites=2",
            "--planner", "cem_iterations=1", "--model", "epochs=1", "--model", "hidden=8",
            "--no-progress", "--json", str(path), "--out", str(tmp_path / "run")]
    assert bench.main(argv) == 0
    out = capsys.readouterr().out
    assert "planning: model calls" in out and "other (remainder)" in out
    record = json.loads(path.read_text())
    total = sum(p["seconds"] for p in record["phases"].values())
    assert total == pytest.approx(record["wall_seconds"], rel=1e-9)
    assert record["env_steps"] == 40 and record["phases"]["env/step"]["calls"] == 40
    assert record["config"]["planner"]["horizon"] == 4 and record["threads"] == 1
    assert "benchmarks/dtwil_run.py --task M+B --preset quick" in record["command"]
    assert {"torch", "numpy"} <= set(record["versions"]) and "commit" in record["git"]
    rows = record["episode_rows"]
    assert len(rows) == record["episodes"] >= 1
    assert rows[0]["transitions"] == record["expert_steps"][0]
    assert record["extrapolation"]["env_steps"] == 50_000
    assert (tmp_path / "run" / "state.json").exists()
    assert bench.main(argv) == 2  # the checkpoint is there now: refused before any work
