"""A run of the grid interrupted after its first checkpoint resumes from it: the resumed run's
``result.json`` (test score, best checkpoint, learning curve) is the one of a run that was never
interrupted and never checkpointed, for BC, GAIL (PPO) and OPOLO (off-policy); the checkpoint
files go once the result is written; a checkpoint of other settings is refused."""

from __future__ import annotations

import json

import pytest
import torch

import acgym.datasets as d
from acgym.errors import ACILError
from acil.compare import CompareConfig, RunSpec, execute
from acil.compare.execute import (
    BEST_COPY,
    CALLBACK_STATE,
    LEARNER_STATE,
    ResumeError,
    execute_run,
)
from baselines.learner import Learner

torch.set_num_threads(1)

SMALL_PPO = {"n_steps": 64, "batch_size": 32, "n_epochs": 1}
#: method -> (CompareConfig settings, learner settings): three evaluations, a checkpoint at each.
CASES = {
    "bc": ({"bc_batches": 60, "bc_eval_every": 20},
           {"batch_size": 32, "policy_kwargs": {"net_arch": [16, 16]}}),
    "gail": ({"total_timesteps": 192, "eval_every": 64},
             {"gen_kwargs": SMALL_PPO, "policy_kwargs": {"net_arch": [16, 16]},
              "disc_hidden": (16, 16), "demo_batch_size": 32}),
    "opolo": ({"total_timesteps": 240, "eval_every": 80},
              {"gen_kwargs": {"learning_starts": 60, "batch_size": 16},
               "policy_kwargs": {"net_arch": [16, 16]}, "disc_hidden": (16, 16),
               "idm_hidden": (16, 16), "idm_warmup_steps": 10, "disc_update_every": 50,
               "disc_update_steps": 2, "idm_update_every": 50, "idm_update_steps": 5}),
}
#: What an interrupted run must reproduce exactly.
SAME = ("env_steps", "best_step", "best_eval", "final", "final_per_episode", "final_seed",
        "n_train_transitions", "optimizer_steps", "extra")


class Killed(BaseException):
    """The process stopping (not an error the run could catch and record)."""


@pytest.fixture(scope="module")
def experts(tmp_path_factory):
    ds = d.load("acil/maze2d-expert-v0")
    path = tmp_path_factory.mktemp("data") / "experts.hdf5"
    d.save_hdf5(ds.trajectories[:3], path, ds.metadata)
    return path


def config(out, experts, method, **kwargs):
    budget, settings = CASES[method]
    return CompareConfig(tasks=["M+B"], methods=[method], data=["original"], seeds=[0],
                         out=str(out), eval_episodes=1, final_episodes=2, log_formats=["csv"],
                         experts={"M+B": str(experts)}, method_kwargs={method: settings},
                         **{**budget, **kwargs})


def kill_at_second_checkpoint(monkeypatch):
    """Stop the process while the second checkpoint's learner is written: after the second
    evaluation (its row in evals.csv, maybe a new best_model.zip), before the commit."""
    real_save, calls = Learner.save, []

    def save(self, path):
        calls.append(path)
        if len(calls) == 2:
            with open(path, "wb") as f:
                f.write(b"half a file")
            raise Killed()
        real_save(self, path)

    monkeypatch.setattr(Learner, "save", save)


def read(run):
    return json.loads((run / "result.json").read_text())


@pytest.mark.parametrize("method", list(CASES))
def test_an_interrupted_run_resumes_to_the_uninterrupted_result(method, experts, tmp_path,
                                                                monkeypatch):
    spec = RunSpec("M+B", method, "original", 0)
    extra = {"extra": {"protocol": "test"}}
    # reference: never interrupted, never checkpointed (one learn call)
    straight = config(tmp_path / "straight", experts, method, checkpoint_every=0)
    assert execute_run(spec, straight, extra=extra)["status"] == "done"
    ref = tmp_path / "straight" / spec.folder
    assert not (ref / LEARNER_STATE).exists() and not (ref / CALLBACK_STATE).exists()

    cfg = config(tmp_path / "resumed", experts, method)
    run = tmp_path / "resumed" / spec.folder
    with monkeypatch.context() as patch:
        kill_at_second_checkpoint(patch)
        with pytest.raises(Killed):
            execute_run(spec, cfg, extra=extra)
    assert not (run / "result.json").exists()
    state = json.loads((run / CALLBACK_STATE).read_text())
    assert len(state["callback"]["history"]) == state["evals_rows"] >= 1
    assert (run / LEARNER_STATE).exists() and (run / BEST_COPY).exists()
    rows = len((run / "evals.csv").read_text().splitlines()) - 1
    assert rows > state["evals_rows"]  # an evaluation past the checkpoint, to be cut
    assert state["elapsed_s"] > 0

    calls = []
    real_train = execute._train
    monkeypatch.setattr(execute, "_train", lambda *a: calls.append(a[5]) or real_train(*a))
    assert execute_run(spec, cfg, extra=extra)["status"] == "done"
    assert calls[0]["num_timesteps"] == state["num_timesteps"] > 0  # resumed, not restarted
    got, want = read(run), read(ref)
    for key in SAME:
        assert got[key] == want[key], key
    assert got["config"] == {**want["config"], "out": str(tmp_path / "resumed"),
                             "checkpoint_every": None}
    assert set(got) == set(want)
    assert (run / "evals.csv").read_text() == (ref / "evals.csv").read_text()
    assert got["wall_time_s"] >= state["elapsed_s"]
    assert 0 < state["optimizer_steps"] < got["optimizer_steps"]
    if method == "bc":  # one Adam step per batch
        assert got["optimizer_steps"] == CASES["bc"][0]["bc_batches"]
    spent = got["eval_time_s"]
    assert spent["validation"] >= state["callback"]["eval_seconds"] > 0 and spent["test"] > 0
    assert spent["validation"] + spent["test"] < got["wall_time_s"]
    left = {p.name for p in run.iterdir()}
    assert not left & {LEARNER_STATE, CALLBACK_STATE, BEST_COPY}
    assert not [name for name in left if name.startswith(".")], left
    for name in ("best_model.zip", "final_model.zip", "progress.csv"):
        assert name in left


