"""acil.protocol: the shipped protocols load, resolve every cell's settings, and bad files
are refused with one line naming what is wrong."""

from __future__ import annotations

import json

import pytest

from acil.protocol import ProtocolError, check_held_out, load_protocol

TASKS = ["M+B", "M+O", "H+B", "H+M", "HC+B", "HC+O", "W+B", "W+L2"]
MINIMAL = """
version = "mini-v1"
tasks = ["M+B"]
methods = ["bc"]
data = ["original"]
seeds = [0]
[budget]
env_steps = 100
bc_batches = 10
[evaluation]
validation_seed = 1000
validation_episodes = 2
test_seed = 2000
test_episodes = 3
eval_every = 50
bc_eval_every = 5
"""


def _write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_table1_declares_the_whole_grid():
    p = load_protocol("table1")
    assert p.version == "table1-v1" and list(p.tasks) == TASKS
    assert set(p.methods) == {"bc", "gail", "bco", "gaifo", "opolo", "cfil_s", "cfil_sa",
                              "sail", "difo", "airl"}
    assert p.data == ("original", "surrogate") and p.seeds == (0, 1, 2)
    assert p.env_steps == 50_000 and p.bc_batches == 10_000
    for task in TASKS:
        config = p.dtwil_config(task, seed=1)
        assert config.budget == 50_000 and config.seed == 1
        assert p.preset(task).reductions, f"{task}: every reduction of the planner is listed"
    assert p.dtwil_config("H+M", 0).planner.fall_risk_weight == 10.0
    assert p.dtwil_config("M+B", 0).planner.horizon == 50
    ev = p.evaluation("M+B")
    assert (ev.validation_episodes, ev.test_episodes) == (20, 50)
    assert p.evaluation("H+B").test_episodes == 20
    assert p.evaluation("W+B").validation_episodes == 5


def test_protocol_hash_and_settings_are_stable(tmp_path):
    a = load_protocol(_write(tmp_path, MINIMAL))
    b = load_protocol(_write(tmp_path, MINIMAL, "q.toml"))
    assert a.sha256 == b.sha256 and len(a.sha256) == 64
    c = load_protocol(_write(tmp_path, MINIMAL.replace("bc_batches = 10", "bc_batches = 11"),
                             "r.toml"))
    assert c.sha256 != a.sha256


@pytest.mark.parametrize("change, message", [
    (("tasks = [\"M+B\"]", "tasks = [\"Q+Z\"]"), "unknown task"),
    (("methods = [\"bc\"]", "methods = [\"bc\", \"ppo\"]"), "unknown method"),
    (("data = [\"original\"]", "data = [\"fresh\"]"), "unknown data kind"),
    (("seeds = [0]", "seeds = []"), "'seeds' is empty"),
    (("seeds = [0]", "seeds = [0, 0]"), "distinct"),
    (("env_steps = 100", "env_steps = 0"), "'env_steps' must be >= 1"),
    (("env_steps = 100", "env_steps = \"50K\""), "'env_steps' must be int"),
    (("test_seed = 2000", "test_seed = 1001"), "overlap the test starts"),
    (("version = \"mini-v1\"\n", ""), "missing 'version'"),
    (("bc_eval_every = 5", "bc_eval_every = 5\nevery = 3"), "unknown key"),
    (("tasks = [", "tasks = [[["), "not valid TOML"),
])
def test_bad_protocols_are_refused_with_what_is_wrong(tmp_path, change, message):
    path = _write(tmp_path, MINIMAL.replace(*change))
    with pytest.raises(ProtocolError, match=message):
        load_protocol(path)


def test_surrogate_data_needs_a_dtwil_preset_with_known_settings(tmp_path):
    text = MINIMAL.replace('data = ["original"]', 'data = ["original", "surrogate"]')
    with pytest.raises(ProtocolError, match=r"no \[dtwil.maze2d\] preset"):
        load_protocol(_write(tmp_path, text))
    with pytest.raises(ProtocolError, match="unknown planner setting"):
        load_protocol(_write(tmp_path, text + '[dtwil.maze2d]\nprofile = "quick"\n'
                             'planner = { horizn = 5 }\n'))
    with pytest.raises(ProtocolError, match="unknown profile"):
        load_protocol(_write(tmp_path, text + '[dtwil.maze2d]\nprofile = "huge"\n'))
    p = load_protocol(_write(tmp_path, text + '[dtwil.maze2d]\nprofile = "quick"\n'
                             'planner = { horizon = 7 }\n'))
    assert p.dtwil_config("M+B", 3).planner.horizon == 7


def test_unknown_protocol_names_the_shipped_ones():
    with pytest.raises(ProtocolError, match="smoke, table1"):
        load_protocol("table9")


def test_held_out_starts_are_checked_against_the_demo_seeds(tmp_path):
    p = load_protocol(_write(tmp_path, MINIMAL))
    check_held_out(p, "M+B", [5, 999, 1002 + 10, None])
    with pytest.raises(ProtocolError, match="validation start 1001"):
        check_held_out(p, "M+B", [1001])
    with pytest.raises(ProtocolError, match="test start 2002"):
        check_held_out(p, "M+B", [2002])


def test_shipped_protocols_hold_out_their_starts_from_the_shipped_demos():
    import acgym.datasets as datasets
    from acil.compare import EXPERT_DATASETS

    for name in ("table1", "smoke"):
        p = load_protocol(name)
        for task in p.tasks:
            import acgym

            source = EXPERT_DATASETS[acgym.get_task(task).base_id]
            check_held_out(p, task, [t.seed for t in datasets.load(source).trajectories])


def test_cell_settings_are_plain_json_and_name_everything():
    from acil.reproduce import Cell, cell_settings

    p = load_protocol("table1")
    s = cell_settings(p, Cell("dtwil", "H+M", 2))
    assert json.loads(json.dumps(s)) == s
    assert s["dtwil"]["planner"]["population"] == 200 and s["dtwil"]["seed"] == 2
    learner = cell_settings(p, Cell("learner", "HC+B", 0, "gail", "surrogate"))["learner"]
    assert learner["validation_seed"] == 1_000_000 and learner["test_seed"] == 2_000_000
    assert learner["total_timesteps"] == 50_000 and learner["generator"] == "ppo"
    assert "out" not in learner and "surrogates" not in learner
