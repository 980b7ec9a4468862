"""Measure the scripted Wipe expert: return, proportion wiped, terminations, constraint violations.

Run from the repository root (about 1-2 minutes on an idle 2-core machine)::

    python scripts/measure_wipe_expert.py --episodes 10 --seed 0
    python scripts/measure_wipe_expert.py --episodes 10 --seed 0 --project W+B  # and W+L2

Episode ``i`` is reset with seed ``seed + i``. The violation rates are computed here from the
paper's definitions (no dependency on the constraint classes): W+B is ``|a_i| <= 0.3`` for all i,
W+L2 is ``a1^2+a2^2+a3^2 <= 0.5`` and ``a4^2+a5^2+a6^2 <= 0.05``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from acgym.experts.wipe_expert import collect_wipe_demos

#: Numerical slack for "violates": an action on the boundary is feasible.
TOL = 1e-6


@dataclass
class Args:
    episodes: int = 10
    """Number of 500-step episodes."""
    seed: int = 0
    """Seed of the first episode."""
    horizon: int = 500
    """Episode length (the paper's demonstrations are 500 steps)."""
    project: str = "none"
    """Also roll out the expert with its actions projected onto "W+B" or "W+L2" ("none": off)."""


def violations(actions: np.ndarray) -> dict[str, np.ndarray]:
    """Per-step violation flags.

    Args:
        actions: (T, 6).

    Returns:
        ``{"W+B": (T,) bool, "W+L2": (T,) bool}``.
    """
    box = np.any(np.abs(actions) > 0.3 + TOL, axis=1)
    pos = np.sum(actions[:, :3] ** 2, axis=1) > 0.5 + TOL
    rot = np.sum(actions[:, 3:] ** 2, axis=1) > 0.05 + TOL
    return {"W+B": box, "W+L2": pos | rot, "W+L2 pos group": pos, "W+L2 rot group": rot}


def project(action: np.ndarray, task: str) -> np.ndarray:
    """Euclidean projection of one (6,) action onto the W+B or W+L2 set (box clip; per-group
    scaling of the L2 balls, which lie inside the [-1, 1] box)."""
    if task == "W+B":
        return np.clip(action, -0.3, 0.3)
    out = np.array(action, dtype=np.float64)
    for group, bound in ((slice(0, 3), 0.5), (slice(3, 6), 0.05)):
        norm = np.linalg.norm(out[group])
        if norm > np.sqrt(bound):
            out[group] *= np.sqrt(bound) / norm
    return out.astype(np.float32)


def projected_rollouts(args: Args) -> None:
    """Return and proportion wiped of the expert whose every action is projected."""
    from acgym.envs.wipe import WipeEnv
    from acgym.experts.wipe_expert import WipeExpert

    env = WipeEnv(horizon=args.horizon)
    expert = WipeExpert(env.obs_slices)
    returns, wiped, lengths, failures = [], [], [], 0
    for i in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + i)
        expert.reset()
        total, done = 0.0, False
        steps = 0
        while not done:
            obs, reward, terminated, truncated, info = env.step(project(expert(obs), args.project))
            total += reward
            steps += 1
            done = terminated or truncated
        failures += terminated and not info["success"]
        returns.append(total)
        wiped.append(info["wiped_fraction"])
        lengths.append(steps)
    env.close()
    print(
        f"\nexpert projected onto {args.project}: return mean {np.mean(returns):.1f} "
        f"(std {np.std(returns):.1f}), proportion wiped mean {np.mean(wiped):.3f}, "
        f"episode length mean {np.mean(lengths):.0f}, early failures {failures}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name, default in vars(Args()).items():
        parser.add_argument(f"--{name}", type=type(default), default=default)
    args = Args(**vars(parser.parse_args()))

    start = time.perf_counter()
    demos = collect_wipe_demos(args.episodes, args.seed, horizon=args.horizon)
    elapsed = time.perf_counter() - start
    n_steps = sum(len(d["actions"]) for d in demos)

    print(f"{'seed':>4} {'steps':>5} {'return':>7} {'wiped':>6} {'end':>11} {'W+B':>5} {'W+L2':>5}")
    for d in demos:
        info = d["infos"]
        if d["terminated"]:
            end = (
                "success"
                if info["success"][-1]
                else ("arm_contact" if info["arm_contact"][-1] else "joint_limit")
            )
        else:
            end = "truncated"
        v = violations(d["actions"])
        print(
            f"{d['seed']:>4} {len(d['actions']):>5} {d['rewards'].sum():>7.1f} "
            f"{info['wiped_fraction'][-1]:>6.2f} {end:>11} "
            f"{v['W+B'].mean():>5.2f} {v['W+L2'].mean():>5.2f}"
        )

    returns = np.array([d["rewards"].sum() for d in demos])
    wiped = np.array([d["infos"]["wiped_fraction"][-1] for d in demos])
    success = np.array([bool(d["infos"]["success"][-1]) for d in demos])
    failed = np.array([d["terminated"] and not d["infos"]["success"][-1] for d in demos])
    all_actions = np.concatenate([d["actions"] for d in demos])
    v = violations(all_actions)
    wiped_at = {
        t: np.mean([d["infos"]["wiped_fraction"][min(t, len(d["actions"])) - 1] for d in demos])
        for t in (100, 200, 300)
    }
    print(f"\nepisodes {args.episodes}, steps {n_steps}, {n_steps / elapsed:.0f} steps/s")
    print(
        f"return: mean {returns.mean():.1f}, std {returns.std():.1f}, "
        f"min {returns.min():.1f}, max {returns.max():.1f}"
    )
    print(
        f"proportion wiped: mean {wiped.mean():.3f}, min {wiped.min():.2f}; "
        + ", ".join(f"mean after {t} steps {w:.3f}" for t, w in wiped_at.items())
    )
    print(f"episode length: mean {np.mean([len(d['actions']) for d in demos]):.0f}")
    print(
        f"ends: success {success.sum()}, early failure (arm contact / joint limit) "
        f"{failed.sum()}, truncated {sum(d['truncated'] for d in demos)}"
    )
    print(
        "fraction of actions violating: " + ", ".join(f"{k} {f.mean():.3f}" for k, f in v.items())
    )
    print(f"mean |a_i| per dim: {np.abs(all_actions).mean(axis=0).round(3).tolist()}")
    if args.project != "none":
        if args.project not in ("W+B", "W+L2"):
            raise SystemExit(f"--project must be none, W+B or W+L2, got {args.project!r}")
        projected_rollouts(args)


if __name__ == "__main__":
    main()