def test_a_checkpoint_of_other_settings_is_refused(experts, tmp_path, monkeypatch):
    spec = RunSpec("M+B", "bc", "original", 0)
    with monkeypatch.context() as patch:
        kill_at_second_checkpoint(patch)
        with pytest.raises(Killed):
            execute_run(spec, config(tmp_path, experts, "bc"))
    other = config(tmp_path, experts, "bc", bc_batches=80)
    status = execute_run(spec, other)
    assert status["status"] == "failed"
    assert isinstance(status["error"], str) and status["error"].startswith("ResumeError")
    assert "config.bc_batches: stored 60, now 80" in status["error"]
    assert "\n" not in status["error"]
    with pytest.raises(ResumeError, match="other settings"):
        execute._read_checkpoint(tmp_path / spec.folder, {"spec": {}, "config": {}})
    with pytest.raises(ACILError, match="checkpoint_every must be None or an integer >= 0"):
        config(tmp_path, experts, "bc", checkpoint_every=-1)
    # a checkpoint that was never committed is dropped: the run starts over
    (tmp_path / spec.folder / CALLBACK_STATE).unlink()
    assert execute_run(spec, other)["status"] == "done"
    assert read(tmp_path / spec.folder)["best_step"] is not None
    assert not (tmp_path / spec.folder / LEARNER_STATE).exists()


def test_shipped_data_is_named_the_same_in_every_checkout(tmp_path):
    shipped = d.shipped_dataset_root() / "acil" / "maze2d-expert-v0" / "data"
    assert execute.data_source_name(str(shipped)) == "acgym:acil/maze2d-expert-v0/data"
    own = tmp_path / "demos.hdf5"
    own.write_bytes(b"")
    assert execute.data_source_name(str(own)) == str(own.resolve())
    assert execute.data_source_name("D4RL/pen/expert-v2") == "D4RL/pen/expert-v2"


def test_a_checkpoint_written_by_another_checkout_of_the_code_resumes(tmp_path):
    """A checkpoint names shipped data by the path of the checkout that wrote it; the same
    data in another checkout (a worktree, an installed copy) is the same setting."""
    settings = {"spec": {"task": "M+B"}, "config": {},
                "train_data": "/elsewhere/acgym/data/datasets/acil/maze2d-expert-v0/data",
                "n_train_transitions": 10}
    run = tmp_path / "run"
    run.mkdir()
    (run / LEARNER_STATE).write_bytes(b"learner")
    (run / CALLBACK_STATE).write_text(json.dumps(
        {"format": execute.CHECKPOINT_FORMAT, "settings": settings, "num_timesteps": 5}))
    here = {**settings, "train_data": "acgym:acil/maze2d-expert-v0/data"}
    assert execute._read_checkpoint(run, here)["num_timesteps"] == 5
    other = {**settings, "train_data": "acgym:acil/hopper-expert-v0/data"}
    with pytest.raises(ResumeError, match="train_data: stored"):
        execute._read_checkpoint(run, other)


def test_a_callback_state_without_evaluation_time_resumes_with_it_unknown():
    from baselines.callbacks import EvalCallback

    callback = EvalCallback(n_eval_episodes=1)
    callback.load_state_dict({"best": None, "best_step": None, "history": [], "last_eval": 5})
    assert callback.eval_seconds is None
    callback.load_state_dict({**callback.state_dict(), "eval_seconds": 2.5})
    assert callback.eval_seconds == 2.5


def test_a_checkpoint_that_did_not_count_optimizer_steps_resumes_with_none(experts, tmp_path,
                                                                          monkeypatch):
    spec = RunSpec("M+B", "bc", "original", 0)
    cfg = config(tmp_path, experts, "bc")
    run = tmp_path / spec.folder
    with monkeypatch.context() as patch:
        kill_at_second_checkpoint(patch)
        with pytest.raises(Killed):
            execute_run(spec, cfg)
    state = json.loads((run / CALLBACK_STATE).read_text())
    del state["optimizer_steps"]  # as a checkpoint written before the count existed
    (run / CALLBACK_STATE).write_text(json.dumps(state))
    assert execute_run(spec, cfg)["status"] == "done"
    assert read(run)["optimizer_steps"] is None
