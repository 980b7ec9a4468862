"""What the BC result scripts record with each row (acil.dtwil_results)."""

import argparse

import pytest

from acil.dtwil_results import (
    DEFAULT_BC_BATCHES,
    RESULT_PACKAGES,
    add_bc_arguments,
    bc_settings,
    settings_record,
    surrogate_score,
)


def _parsed(*argv):
    parser = argparse.ArgumentParser()
    add_bc_arguments(parser)
    return parser.parse_args(list(argv))


def test_default_row_records_only_the_packages():
    args = _parsed()
    record = settings_record(bc_settings(args), args.bc_batches)
    assert set(record) == {"packages"}
    assert set(record["packages"]) == set(RESULT_PACKAGES)


def test_non_default_settings_are_recorded():
    args = _parsed("--bc", "obs_noise=0.1", "--bc-ensemble", "3", "--bc-batches", "30000")
    record = settings_record(bc_settings(args), args.bc_batches)
    assert record["bc"] == {"obs_noise": 0.1}
    assert record["bc_ensemble"] == 3
    assert record["bc_batches"] == 30000
    assert args.bc_batches != DEFAULT_BC_BATCHES


def test_surrogate_score_success_rate_and_return():
    assert surrogate_score([0.0, 1.0, 1.0, 0.0], success_rate=True) == pytest.approx(0.5)
    assert surrogate_score([10.0, 20.0], success_rate=False) == pytest.approx(15.0)
