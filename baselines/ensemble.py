"""A policy that acts with the mean deterministic action of several policies.

BC on a handful of demonstrations varies a lot with its seed (on five Hopper surrogates one
seed returns 448, another 1333). Averaging the actions of ``K`` members trained with different
seeds on the same data is the usual cure for that variance; the ensemble is evaluated like any
SB3 policy.

Example:
    >>> import acgym.datasets as d
    >>> from baselines.bc import BC
    >>> from baselines.ensemble import MeanActionEnsemble
    >>> ds = d.load("acil/maze2d-expert-v0")
    >>> members = []
    >>> for seed in (0, 1):
    ...     bc = BC(ds.observation_space, ds.action_space, ds, seed=seed, device="cpu")
    ...     _ = bc.train(n_batches=10)
    ...     members.append(bc.policy)
    >>> action, _ = MeanActionEnsemble(members).predict(ds[0].obs[0])
    >>> action.shape
    (2,)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


class MeanActionEnsemble:
    """The mean of the members' deterministic actions, SB3's ``predict`` signature.

    Args:
        members: policies with ``predict(obs, deterministic=True) -> (action, state)``, all
            with the same action shape; at least one.

    Raises:
        ValueError: no members, or a member without ``predict``.
    """

    def __init__(self, members: Sequence[Any]) -> None:
        members = list(members)
        if not members:
            raise ValueError("MeanActionEnsemble needs at least one member policy")
        for i, member in enumerate(members):
            if not callable(getattr(member, "predict", None)):
                raise ValueError(f"member {i} ({type(member).__name__}) has no predict(obs)")
        self.members = members

    def __len__(self) -> int:
        return len(self.members)

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray,
                                                                                   None]:
        """Mean action of the members for ``observation`` ``(obs_dim,)`` or ``(B, obs_dim)``.

        Each member acts deterministically (its mean action, clipped to the action space by
        SB3), so the mean lies in the action space too; ``deterministic`` is accepted for SB3
        compatibility and the ensemble is deterministic either way.
        """
        actions = [np.asarray(m.predict(observation, deterministic=True)[0], dtype=np.float64)
                   for m in self.members]
        return np.mean(actions, axis=0).astype(np.float32), None
