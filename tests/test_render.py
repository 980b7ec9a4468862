"""acil.render: headless frames for each env family from the same start, GIF round trip, the
``acil render`` command and its input errors; the warping-path and learning-curve plots."""

from __future__ import annotations

import importlib.util

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from PIL import Image

import acgym.datasets as d
from acil.cli import main
from acil.render import RenderError, check_video_path, load_policy, render_policies, write_video
from baselines.bc import BC
from surrogate.plotting import PlotError, plot_learning_curves, plot_warping_path

torch.set_num_threads(1)


def _tiny_bc(task: str, data: str) -> BC:
    return BC(task, d.load(data).trajectories[:2], seed=0, device="cpu").learn(1)


@pytest.fixture(scope="module")
def maze_policy(tmp_path_factory):
    """A BC policy for M+B after one gradient step, saved as `acil bc` saves it."""
    path = tmp_path_factory.mktemp("policy") / "bc.zip"
    _tiny_bc("M+B", "acil/maze2d-expert-v0").save_policy(path)
    return path


def test_maze_panels_start_together_and_gif_round_trips(maze_policy, tmp_path, capsys):
    out = tmp_path / "maze.gif"
    assert main(["render", "--task", "M+B", "--policy", str(maze_policy), "--label", "BC",
                 "--experts", "acil/maze2d-expert-v0", "--size", "64x48", "--max-steps", "5",
                 "--every", "1", "--fps", "5", "--out", str(out)]) == 0
    assert f"wrote {out}: 6 frames" in capsys.readouterr().out
    frames = iio.imread(out, index=None)
    assert frames.shape[:3] == (6, 48, 2 * 64)  # expert + BC panels, the start and 5 steps
    # the expert replay and the policy start at the demo's first state: same picture below
    # the labels (the dark line between the panels aside)
    first = frames[0, 24:]
    assert np.abs(first[:, 1:64].astype(int) - first[:, 65:].astype(int)).mean() < 3


def test_real_time_frames_and_returns():
    demos = d.load("acil/maze2d-expert-v0").trajectories
    frames = render_policies("ACIL/Maze2d-MB-v0", [], experts=demos[:1], size=(32, 32),
                             fps=20, max_steps=10)  # 100 Hz control: a frame every 5 steps
    assert frames.shape == (3, 32, 32, 3) and frames.dtype == np.uint8


def test_halfcheetah_frames_from_a_seed():
    bc = _tiny_bc("HC+B", "acil/halfcheetah-expert-v0")
    frames = render_policies("ACIL/HalfCheetah-HCB-v0", [bc, bc], labels=["a", "b"],
                             size=(64, 64), max_steps=5, every=1, episodes=2, seed=3)
    assert frames.shape == (12, 64, 128, 3)
    assert frames.std() > 10  # a scene, not a blank image
    below = frames[:, 20:]  # the same policy from the same seed: the same pictures
    assert np.abs(below[:, :, 1:64].astype(int) - below[:, :, 65:].astype(int)).mean() < 3


@pytest.mark.robosuite
def test_wipe_expert_actions_open_loop():
    bc = _tiny_bc("W+B", "acil/wipe-expert-v0")
    frames = render_policies("ACIL/Wipe-WB-v0", [bc], experts="acil/wipe-expert-v0",
                             size=(64, 64), max_steps=3, every=1)
    assert frames.shape == (4, 64, 128, 3) and frames.std() > 10


def test_cli_bad_input_exits_2_with_one_line(maze_policy, tmp_path, capsys):
    cases = {
        "unknown task": ["--task", "Q+Z", "--policy", str(maze_policy)],
        "no such file": ["--task", "M+B", "--policy", str(tmp_path / "missing.zip")],
        "must end in .gif or .mp4": ["--task", "M+B", "--policy", str(maze_policy), "--out",
                                     str(tmp_path / "video.avi")],
        "WIDTHxHEIGHT": ["--task", "M+B", "--policy", str(maze_policy), "--size", "64"],
        "reads observations of shape (6,)": ["--task", "HC+B", "--policy", str(maze_policy)],
    }
    for message, argv in cases.items():
        if "--out" not in argv:
            argv = [*argv, "--out", str(tmp_path / "v.gif")]
        assert main(["render", *argv]) == 2, message
        err = capsys.readouterr().err
        assert err.startswith("acil render: error:") and message in err, err
        assert err.count("\n") == 1 and "Traceback" not in err
    garbage = tmp_path / "garbage.zip"
    garbage.write_text("not a zip")
    with pytest.raises(RenderError, match="not an SB3 policy or learner file"):
        load_policy(garbage)


def test_mp4_needs_imageio_ffmpeg(monkeypatch, tmp_path):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a))
    with pytest.raises(RenderError, match="needs imageio-ffmpeg"):
        check_video_path(tmp_path / "v.mp4")
    with pytest.raises(RenderError, match="frames must be"):
        write_video(np.zeros((2, 8, 8), np.uint8), tmp_path / "v.gif")


def test_loads_an_sb3_algorithm_checkpoint(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    env = gym.make("ACIL/Maze2d-MB-v0")
    path = tmp_path / "best_model.zip"
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, device="cpu").save(path)
    env.close()
    assert isinstance(load_policy(path), PPO)


def test_warping_path_plot_writes_a_png(tmp_path):
    t = np.linspace(0.0, 1.0, 40)
    demo = np.stack([t, np.sin(3 * t), np.zeros_like(t)], axis=1)  # (40, 3)
    surrogate = np.stack([t[::2] ** 0.7, np.sin(3 * t[::2] ** 0.7), np.ones(20)], axis=1)
    out = plot_warping_path(surrogate, demo, dims=(0, 1), out=tmp_path / "warp.png")
    with Image.open(out) as image:
        assert image.size[0] > 300
    maze = plot_warping_path(surrogate[:, :2] * 3, demo[:, :2] * 3, maze=True,
                             out=tmp_path / "maze.png")
    assert maze.stat().st_size > 0
    with pytest.raises(PlotError, match="must share d"):
        plot_warping_path(surrogate[:, :2], demo)
    with pytest.raises(PlotError, match="path must be"):
        plot_warping_path(surrogate, demo, path=[[0, 0], [99, 39]])


def test_learning_curves_of_several_cells(tmp_path):
    header = "step,score,return_mean,return_std,success_mean,d_dtw_mean\n"
    for name, offset in (("a", 0.0), ("b", 0.2), ("c", 0.1)):
        (tmp_path / name).mkdir()
        rows = "".join(f"{s},{offset + s / 1e4},{s},{1.0},{0.5},{9.0}\n" for s in (10, 20, 30))
        (tmp_path / name / "evals.csv").write_text(header + rows)
    out = plot_learning_curves({"A": tmp_path / "a", "B and C": [tmp_path / "b",
                                                                  tmp_path / "c" / "evals.csv"]},
                               "return_mean", out=tmp_path / "curves.png")
    assert out.stat().st_size > 0
    with pytest.raises(PlotError, match="not an evals.csv column"):
        plot_learning_curves({"A": tmp_path / "a"}, "loss")
    with pytest.raises(PlotError, match="no such file"):
        plot_learning_curves({"A": tmp_path / "missing"})
