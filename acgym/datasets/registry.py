r"""Dataset ids known to ACIL and the datasets shipped inside the package.

Shipped datasets live under ``acgym/data/datasets/`` in Minari's directory layout
(``<root>/acil/<name>-v<N>/data/{metadata.json, main_data.hdf5}``), so this one-liner makes them
visible to ``minari.load_dataset``::

    export MINARI_DATASETS_PATH=$(python -c \
        "import acgym.datasets as d; print(d.shipped_dataset_root())")
"""

from __future__ import annotations

from pathlib import Path

#: Every ACIL dataset id, with what it holds and the command that makes it.
KNOWN_DATASETS: dict[str, str] = {
    "acil/maze2d-expert-v0": (
        "Maze2d-Medium (ACIL/Maze2d-v0): 100 demos of D4RL's waypoint expert from random starts "
        "to the goal; made by `python scripts/collect_maze_demos.py` "
        "(or `acil experts collect maze2d`)"
    ),
    "acil/hopper-expert-v0": (
        "Hopper-v5: demos of the SAC expert; made by `acil experts collect hopper`"
    ),
    "acil/hopper-robust-expert-v0": (
        "Hopper-v5: demos of the SAC expert fine-tuned with actuator-strength randomisation, "
        "whose gait survives the H+B/H+M projection (docs/experts.md); made by `acil experts "
        "collect hopper --policy acgym/data/experts/hopper_robust.zip --dataset-id "
        "acil/hopper-robust-expert-v0`"
    ),
    "acil/halfcheetah-expert-v0": (
        "HalfCheetah-v5: demos of the SAC expert; made by `acil experts collect halfcheetah`"
    ),
    "acil/wipe-expert-v0": (
        "robosuite Wipe (Panda, OSC pose): ten demos of 87-500 steps (an episode ends when the "
        "table is clean); made by `acil experts collect wipe`"
    ),
}


def shipped_dataset_root() -> Path:
    """Directory holding the datasets shipped with acgym (a Minari dataset root)."""
    return Path(__file__).resolve().parent.parent / "data" / "datasets"


def shipped_datasets() -> list[str]:
    """Ids of the datasets present under :func:`shipped_dataset_root`, sorted."""
    root = shipped_dataset_root()
    if not root.is_dir():
        return []
    found = []
    for meta in root.glob("**/data/metadata.json"):
        dataset_dir = meta.parent.parent
        if not any(part.startswith(".") for part in dataset_dir.relative_to(root).parts):
            found.append(dataset_dir.relative_to(root).as_posix())
    return sorted(found)
