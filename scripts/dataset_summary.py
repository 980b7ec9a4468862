"""Size of one or more datasets, and how many epochs the table's BC makes of each.

    python scripts/dataset_summary.py acil/hopper-expert-v0 \\
        results/surrogates/hm_h30pen_beta2_posw_30k_s0.hdf5

Prints per dataset: trajectories, transitions, mean return, and the epochs that
``--bc-batches`` gradient steps of ``--batch-size`` (the table's BC: 10,000 x 256) make of it.
"""

from __future__ import annotations

import argparse

import numpy as np

import acgym.datasets as datasets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+")
    parser.add_argument("--bc-batches", type=int, default=10_000)
    parser.add_argument("--batch-size", type=int, default=256)
    args = parser.parse_args()
    print("| dataset | trajectories | transitions | mean return | BC epochs |")
    print("|---|---|---|---|---|")
    for data in args.data:
        trajs = list(datasets.load(data).trajectories)
        n = sum(len(t.acts) for t in trajs)
        ret = float(np.mean([np.sum(t.rews) for t in trajs]))
        epochs = args.bc_batches * args.batch_size / n
        print(f"| {data} | {len(trajs)} | {n} | {ret:.1f} | {epochs:.0f} |")


if __name__ == "__main__":
    main()
