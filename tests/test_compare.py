"""acil.compare / acil compare: the grid resumes, the table renders from stored results,
missing surrogate data is reported clearly."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch

import acgym.datasets as d
from acgym.errors import ACILError, DatasetError
from acil import compare as runner
from acil.compare import (
    CompareConfig,
    RunSpec,
    backends,
    execute,
    grid,
    render_table,
    run_grid,
    write_report,
)
from acil.compare.cli import add_compare_parser

torch.set_num_threads(1)


def tiny(out, **kwargs):
    base = dict(tasks=["M+B"], methods=["bc"], data=["original"], seeds=[0], out=str(out),
                eval_episodes=1, final_episodes=1, bc_epochs=1, bc_eval_every=1,
                log_formats=["csv"], workers=1,
                experts={"M+B": str(out / "experts.hdf5")})
    base.update(kwargs)
    return CompareConfig(**base)


@pytest.fixture(scope="module")
def small_experts(tmp_path_factory):
    """Three shipped demos as an expert file (fast BC, fast d_dtw)."""
    ds = d.load("acil/maze2d-expert-v0")
    path = tmp_path_factory.mktemp("data") / "experts.hdf5"
    d.save_hdf5(ds.trajectories[:3], path, ds.metadata)
    return path


@pytest.fixture()
def out(tmp_path, small_experts):
    (tmp_path / "experts.hdf5").symlink_to(small_experts)
    return tmp_path


def parse(argv):
    parser = argparse.ArgumentParser()
    add_compare_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["compare", *argv])


def test_grid_maps_dtwil_to_bc_on_surrogate():
    cfg = CompareConfig(tasks=["ACIL/Maze2d-MB-v0"], methods=["bc", "dtwil", "gail"],
                        data=["original", "surrogate"], seeds=[0, 1])
    specs = grid(cfg)
    assert len(specs) == len(set(specs)) == 2 * 2 * 2  # (bc, gail) x 2 data x 2 seeds
    assert RunSpec("M+B", "bc", "surrogate", 1) in specs
    assert all(s.method != "dtwil" for s in specs)
    assert RunSpec("M+B", "bc", "surrogate", 0).folder == "runs/M-B/bc/surrogate/seed0"


def test_runner_resumes(out, monkeypatch):
    cfg = tiny(out, seeds=[0, 1], workers=2)  # the first call runs in a process pool
    first = run_grid(cfg, progress=False)
    assert [s["status"] for s in first] == ["done", "done"]
    result = json.loads((out / "runs/M-B/bc/original/seed0/result.json").read_text())
    assert result["spec"] == {"task": "M+B", "method": "bc", "data": "original", "seed": 0}
    assert len(result["final_per_episode"]["d_dtw"]) == 1
    for name in ("best_model.zip", "evals.csv", "progress.csv"):
        assert (out / "runs/M-B/bc/original/seed0" / name).exists()
    # a restart runs nothing: every finished run is skipped, by the grid and by the run itself
    calls = []
    monkeypatch.setattr(execute, "_train", lambda *a: calls.append(a))
    assert runner.execute_run(RunSpec("M+B", "bc", "original", 0), cfg)["status"] == "skipped"
    executed = []
    real_execute = runner.execute_run
    monkeypatch.setattr(backends, "execute_run", lambda *a: executed.append(a) or real_execute(*a))
    second = run_grid(cfg, progress=False)
    assert [s["status"] for s in second] == ["skipped", "skipped"]
    assert calls == [] and executed == []
    # a third seed is new: only it runs (in-process, so it fails through the patched trainer)
    third = run_grid(tiny(out, seeds=[0, 1, 2]), progress=False)
    assert [s["status"] for s in third] == ["skipped", "skipped", "failed"] and len(calls) == 1
    assert (out / "runs/M-B/bc/original/seed2/error.txt").exists()
    assert not (out / "runs/M-B/bc/original/seed2/result.json").exists()


def _fake_result(out, task, method, data, seed, score, dtw, success=True):
    folder = out / "runs" / task.replace("+", "-") / method / data / f"seed{seed}"
    folder.mkdir(parents=True)
    final = {"score": score, "return_mean": score, "success_mean": score if success else
             float("nan"), "d_dtw_mean": dtw, "projection_rate": 1.0}
    payload = {"spec": {"task": task, "method": method, "data": data, "seed": seed},
               "final": final, "best_step": 10, "env_steps": 100, "wall_time_s": 1.0}
    (folder / "result.json").write_text(json.dumps(payload))
    (folder / "evals.csv").write_text(f"step,score\n5,0.1\n10,{score}\n")


def test_table_renders_from_stored_results(tmp_path):
    for seed, (s, dd) in enumerate([(0.5, 4.0), (0.7, 6.0)]):
        _fake_result(tmp_path, "M+B", "bc", "original", seed, s, dd)
        _fake_result(tmp_path, "M+B", "bc", "surrogate", seed, s + 0.2, dd - 2)
        _fake_result(tmp_path, "M+B", "gail", "original", seed, 0.1, 9.0)
        _fake_result(tmp_path, "H+B", "bc", "original", seed, 1000.0 + 200 * seed, 7.0,
                     success=False)
    report = write_report(tmp_path)
    md = report["markdown"]
    lines = md.splitlines()
    assert lines[0] == "| method | M+B success | M+B d_DTW | H+B return | H+B d_DTW |"
    assert "| BC (original, projected) | 0.60 ± 0.10 | 5.0 ± 1.0 | 1100 ± 100 | 7.0 ± 0.0 |" \
        in lines
    assert "| GAIL | 0.10 ± 0.00 | 9.0 ± 0.0 | - | - |" in lines
    assert "| DTWIL (BC on surrogate) | 0.80 ± 0.10 | 3.0 ± 1.0 | - | - |" in lines
    assert lines[-1].startswith("mean ± std over seeds (2 per cell)")
    table = (tmp_path / "table.csv").read_text().splitlines()
    assert table[0].startswith("method,M+B success,M+B d_DTW")
    assert len((tmp_path / "results.csv").read_text().splitlines()) == 1 + 8
    assert [p.split("/")[-1] for p in report["plots"]] == ["H-B.png", "M-B.png"]
    assert (tmp_path / "plots" / "M-B.png").stat().st_size > 1000
    wall = (tmp_path / "wall_clock.md").read_text().splitlines()
    assert wall[0].startswith("| task | method | data | score | wall clock (min)")
    assert len(wall) == 2 + 4  # one row per (task, method, data) cell
    assert wall[2].startswith("| H+B | bc | original | 1100 ± 100 |")
    md2, rows = render_table(runner.load_results(tmp_path), tasks=["M+B"])
    assert rows[0] == ["method", "M+B success", "M+B d_DTW", "seeds"]


def test_missing_surrogate_is_reported(out, tmp_path):
    cfg = tiny(out, methods=["dtwil"], surrogate_dir=str(tmp_path / "sur"))
    with pytest.raises(DatasetError, match=r"no DTWIL surrogate dataset for task M\+B.*tried"):
        run_grid(cfg, progress=False)
    with pytest.raises(DatasetError, match="no --surrogate-dir was given"):
        runner.find_surrogate("M+B")
    # a surrogate found by the directory convention
    ds = d.load("acil/maze2d-expert-v0")
    (tmp_path / "sur" / "M-B").mkdir(parents=True)
    d.save_hdf5(ds.trajectories[:2], tmp_path / "sur" / "M-B" / "surrogate.hdf5", ds.metadata)
    assert runner.find_surrogate("M+B", surrogate_dir=tmp_path / "sur").endswith(
        "M-B/surrogate.hdf5")
    statuses = run_grid(cfg, progress=False)
    assert statuses[0]["status"] == "done"
    assert (out / "runs/M-B/bc/surrogate/seed0/result.json").exists()


def test_cli(out, capsys):
    args = parse(["--tasks", "M+B", "--methods", "bc", "--data", "original", "--seeds", "1",
                  "--out", str(out), "--workers", "1", "--bc-epochs", "1", "--bc-eval-every",
                  "1", "--eval-episodes", "1", "--final-episodes", "1", "--log-formats", "csv",
                  "--expert", f"M+B={out / 'experts.hdf5'}", "--no-plots"])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "| BC (original, projected) |" in printed
    assert (out / "table.md").exists()
    args = parse(["--out", str(out), "--table-only", "--no-plots"])
    assert args.func(args) == 0
    with pytest.raises(ACILError, match="unknown method 'nosuch'"):
        args = parse(["--methods", "bc,nosuch", "--out", str(out)])
        args.func(args)
    with pytest.raises(ACILError, match="LABEL=PATH"):
        args = parse(["--surrogate", "M+B", "--out", str(out)])
        args.func(args)
    with pytest.raises(ACILError, match="no finished runs"):
        args = parse(["--out", str(out / "empty"), "--table-only"])
        args.func(args)


def test_method_settings_reach_the_learner_and_are_checked(out):
    args = parse(["--methods", "gail,bc", "--out", str(out), "--method-settings",
                  "gail:gen_algo=sac", "--method-settings",
                  'gail:gen_kwargs={"learning_starts": 10}', "--method-settings",
                  "bc:batch_size=32"])
    from acil.compare.cli import config_from_args

    config = config_from_args(args)
    assert config.method_kwargs == {"gail": {"gen_algo": "sac",
                                             "gen_kwargs": {"learning_starts": 10}},
                                    "bc": {"batch_size": 32}}
    spec = RunSpec("M+B", "gail", "original", 0)
    assert execute.learner_settings(spec, config)["gen_algo"] == "sac"  # over --generator
    assert execute.learner_settings(RunSpec("M+B", "airl", "original", 0), config) == {
        "gen_algo": "ppo"}
    for bad, match in (("gail:gen_algoo=sac", r"gail: unknown setting\(s\) \['gen_algoo'\]; "
                        "did you mean 'gen_algo'"),
                       ("nosuch:x=1", "unknown method 'nosuch'"),
                       ("dtwil:batch_size=3", "dtwil is BC on the surrogate data"),
                       ("gail=sac", "METHOD:KEY=VALUE")):
        with pytest.raises(ACILError, match=match):
            config_from_args(parse(["--out", str(out), "--method-settings", bad]))
    # a bad value fails the run (before it learns), not the grid
    cfg = tiny(out, method_kwargs={"bc": {"batch_size": 0}})
    status = runner.execute_run(RunSpec("M+B", "bc", "original", 0), cfg)
    assert status["status"] == "failed" and "batch_size must be an integer >= 1" in \
        status["error"]


def test_ray_backend_error_without_ray(out, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *a, **k):
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(ACILError, match=r"pip install 'acil\[ray\]'"):
        run_grid(tiny(out, backend="ray"), progress=False)


def test_aggregate_means_over_seeds(tmp_path):
    for seed, score in enumerate([0.2, 0.4, 0.9]):
        _fake_result(tmp_path, "M+B", "bco", "original", seed, score, 1.0 + seed)
    agg = runner.aggregate(runner.load_results(tmp_path))
    cell = agg[("bco:original", "M+B")]
    assert cell["n_seeds"] == 3
    assert cell["score_mean"] == pytest.approx(0.5)
    assert cell["score_std"] == pytest.approx(np.std([0.2, 0.4, 0.9]))
    assert cell["d_dtw_mean"] == pytest.approx(2.0)
