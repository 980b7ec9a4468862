"""``acil experts collect ENV``: roll out an expert and write its demonstrations as a dataset.

- ``maze2d``: D4RL's waypoint controller (:mod:`acgym.experts.maze_expert`), 100 demos.
- ``wipe``: the scripted OSC wiping expert (:mod:`acgym.experts.wipe_expert`), 10 demos.
- ``hopper`` / ``halfcheetah``: the committed SB3 SAC expert
  (``acgym/data/experts/<env>.zip``), deterministic, 5 demos of 1000 steps; episodes that fall
  (terminate early) are dropped and counted.

Each demo records its reset seed, so ``env.reset(seed=traj.seed)`` reproduces its start.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from acgym.datasets import DatasetMetadata, Trajectory, save_minari, shipped_dataset_root
from acgym.errors import ExpertError

EXPERT_DIR = Path(__file__).resolve().parent.parent / "data" / "experts"
DEFAULT_DEMOS = {"maze2d": 100, "wipe": 10, "hopper": 5, "halfcheetah": 5}
_ENV_IDS = {"maze2d": "ACIL/Maze2d-v0", "wipe": "ACIL/Wipe-v0", "hopper": "ACIL/Hopper-v0",
            "halfcheetah": "ACIL/HalfCheetah-v0"}


def expert_policy_path(env_name: str) -> Path:
    """Where the committed SB3 expert of ``env_name`` lives."""
    return EXPERT_DIR / f"{env_name}.zip"


def load_sb3_expert(env_name: str, path: str | Path | None = None):
    """The SB3 SAC expert for ``hopper`` or ``halfcheetah``."""
    from stable_baselines3 import SAC

    path = Path(path) if path else expert_policy_path(env_name)
    if not path.exists():
        raise ExpertError(f"no expert policy at {path}; train one with "
                          f"`acil experts train {env_name}` and copy its best.zip there")
    return SAC.load(path, device="cpu")


def _collect_sb3(env_name: str, n: int, seed: int, policy_path=None) -> tuple[list, dict]:
    model = load_sb3_expert(env_name, policy_path)
    env = gym.make(_ENV_IDS[env_name])
    trajs, dropped, returns = [], 0, []
    episode = 0
    while len(trajs) < n:
        if dropped > 4 * n:
            raise ExpertError(f"the {env_name} expert fell in {dropped} episodes; retrain it")
        ep_seed = seed + episode
        episode += 1
        obs, _ = env.reset(seed=ep_seed)
        observations, actions, rewards = [obs], [], []
        terminated = truncated = False
        while not (terminated or truncated):
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            observations.append(obs)
            actions.append(action)
            rewards.append(reward)
        if terminated:
            dropped += 1
            continue
        returns.append(float(np.sum(rewards)))
        trajs.append(Trajectory(obs=np.asarray(observations), acts=np.asarray(actions),
                                rews=np.asarray(rewards, dtype=np.float64), terminal=False,
                                seed=ep_seed))
    env.close()
    return trajs, {"dropped_falls": dropped, "returns": returns}


def _collect_wipe(n: int, seed: int) -> tuple[list, dict]:
    from acgym.experts.wipe_expert import collect_wipe_demos

    trajs = []
    for demo in collect_wipe_demos(n, seed):
        trajs.append(Trajectory(obs=demo["observations"], acts=demo["actions"],
                                rews=demo["rewards"], infos=demo["infos"],
                                terminal=bool(demo["terminated"]), seed=int(demo["seed"])))
    wiped = [float(t.infos["wiped_fraction"][-1]) for t in trajs]
    return trajs, {"returns": [t.episode_return for t in trajs], "wiped_fraction": wiped}


def collect_expert_demos(env_name: str, n: int | None = None, seed: int = 0,
                         root: str | Path | None = None, overwrite: bool = False,
                         policy_path: str | Path | None = None,
                         dataset_id: str | None = None) -> Path:
    """Collect and write ``acil/<env_name>-expert-v0`` under ``root`` (default: shipped).

    ``dataset_id`` names the dataset otherwise (e.g. ``acil/hopper-robust-expert-v0`` for the
    demos of another policy); it must be ``namespace/name-vN``.
    """
    if env_name not in _ENV_IDS:
        raise ExpertError(f"unknown expert {env_name!r}; choose one of {sorted(_ENV_IDS)}")
    if dataset_id is not None and (env_name in ("maze2d", "wipe")
                                   or not re.fullmatch(r"[\w-]+/[\w-]+-v\d+", dataset_id)):
        raise ExpertError(f"dataset_id {dataset_id!r}: give 'namespace/name-vN' (only for "
                          "hopper and halfcheetah, whose policy can be swapped)")
    n = n or DEFAULT_DEMOS[env_name]
    command = "acil experts collect " + " ".join(sys.argv[3:]) if sys.argv[1:3] == [
        "experts", "collect"] else f"collect_expert_demos({env_name!r}, n={n}, seed={seed})"
    root = Path(root) if root else shipped_dataset_root()
    if env_name == "maze2d":
        from acgym.experts.maze_expert import collect_maze_demos

        collect_maze_demos(n, seed, out=root, overwrite=overwrite, command=command)
        return root / "acil" / "maze2d-expert-v0"
    if env_name == "wipe":
        trajs, extra = _collect_wipe(n, seed)
    else:
        trajs, extra = _collect_sb3(env_name, n, seed, policy_path)
    policy = f" ({Path(policy_path).name})" if policy_path else ""
    meta = DatasetMetadata(env_id=_ENV_IDS[env_name], kind="expert",
                           expert_return=float(np.mean(extra["returns"])), command=command,
                           description=f"{n} demonstrations of the {env_name} expert{policy}",
                           extra={k: v for k, v in extra.items()})
    return save_minari(trajs, dataset_id or f"acil/{env_name}-expert-v0", meta, root,
                       overwrite=overwrite)
