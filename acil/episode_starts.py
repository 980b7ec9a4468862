"""Where a diagnostic's episodes start: a protocol's held-out test starts, or a given seed.

Programs that re-run policies to look at what they did (``scripts/reference_policies.py``,
``scripts/wipe_joint_margins.py``) choose nothing from those episodes, so they may run on the
starts a protocol reports on; these helpers give them one set of options for it:

    parser = argparse.ArgumentParser()
    add_test_start_arguments(parser)
    args = parser.parse_args()
    protocol = load_protocol(args.protocol)          # ProtocolError on a bad name
    seed = first_seed(args, protocol, "W+B")          # episode k resets with seed + k
"""

from __future__ import annotations

import argparse

from acil.protocol import Protocol


def add_test_start_arguments(parser: argparse.ArgumentParser, episodes: int = 20) -> None:
    """Add ``--episodes``, ``--protocol``, ``--seed`` and ``--out`` to ``parser``."""
    parser.add_argument("--episodes", type=int, default=episodes)
    parser.add_argument("--protocol", default="table1",
                        help="protocol whose test starts are used (name or path)")
    parser.add_argument("--seed", type=int, default=None,
                        help="reset seed of the first episode (default: the protocol's "
                             "test_seed of the task)")
    parser.add_argument("--out", help="write the rows as JSON here")


def first_seed(args: argparse.Namespace, protocol: Protocol, task: str) -> int:
    """The reset seed of episode 0 on ``task``: ``--seed``, else the protocol's ``test_seed``."""
    return protocol.evaluation(task).test_seed if args.seed is None else int(args.seed)
