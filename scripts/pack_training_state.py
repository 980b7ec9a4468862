"""Copy an expert-training checkpoint into a small folder that can be committed.

    python scripts/pack_training_state.py checkpoints/hopper experts_training/hopper --keep 50000

Copies ``model.zip``, ``best.zip``, ``state.json``, ``evaluations.csv`` and ``progress.csv``
and writes ``replay.npz`` with only the newest ``--keep`` transitions in float32 (the replay
data SB3 keeps in float64 for MuJoCo observations). ``acil experts train ENV --out DST``
resumes from the packed folder.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from acgym.io_utils import atomic_path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("src")
    parser.add_argument("dst")
    parser.add_argument("--keep", type=int, default=50_000)
    args = parser.parse_args()
    src, dst = Path(args.src), Path(args.dst)
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("model.zip", "best.zip", "state.json", "evaluations.csv", "progress.csv"):
        if (src / name).exists():
            shutil.copy2(src / name, dst / name)
    with np.load(src / "replay.npz") as data:
        arrays = {k: data[k][-args.keep:] for k in data.files}
    arrays = {k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in arrays.items()}
    with atomic_path(dst / "replay.npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    print(f"packed {src} -> {dst} ({len(arrays['actions'])} replay transitions)")


if __name__ == "__main__":
    main()
