"""acil.pooling: pooling BC scores per dataset and setting from result JSONs."""

import json

import numpy as np
import pytest

from acgym.errors import DatasetError


@pytest.fixture(scope="module")
def pool_scores():
    from acil import pooling

    return pooling


def _write(path, content):
    path.write_text(json.dumps(content))
    return path


def _results(run, seed, projected, dtwil):
    return {"expert_score": 1.0, "runs": [{"run": run, "seed": seed,
                                           "projected_bc_score": projected,
                                           "dtwil_bc_score": dtwil}]}


def test_pool_counts_each_policy_once_and_names_runs_alike(pool_scores, tmp_path):
    a = _write(tmp_path / "a.json", _results("runs/x", 0, 10.0, 20.0))
    b = _write(tmp_path / "b.json", [
        {"data": "runs/x/surrogate.hdf5", "bc_seed": 1, "score": 30.0},
        {"data": "acil/hopper-expert-v0", "bc_seed": 0, "score": 10.0},  # same as in a.json
        {"data": "acil/hopper-expert-v0", "bc_seed": 1, "score": 14.0}])
    pooled = pool_scores.pool([a, b])
    assert pooled["DTWIL+BC"] == [("runs/x", 0, 20.0), ("runs/x", 1, 30.0)]
    assert pooled["projected BC"] == [("expert", 0, 10.0), ("expert", 1, 14.0)]
    with pytest.raises(DatasetError, match="no d_dtw"):  # these rows carry none
        pool_scores.pool([a, b], metric="d_dtw")


def test_pool_refuses_conflicting_scores_and_unknown_files(pool_scores, tmp_path):
    a = _write(tmp_path / "a.json", _results("runs/x", 0, 10.0, 20.0))
    b = _write(tmp_path / "b.json", [{"data": "runs/x", "bc_seed": 0, "score": 21.0}])
    with pytest.raises(DatasetError, match="another file has"):
        pool_scores.pool([a, b])
    with pytest.raises(DatasetError, match="neither"):
        pool_scores.pool([_write(tmp_path / "c.json", {"rows": []})])
    (tmp_path / "d.json").write_text("{not json")
    with pytest.raises(DatasetError, match="not a readable"):
        pool_scores.pool([tmp_path / "d.json"])


def test_pool_refuses_mixed_bc_settings(pool_scores, tmp_path):
    default = _write(tmp_path / "d.json", _results("runs/x", 0, 10.0, 20.0))
    noisy = _write(tmp_path / "n.json", [
        {"data": "runs/y/surrogate.hdf5", "bc_seed": 1, "score": 30.0,
         "bc": {"obs_noise": 0.1}},
        {"data": "acil/hopper-expert-v0", "bc_seed": 1, "score": 5.0, "bc": {"obs_noise": 0.1}}])
    ensemble = _write(tmp_path / "e.json", [
        {"data": "runs/y/surrogate.hdf5", "bc_seed": 2, "score": 3.0, "bc_ensemble": 5}])
    with pytest.raises(DatasetError, match="BC setting 'obs_noise=0.1' but .*d.json has "
                                           "'default'"):
        pool_scores.pool([default, noisy])
    with pytest.raises(DatasetError, match="'ensemble=5'"):
        pool_scores.pool([noisy, ensemble])
    pooled = pool_scores.pool([noisy])
    assert pooled["projected BC"] == [("expert", 1, 5.0)]
    explicit_default = _write(tmp_path / "x.json", [
        {"data": "acil/hopper-expert-v0", "bc_seed": 0, "score": 10.0, "bc_ensemble": 1}])
    assert pool_scores.pool([default, explicit_default])["projected BC"] == [("expert", 0, 10.0)]


def test_bootstrap_interval_brackets_the_difference(pool_scores):
    rng = np.random.default_rng(1)
    dtwil = [(f"run{r}", s, float(v)) for r in range(3) for s, v in
             enumerate(rng.normal(5.0, 1.0, size=3))]
    projected = list(rng.normal(0.0, 1.0, size=6))
    point, low, high = pool_scores.bootstrap_difference(dtwil, projected, n=2000)
    assert low < point < high
    assert point == pytest.approx(np.mean([v for *_, v in dtwil]) - np.mean(projected))
    assert low > 0  # a 5-sigma gap is outside the noise
    same = pool_scores.bootstrap_difference([("r", 0, 1.0), ("r", 1, 1.0)], [1.0, 1.0], n=100)
    assert same == (0.0, 0.0, 0.0)


