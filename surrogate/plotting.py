"""Pictures people would rather look at: paths in the maze (as the paper's Figure 1), a DTW
warping path of a surrogate against its demo, and learning curves of learner runs."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from acgym.errors import ACILError
from acgym.io_utils import atomic_path

#: Columns of a learner run's ``evals.csv`` that :func:`plot_learning_curves` can draw.
EVAL_COLUMNS = ("score", "return_mean", "success_mean", "d_dtw_mean", "length_mean",
                "projection_rate")


class PlotError(ACILError, ValueError):
    """Bad input to a plotting function (missing file or column, mismatched shapes)."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out_path) -> Path:
    out_path = Path(out_path)
    with atomic_path(out_path, suffix=out_path.suffix or ".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    _pyplot().close(fig)
    return out_path


def draw_maze(ax) -> None:
    """Maze2d-Medium's walls on ``ax``, with the axis limits and equal aspect of the maze."""
    from matplotlib.patches import Rectangle

    from acgym.envs.maze import MEDIUM_MAZE

    walls = MEDIUM_MAZE.wall_rectangles()
    for x0, y0, x1, y1 in walls:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.25"))
    ax.set_xlim(walls[:, 0].min(), walls[:, 2].max())
    ax.set_ylim(walls[:, 1].min(), walls[:, 3].max())
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_maze_paths(paths: Mapping[str, list[np.ndarray]], out_path, title: str = "") -> Path:
    """Draw Maze2d-Medium's walls and each labelled group of ``(T, >=2)`` observation
    sequences (x, y in the first two entries); the goal is taken from entries 4, 5.

    Args:
        paths: label -> list of observation arrays, e.g. ``{"expert": [...], "DTWIL": [...]}``.
        out_path: PNG file to write (atomically).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    draw_maze(ax)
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
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    if title:
        ax.set_title(title)
    return _save(fig, out_path)


def plot_warping_path(
    surrogate_states: Any,
    demo_states: Any,
    path: Any = None,
    *,
    dims: tuple[int, int] = (0, 1),
    normalizer: Any = None,
    maze: bool = False,
    labels: tuple[str, str] = ("surrogate", "demo"),
    title: str = "",
    axes: Sequence[Any] | None = None,
    out: str | Path | None = None,
) -> Any:
    """The DTW alignment of a surrogate against its demo: the ground-cost matrix with the
    warping path (left) and the two trajectories on two state entries, matched pairs joined
    (right).

    Args:
        surrogate_states: ``(n, d)`` the surrogate's states.
        demo_states: ``(m, d)`` the demo's states.
        path: ``(L, 2)`` matched index pairs ``(i, j)`` (default: the optimal path of
            :func:`acgym.dtw.dtw_path` on the normalised states).
        dims: the two state entries of the right panel (Maze2d: ``(0, 1)``, x and y).
        normalizer: a :class:`acgym.dtw.MinMaxNormalizer` (or any ``(k, d) -> (k, d)``
            callable) applied before the costs; default: min-max over the demo's states.
        maze: draw Maze2d-Medium's walls behind the trajectories (and the goal, entries 4
            and 5).
        labels: names of the two trajectories.
        title: figure title (default: the DTW cost).
        axes: two matplotlib axes to draw in (default: a new figure).
        out: image file to write (atomically); the figure is then closed.

    Returns:
        ``out`` as a Path when given, else the matplotlib Figure.

    Raises:
        PlotError: sequences that are not 2-D with the same entries, a bad ``path`` or ``dims``.
    """
    from acgym.dtw import MinMaxNormalizer, dtw_path

    a = np.asarray(surrogate_states, dtype=np.float64)
    b = np.asarray(demo_states, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or not len(a) or not len(b):
        raise PlotError(f"surrogate_states (n, d) and demo_states (m, d) must share d, got "
                        f"{a.shape} and {b.shape}")
    if len(dims) != 2 or not all(-a.shape[1] <= k < a.shape[1] for k in dims):
        raise PlotError(f"dims must be two state entries of {a.shape[1]}, got {dims!r}")
    norm = normalizer if normalizer is not None else MinMaxNormalizer.fit(b)
    za, zb = np.asarray(norm(a)), np.asarray(norm(b))
    cost_matrix = np.linalg.norm(za[:, None, :] - zb[None, :, :], axis=-1)  # (n, m)
    if path is None:
        cost, path = dtw_path(za, zb)
    else:
        path = np.asarray(path, dtype=np.int64)
        if path.ndim != 2 or path.shape[1] != 2 or not (
                (0 <= path[:, 0]).all() and (path[:, 0] < len(a)).all()
                and (0 <= path[:, 1]).all() and (path[:, 1] < len(b)).all()):
            raise PlotError(f"path must be (L, 2) index pairs into ({len(a)}, {len(b)}), got "
                            f"shape {path.shape}")
        cost = float(cost_matrix[path[:, 0], path[:, 1]].sum())
    plt = _pyplot()
    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    else:
        fig = axes[0].figure
    ax_cost, ax_states = axes
    image = ax_cost.imshow(cost_matrix, origin="lower", aspect="auto", cmap="viridis")
    ax_cost.plot(path[:, 1], path[:, 0], color="w", lw=1.6)
    ax_cost.set_xlabel(f"{labels[1]} step j")
    ax_cost.set_ylabel(f"{labels[0]} step i")
    ax_cost.set_title("ground cost ||z_i - z_j|| and warping path", fontsize=9)
    fig.colorbar(image, ax=ax_cost, fraction=0.046, pad=0.04)
    if maze:
        draw_maze(ax_states)
    u, v = dims
    for i, j in path[:: max(1, len(path) // 40)]:
        ax_states.plot([a[i, u], b[j, u]], [a[i, v], b[j, v]], color="0.6", lw=0.7)
    ax_states.plot(b[:, u], b[:, v], color="tab:green", lw=1.8, label=labels[1])
    ax_states.plot(a[:, u], a[:, v], color="tab:blue", lw=1.8, label=labels[0])
    ax_states.plot(b[0, u], b[0, v], "o", color="k", ms=5, label="start")
    if maze and b.shape[1] >= 6:  # Maze2d: [x, y, vx, vy, goal_x, goal_y]
        ax_states.plot(b[0, 4], b[0, 5], "*", color="gold", ms=14, mec="k", label="goal")
    ax_states.legend(loc="best", fontsize=8, framealpha=0.9)
    if not maze:
        ax_states.set_xlabel(f"state entry {u}")
        ax_states.set_ylabel(f"state entry {v}")
    ax_states.set_title("matched pairs (every few steps)", fontsize=9)
    fig.suptitle(title or f"DTW {cost:.2f} ({len(a)} against {len(b)} steps, "
                 f"{len(path)} matches)", fontsize=10)
    return fig if out is None else _save(fig, out)


def read_evals(cell: str | Path) -> dict[str, np.ndarray]:
    """A learner run's evaluations: column -> ``(K,)`` float array (``step`` included).

    Args:
        cell: the run folder holding ``evals.csv``, or the file itself.

    Raises:
        PlotError: no such file, or no ``step`` column.
    """
    path = Path(cell)
    path = path / "evals.csv" if path.is_dir() else path
    if not path.is_file():
        raise PlotError(f"{path}: no such file; give a run folder with evals.csv or the file")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "step" not in rows[0]:
        raise PlotError(f"{path}: no evaluations with a 'step' column")
    return {key: np.array([float(r[key]) if r[key] not in ("", None) else np.nan for r in rows])
            for key in rows[0]}


def plot_learning_curves(
    cells: Mapping[str, str | Path | Sequence[str | Path]],
    y: str = "score",
    *,
    title: str = "",
    xlabel: str = "env steps (BC: gradient steps)",
    ax: Any = None,
    out: str | Path | None = None,
) -> Any:
    """Learning curves of learner runs: ``y`` against the ``step`` column, one line per label.

    A label given several runs (seeds) is drawn as their mean with a band of +-1 standard
    deviation over the runs (on the steps they all reached); a label given one run of
    ``return_mean`` gets its band of +-1 standard deviation over the evaluation episodes.

    Args:
        cells: label -> a run folder (or its ``evals.csv``), or a list of them.
        y: the column to draw (:data:`EVAL_COLUMNS`).
        title: the axes' title.
        xlabel: the x axis' name (the ``step`` column counts a learner's timesteps).
        ax: a matplotlib axes to draw in (default: a new figure).
        out: image file to write (atomically); the figure is then closed.

    Returns:
        ``out`` as a Path when given, else the matplotlib Figure.

    Raises:
        PlotError: no cells, an unknown column, a missing file.
    """
    if not cells:
        raise PlotError("cells is empty; give label -> run folder(s)")
    if y not in EVAL_COLUMNS:
        raise PlotError(f"y={y!r} is not an evals.csv column; choose from {EVAL_COLUMNS}")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4)) if ax is None else (ax.figure, ax)
    for label, runs in cells.items():
        runs = [runs] if isinstance(runs, (str, Path)) else list(runs)
        evals = [read_evals(run) for run in runs]
        n = min(len(e["step"]) for e in evals)
        steps = evals[0]["step"][:n]
        values = np.stack([e[y][:n] for e in evals])  # (runs, n)
        mean = values.mean(axis=0)
        if len(evals) > 1:
            spread = values.std(axis=0)
        elif y == "return_mean" and "return_std" in evals[0]:
            spread = evals[0]["return_std"][:n]
        else:
            spread = None
        (line,) = ax.plot(steps, mean, lw=1.8, label=f"{label} (n={len(evals)})"
                          if len(evals) > 1 else label)
        if spread is not None:
            ax.fill_between(steps, mean - spread, mean + spread, color=line.get_color(),
                            alpha=0.2, lw=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(y)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    return fig if out is None else _save(fig, out)
