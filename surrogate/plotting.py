"""Pictures people would rather look at: paths in the maze (as the paper's Figure 1)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from acgym.io_utils import atomic_path


def plot_maze_paths(paths: Mapping[str, list[np.ndarray]], out_path, title: str = "") -> Path:
    """Draw Maze2d-Medium's walls and each labelled group of ``(T, >=2)`` observation
    sequences (x, y in the first two entries); the goal is taken from entries 4, 5.

    Args:
        paths: label -> list of observation arrays, e.g. ``{"expert": [...], "DTWIL": [...]}``.
        out_path: PNG file to write (atomically).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from acgym.envs.maze import MEDIUM_MAZE

    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    for x0, y0, x1, y1 in MEDIUM_MAZE.wall_rectangles():
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.25"))
    colours = ["tab:green", "tab:red", "tab:blue", "tab:orange", "tab:purple"]
    goal = None
    for (label, group), colour in zip(paths.items(), colours):
        for k, obs in enumerate(group):
            obs = np.asarray(obs)
            ax.plot(obs[:, 0], obs[:, 1], color=colour, lw=1.8, alpha=0.85,
                    label=label if k == 0 else None)
            ax.plot(obs[0, 0], obs[0, 1], "o", color=colour, ms=5)
            if obs.shape[1] >= 6:
                goal = obs[0, 4:6]
    if goal is not None:
        ax.plot(goal[0], goal[1], "*", color="gold", ms=16, mec="k", label="goal")
    walls = MEDIUM_MAZE.wall_rectangles()
    x_min, y_min = walls[:, :2].min(0)
    x_max, y_max = walls[:, 2:].max(0)
    ax.set_xlim(x_min, x_max)
    ax.set_ylim(y_min, y_max)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    if title:
        ax.set_title(title)
    out_path = Path(out_path)
    with atomic_path(out_path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out_path