def test_projected_from_takes_only_the_projected_column(pool_scores, tmp_path):
    short = _write(tmp_path / "short.json", _results("runs/x", 0, 10.0, 5.0))
    longer = _write(tmp_path / "long.json", [{"data": "runs/x_30k", "bc_seed": 0, "score": 9.0}])
    pooled = pool_scores.pool([longer], projected_only=[short])
    assert pooled == {"DTWIL+BC": [("runs/x_30k", 0, 9.0)], "projected BC": [("expert", 0, 10.0)]}


def test_dtwil_bc_seeds_filters_only_the_dtwil_column(pool_scores, tmp_path):
    a = _write(tmp_path / "a.json", _results("runs/x", 3, 10.0, 20.0))
    b = _write(tmp_path / "b.json", [
        {"data": "runs/x/surrogate.hdf5", "bc_seed": 0, "score": 30.0},
        {"data": "acil/hopper-expert-v0", "bc_seed": 0, "score": 12.0}])
    pooled = pool_scores.pool([a, b], dtwil_bc_seeds=[0, 1, 2])
    assert pooled["DTWIL+BC"] == [("runs/x", 0, 30.0)]
    assert pooled["projected BC"] == [("expert", 0, 12.0), ("expert", 3, 10.0)]


def test_projected_setting_from_compares_across_settings(pool_scores, tmp_path, monkeypatch,
                                                         capsys):
    noisy = _write(tmp_path / "n.json", [
        {"data": "runs/y/surrogate.hdf5", "bc_seed": 0, "score": 30.0, "bc": {"obs_noise": 0.1}},
        {"data": "runs/y/surrogate.hdf5", "bc_seed": 1, "score": 34.0, "bc": {"obs_noise": 0.1}}])
    default = _write(tmp_path / "d.json", [
        {"data": "acil/hopper-expert-v0", "bc_seed": 0, "score": 10.0},
        {"data": "acil/hopper-expert-v0", "bc_seed": 1, "score": 14.0},
        {"data": "runs/z/surrogate.hdf5", "bc_seed": 0, "score": 99.0}])  # not taken
    monkeypatch.setattr("sys.argv", ["pool_scores.py", str(noisy),
                                     "--projected-setting-from", str(default)])
    pool_scores.main()
    out = capsys.readouterr().out
    assert "BC setting 'default'; DTWIL+BC's: 'obs_noise=0.1'" in out
    assert "DTWIL+BC: 32 ± 2 over 2 policies" in out
    assert "projected BC: 12 ± 2 over 2 policies" in out
    assert "DTWIL+BC - projected BC: 20," in out
    monkeypatch.setattr("sys.argv", ["pool_scores.py", str(noisy),
                                     "--projected-setting-from", str(noisy)])
    with pytest.raises(DatasetError, match="no projected-BC score"):
        pool_scores.main()


def test_top_rollout_rows_are_a_setting_of_their_own(pool_scores, tmp_path):
    top = _write(tmp_path / "t.json", [
        {"run": "runs/x", "k": 2, "transitions": 10, "bc_seed": 0, "score": 5.0, "d_dtw": 1.0},
        {"run": "runs/x", "k": 2, "transitions": 10, "bc_seed": 1, "score": 7.0, "d_dtw": 1.0}])
    assert pool_scores.pool([top]) == {"DTWIL+BC": [("runs/x", 0, 5.0), ("runs/x", 1, 7.0)]}
    both = _write(tmp_path / "b.json", [
        {"run": "runs/x", "k": 3, "transitions": 10, "bc_seed": 0, "score": 6.0}])
    with pytest.raises(DatasetError, match="'top 3 rollouts per demo' but .*t.json has "
                                           "'top 2 rollouts per demo'"):
        pool_scores.pool([top, both])
    assert pool_scores.pool([top, both], top_k=3) == {"DTWIL+BC": [("runs/x", 0, 6.0)]}
    default = _write(tmp_path / "d.json", [{"data": "acil/hopper-expert-v0", "bc_seed": 0,
                                            "score": 1.0}])
    with pytest.raises(DatasetError, match="BC setting"):
        pool_scores.pool([top, default])
