"""acil.episode_starts: the options and the first reset seed of diagnostics' episodes."""

import argparse

import pytest

from acil.episode_starts import add_test_start_arguments, first_seed
from acil.protocol import load_protocol


def _parse(argv):
    parser = argparse.ArgumentParser()
    add_test_start_arguments(parser, episodes=7)
    return parser.parse_args(argv)


def test_defaults_are_the_protocols_test_starts():
    args = _parse([])
    protocol = load_protocol(args.protocol)
    assert args.episodes == 7 and args.out is None and args.protocol == "table1"
    for task in ("M+B", "W+L2"):
        assert first_seed(args, protocol, task) == protocol.evaluation(task).test_seed


def test_a_given_seed_wins():
    args = _parse(["--seed", "123", "--episodes", "3", "--out", "rows.json"])
    assert first_seed(args, load_protocol("table1"), "H+B") == 123
    assert (args.episodes, args.out) == (3, "rows.json")


def test_a_bad_seed_is_refused_by_the_parser():
    with pytest.raises(SystemExit):
        _parse(["--seed", "x"])
