"""Resumable SB3 training of the unconstrained MuJoCo experts (Hopper, HalfCheetah).

Training takes hours on a 2-core CPU, so it checkpoints often and resumes exactly where it
stopped: the model (``model.zip``, SB3's own format), the newest part of the replay buffer
(``replay.npz``, plain arrays, no pickle), the evaluation history (``evaluations.csv``) and
the best model so far (``best.zip``). Every file is written atomically (temporary file, then
``os.replace``), so a run killed at any moment resumes from its last checkpoint.

Example:
    >>> train_expert("hopper", "checkpoints/hopper", total_steps=1_000_000)  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from acgym.errors import ExpertError
from acgym.experts.strength_randomization import ActuatorStrengthRandomization
from acgym.io_utils import atomic_path

#: Unconstrained base env (gymnasium id) and SB3 algorithm for each MuJoCo expert.
MUJOCO_EXPERTS: dict[str, dict] = {
    "hopper": {"env_id": "Hopper-v5", "algo": "SAC"},
    "halfcheetah": {"env_id": "HalfCheetah-v5", "algo": "SAC"},
}


@dataclass
class TrainConfig:
    """Settings of one expert training run."""

    env: str
    """Expert name, a key of ``MUJOCO_EXPERTS``."""
    total_steps: int = 1_000_000
    """Environment steps to train for (across all resumes)."""
    seed: int = 0
    checkpoint_every: int = 10_000
    """Environment steps between checkpoints."""
    eval_every: int = 20_000
    """Environment steps between deterministic evaluations (best model kept)."""
    n_eval_episodes: int = 5
    replay_keep: int = 100_000
    """Newest transitions stored in the checkpoint so that a resume keeps its replay data."""
    threads: int = 1
    """Torch CPU threads; 1 is fastest for these small networks on this machine."""
    init_from: str | None = None
    """An SB3 model zip to fine-tune instead of starting from scratch (its replay buffer is not
    in the zip, so fine-tuning starts with an empty one). Steps count from 0 either way."""
    strength_range: tuple[float, float] | None = None
    """Train with :class:`ActuatorStrengthRandomization` over this range (e.g. ``(0.75, 1.0)``).
    Evaluations then also run at the lowest strength, and the best model is the one with the
    highest mean of the full-strength and the lowest-strength returns."""
    learning_starts: int = 100
    """Uniformly random steps before the first update (SB3's ``learning_starts``)."""
    keep_snapshots: bool = False
    """Also keep the model of every evaluation as ``snapshots/step_<N>.zip``."""


def _make_env(env_id: str, seed: int, strength_range=None) -> gym.Env:
    env = gym.make(env_id)
    if strength_range is not None:
        env = ActuatorStrengthRandomization(env, *strength_range, seed=seed)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env.reset(seed=seed)
    return env


def evaluate_policy(model, env_id: str, n_episodes: int, seed: int,
                    strength: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic returns and episode lengths of ``model`` over ``n_episodes`` fresh
    episodes (reset seeds ``seed, seed + 1, ...``), each of shape ``(n,)``.

    ``env_id`` may be any registered id, a constrained task's included. ``strength < 1`` runs
    the episodes with every action scaled by it (a weaker actuator).
    """
    env = gym.make(env_id)
    if strength != 1.0:
        env = ActuatorStrengthRandomization(env, strength, strength)
    returns, lengths = [], []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, total, steps = False, 0.0, 0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            steps += 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(steps)
    env.close()
    return np.asarray(returns), np.asarray(lengths)


def evaluate_policy_returns(model, env_id: str, n_episodes: int, seed: int,
                            strength: float = 1.0) -> np.ndarray:
    """Deterministic returns of ``model`` over ``n_episodes`` fresh episodes. Shape ``(n,)``
    (see :func:`evaluate_policy`)."""
    return evaluate_policy(model, env_id, n_episodes, seed, strength)[0]


def _save_replay_tail(buffer, path: Path, keep: int) -> None:
    size = buffer.buffer_size if buffer.full else buffer.pos
    n = min(keep, size)
    # indices of the newest n transitions, oldest first
    idx = (np.arange(buffer.pos - n, buffer.pos)) % buffer.buffer_size
    arrays = {
        "observations": buffer.observations[idx, 0],
        "next_observations": buffer.next_observations[idx, 0],
        "actions": buffer.actions[idx, 0],
        "rewards": buffer.rewards[idx, 0],
        "dones": buffer.dones[idx, 0],
        "timeouts": buffer.timeouts[idx, 0],
    }
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)


def _load_replay_tail(buffer, path: Path) -> int:
    with np.load(path) as data:
        n = min(len(data["actions"]), buffer.buffer_size)
        for key in ("observations", "next_observations", "actions", "rewards", "dones", "timeouts"):
            getattr(buffer, key)[:n, 0] = data[key][-n:]
    buffer.pos = n % buffer.buffer_size
    buffer.full = n == buffer.buffer_size
    return n


def train_expert(config: TrainConfig, out_dir: str | os.PathLike, progress: bool = True):
    """Train (or resume training) one expert; returns the final SB3 model.

    Files in ``out_dir``: ``model.zip``, ``replay.npz``, ``best.zip``, ``evaluations.csv``,
    ``state.json`` (config, steps done, best mean return), SB3's ``progress.csv`` and TensorBoard
    events.
    """
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure

    if config.env not in MUJOCO_EXPERTS:
        raise ExpertError(
            f"unknown expert {config.env!r}; choose one of {sorted(MUJOCO_EXPERTS)}"
        )
    torch.set_num_threads(config.threads)
    spec = MUJOCO_EXPERTS[config.env]
    algo_cls = {"SAC": SAC, "TD3": TD3}[spec["algo"]]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model_path, replay_path, state_path = out / "model.zip", out / "replay.npz", out / "state.json"
    env = _make_env(spec["env_id"], config.seed, config.strength_range)

    state = {"best_mean_return": -np.inf, "wall_seconds": 0.0}
    if model_path.exists():
        model = algo_cls.load(model_path, env=env, device="cpu")
        if replay_path.exists():
            n = _load_replay_tail(model.replay_buffer, replay_path)
            print(f"resumed at step {model.num_timesteps} with {n} replay transitions")
        if state_path.exists():
            state.update(json.loads(state_path.read_text())["state"])
    elif config.init_from is not None:
        if not Path(config.init_from).exists():
            raise ExpertError(f"init_from={config.init_from!r} does not exist; pass an SB3 "
                              "model zip such as acgym/data/experts/hopper.zip")
        model = algo_cls.load(config.init_from, env=env, device="cpu")
        model.set_random_seed(config.seed)
        model.num_timesteps = 0
        model.learning_starts = config.learning_starts
        print(f"fine-tuning {config.init_from} (empty replay buffer)")
    else:
        model = algo_cls("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0,
                         learning_starts=config.learning_starts)
    model.set_logger(configure(str(out), ["csv", "tensorboard"]))

    def write_state():
        payload = {"config": asdict(config), "state": state, "num_timesteps": model.num_timesteps}
        with atomic_path(state_path) as tmp:
            Path(tmp).write_text(json.dumps(payload, indent=2))

    class CheckpointAndEval(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = time.time()

        def _on_step(self) -> bool:
            step = self.model.num_timesteps
            if step % config.checkpoint_every == 0:
                self._checkpoint()
            if step % config.eval_every == 0:
                returns = evaluate_policy_returns(
                    self.model, spec["env_id"], config.n_eval_episodes, seed=10_000
                )
                header = ["step", "mean_return", "std_return", "wall_seconds"]
                row = [step, returns.mean(), returns.std(), self._wall()]
                score, weakest = float(returns.mean()), ""
                if config.strength_range is not None:
                    weak = evaluate_policy_returns(
                        self.model, spec["env_id"], config.n_eval_episodes, seed=10_000,
                        strength=config.strength_range[0],
                    )
                    header += ["mean_return_weakest", "std_return_weakest"]
                    row += [weak.mean(), weak.std()]
                    score = 0.5 * (score + float(weak.mean()))
                    weakest = f", weakest {weak.mean():.0f}"
                    self.logger.record("eval/mean_return_weakest", float(weak.mean()))
                if config.keep_snapshots:
                    (out / "snapshots").mkdir(exist_ok=True)
                    with atomic_path(out / "snapshots" / f"step_{step}.zip", suffix=".zip") as tmp:
                        self.model.save(tmp)
                new_file = not (out / "evaluations.csv").exists()
                with open(out / "evaluations.csv", "a", newline="") as f:
                    writer = csv.writer(f)
                    if new_file:
                        writer.writerow(header)
                    writer.writerow(row)
                self.logger.record("eval/mean_return", float(returns.mean()))
                if score > state["best_mean_return"]:
                    state["best_mean_return"] = score
                    state["best_step"] = step
                    with atomic_path(out / "best.zip", suffix=".zip") as tmp:
                        self.model.save(tmp)
                write_state()
                if progress:
                    print(f"[{config.env}] step {step}: eval {returns.mean():.0f} "
                          f"+- {returns.std():.0f}{weakest} "
                          f"(best score {state['best_mean_return']:.0f})", flush=True)
            return True

        def _wall(self) -> float:
            return state["wall_seconds"] + time.time() - self.t0

        def _checkpoint(self):
            with atomic_path(model_path, suffix=".zip") as tmp:
                self.model.save(tmp)
            _save_replay_tail(self.model.replay_buffer, replay_path, config.replay_keep)
            state["wall_seconds"] = self._wall()
            self.t0 = time.time()
            write_state()

    remaining = config.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=CheckpointAndEval(), reset_num_timesteps=False,
                    progress_bar=False)
    env.close()
    return model
