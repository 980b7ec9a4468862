"""Collect the Maze2d-Medium expert demonstrations and print their statistics.

Writes ``acil/maze2d-expert-v0`` (Minari layout) into the package's shipped dataset root by
default, then prints the success rate, episode lengths, total pairs and the fraction of expert
actions that violate the M+B (``|a_i| <= 0.1``) and M+O (``|vx a1| + |vy a2| <= 0.5``)
constraints, each checked on the observation the action was chosen on.

Usage:
    python scripts/collect_maze_demos.py --n 100 --seed 0 --overwrite
    python scripts/collect_maze_demos.py --n 100 --seed 1000 --out /tmp/maze.hdf5 --all-episodes
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from acgym.datasets import Dataset, shipped_dataset_root
from acgym.envs.maze import Maze2dEnv
from acgym.experts.maze_expert import (
    MAZE2D_DATASET_ID,
    MazeExpert,
    collect_maze_demos,
    command_line,
    run_expert_episode,
)

#: M+B bound and M+O bound of the paper's Maze tasks.
MB_BOUND = 0.1
MO_BOUND = 0.5


@dataclass
class Args:
    """Command-line arguments."""

    n: int = 100
    """Number of demonstrations."""
    seed: int = 0
    """Master seed (episode seeds are drawn from it)."""
    out: str | None = None
    """Minari root or .hdf5 file; default: the shipped dataset root."""
    overwrite: bool = False
    """Replace an existing dataset."""
    all_episodes: bool = False
    """Measure only: run n episodes, keep failures, write nothing (success rate and lengths)."""


def violation_fractions(obs: np.ndarray, acts: np.ndarray) -> dict[str, float]:
    """Fraction of actions outside M+B and M+O.

    Args:
        obs: ``(N, 6)`` observations the actions were chosen on.
        acts: ``(N, 2)`` actions.
    """
    mb = np.any(np.abs(acts) > MB_BOUND, axis=1)
    mo = np.abs(obs[:, 2] * acts[:, 0]) + np.abs(obs[:, 3] * acts[:, 1]) > MO_BOUND
    return {"M+B": float(mb.mean()), "M+O": float(mo.mean())}


def summarise(trajs, successes) -> None:
    lengths = np.array([len(t) for t in trajs])
    obs = np.concatenate([t.obs[:-1] for t in trajs])
    acts = np.concatenate([t.acts for t in trajs]).astype(np.float64)
    viol = violation_fractions(obs, acts)
    print(f"episodes            {len(trajs)}")
    print(f"success rate        {np.mean(successes):.3f}")
    print(
        f"episode length      mean {lengths.mean():.1f}, median {np.median(lengths):.0f}, "
        f"min {lengths.min()}, max {lengths.max()}"
    )
    print(f"total pairs         {lengths.sum()}")
    print(f"violating M+B       {viol['M+B']:.4f}")
    print(f"violating M+O       {viol['M+O']:.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=Args.n)
    parser.add_argument("--seed", type=int, default=Args.seed)
    parser.add_argument("--out", default=None)
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument("--all-episodes", action="store_true")
    args = Args(**vars(parser.parse_args()))

    start = time.perf_counter()
    if args.all_episodes:
        env, expert = Maze2dEnv(), MazeExpert()
        rng = np.random.default_rng(args.seed)
        results = [
            run_expert_episode(env, expert, seed=int(rng.integers(2**31 - 1)))
            for _ in range(args.n)
        ]
        summarise([r[0] for r in results], [r[1] for r in results])
    else:
        out = args.out if args.out is not None else shipped_dataset_root()
        ds: Dataset = collect_maze_demos(
            args.n, args.seed, out, overwrite=args.overwrite, command=command_line()
        )
        dropped = ds.metadata.extra["failed_episodes_dropped"]
        summarise(ds.trajectories, [True] * len(ds))
        print(f"failed (dropped)    {dropped}")
        print(f"written             {ds.path} ({ds.dataset_id or 'plain HDF5'})")
        if args.out is None:
            print(f"load with           acgym.datasets.load({MAZE2D_DATASET_ID!r})")
    print(f"seconds             {time.perf_counter() - start:.1f}")


if __name__ == "__main__":
    main()
