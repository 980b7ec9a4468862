"""Policies to render: loading saved ones, their default labels, checking they fit the task.

:func:`load_policy` reads what ``acil bc`` and the learners save (a BC policy zip, a whole
learner, or an SB3 ``PPO`` / ``SAC`` / ``TD3`` checkpoint such as a grid cell's
``best_model.zip``) as an object with SB3's ``predict``.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

from acil.render.errors import RenderError


def load_policy(path: str | os.PathLike) -> Any:
    """A saved policy with SB3's ``predict``, as ``acil evaluate`` reads it, plus the learners'
    SB3 algorithm checkpoints.

    Args:
        path: a policy zip from ``acil bc`` (``BC.save_policy``), a whole learner
            (``Learner.save``), or a learner's ``best_model.zip`` / ``final_model.zip``
            (an SB3 ``PPO``, ``SAC`` or ``TD3`` save).

    Raises:
        RenderError: no such file, or not one of these.
    """
    from baselines.bc import BC

    path = Path(path)
    if not path.is_file():
        raise RenderError(f"--policy {path}: no such file; give a policy zip from acil bc or a "
                          "learner's best_model.zip")
    try:
        with zipfile.ZipFile(path) as zf:
            algorithm = "policy.pth" in zf.namelist()
        return _load_algorithm(path) if algorithm else BC.load_policy(path, device="cpu")
    except RenderError:
        raise
    except Exception as exc:  # noqa: BLE001 - any unreadable file is reported the same way
        first = (str(exc).strip().splitlines() or [""])[0]
        raise RenderError(f"--policy {path}: not an SB3 policy or learner file "
                          f"({type(exc).__name__}: {first})") from None


def _load_algorithm(path: Path) -> Any:
    """An SB3 algorithm save, loaded with the algorithm its policy class belongs to."""
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.save_util import load_from_zip_file
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
    policy_class = (data or {}).get("policy_class")
    for base, algo in ((ActorCriticPolicy, PPO), (SACPolicy, SAC), (TD3Policy, TD3)):
        if isinstance(policy_class, type) and issubclass(policy_class, base):
            return algo.load(path, device="cpu")
    raise RenderError(f"--policy {path}: an SB3 save of an unknown algorithm (policy class "
                      f"{policy_class!r}); load it yourself and pass the model to "
                      "acil.render.render_policies")


def _default_label(policy: Any, k: int) -> str:
    if not isinstance(policy, (str, os.PathLike)):
        return f"policy {k}"
    path = Path(policy)
    if path.stem in ("best_model", "final_model"):  # a grid cell: METHOD/DATA/SEED/best_model
        return "/".join(path.parent.parts[-3:]) or path.stem
    return path.stem


def _check_policy_fits(policy: Any, label: str, env) -> None:
    space = getattr(policy, "observation_space", None)
    shape = getattr(space, "shape", None)
    if shape is not None and tuple(shape) != tuple(env.observation_space.shape):
        raise RenderError(f"policy {label!r} reads observations of shape {tuple(shape)} but "
                          f"the task's are {tuple(env.observation_space.shape)}; give a policy "
                          "trained on this task")

