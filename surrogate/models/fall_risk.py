"""A learned fall risk: the probability that the env terminates within ``K`` steps of a state.

The planner's termination penalty (``PlannerConfig.termination_penalty``) only sees falls that
happen inside its horizon. On the Hopper tasks the alignment planner keeps choosing plans whose
30 steps look fine and that fall later (``docs/design.md``, "What we tried": the learned fall
risk on Hopper). :class:`FallRiskModel` looks further: a small MLP classifier of
``p(terminated within K steps | s)`` fitted on DTWIL's own rollouts (every terminated episode
labels its last ``K`` states 1 and the earlier ones 0; an episode that did not terminate, such
as an expert demo, labels its states 0 except its last ``K``, whose future is unknown and are
left out). The planner adds ``fall_risk_weight * sum_h p(s_h)`` to a plan's cost
(``PlannerConfig.fall_risk_weight``): a soft termination penalty that reaches ``K`` steps past
each predicted state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from acgym.datasets import Trajectory
from acgym.errors import ACILError


def fall_labels(trajectories: Sequence[Trajectory], within: int) -> tuple[np.ndarray, np.ndarray]:
    """States and labels for :class:`FallRiskModel`.

    Args:
        trajectories: episodes; ``obs`` is ``(T + 1, obs_dim)`` and ``terminal`` says whether
            ``obs[T]`` ended the episode by termination.
        within: ``K``: state ``obs[t]`` of a terminated episode is labelled 1 when
            ``T - t <= K`` steps remain before the termination.

    Returns:
        ``states (N, obs_dim)`` float32 and ``labels (N,)`` float32 in {0, 1}.
    """
    if within < 1:
        raise ACILError(f"fall_risk_within must be >= 1 step, got {within}")
    states, labels = [], []
    for traj in trajectories:
        obs = np.asarray(traj.obs, dtype=np.float32)
        remaining = len(obs) - 1 - np.arange(len(obs))  # steps left before obs[-1]
        if traj.terminal:
            states.append(obs)
            labels.append((remaining <= within).astype(np.float32))
        else:
            keep = remaining > within
            states.append(obs[keep])
            labels.append(np.zeros(int(keep.sum()), dtype=np.float32))
    if not states:
        raise ACILError("fall_labels needs at least one trajectory")
    return np.concatenate(states), np.concatenate(labels)


@dataclass
class FallRiskFitReport:
    """What one call to :meth:`FallRiskModel.fit` did."""

    positives: int
    """Training states labelled 1 (within ``K`` steps of a termination)."""
    negatives: int
    val_accuracy: float
    """Held-out accuracy at probability 0.5 (NaN without held-out data)."""


class FallRiskModel(nn.Module):
    """``p(terminated within K steps | s)``: an MLP classifier on normalised states.

    Args:
        obs_dim: state size.
        within: ``K`` in steps.
        hidden: width of each hidden layer.
        n_layers: hidden layers.
        device: torch device of the weights.
        seed: initialisation seed.
    """

    def __init__(self, obs_dim: int, within: int = 60, hidden: int = 64, n_layers: int = 2,
                 device: str | torch.device = "cpu", seed: int = 0):
        super().__init__()
        if within < 1:
            raise ACILError(f"fall_risk_within must be >= 1 step, got {within}")
        self.obs_dim, self.within = obs_dim, within
        rng_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        dims = [obs_dim] + [hidden] * n_layers
        layers: list[nn.Module] = []
        for i, o in zip(dims[:-1], dims[1:]):
            layers += [nn.Linear(i, o), nn.SiLU()]
        self.net = nn.Sequential(*layers, nn.Linear(dims[-1], 1))
        torch.random.set_rng_state(rng_state)
        self.register_buffer("in_mean", torch.zeros(obs_dim))
        self.register_buffer("in_std", torch.ones(obs_dim))
        self.to(device)

    def logits(self, states: torch.Tensor) -> torch.Tensor:
        """``(..., obs_dim)`` -> ``(...)`` logits."""
        return self.net((states - self.in_mean) / self.in_std).squeeze(-1)

    @torch.inference_mode()
    def probability(self, states: torch.Tensor) -> torch.Tensor:
        """``(..., obs_dim)`` states -> ``(...)`` fall probabilities within ``K`` steps.

        The same function as ``sigmoid(logits(states))``, computed for the planner's large
        batches (``population x horizon`` states per CEM iteration): the input normalisation
        folded into the first layer's weights, each layer one ``addmm`` on a flat batch, the
        activations in place."""
        if states.shape[-1] != self.obs_dim:
            raise ACILError(f"FallRiskModel expects (..., {self.obs_dim}) states, got "
                            f"{tuple(states.shape)}")
        linears = [m for m in self.net if isinstance(m, nn.Linear)]
        first = linears[0]
        weight = first.weight / self.in_std
        bias = first.bias - weight @ self.in_mean
        h = states.to(self.in_mean.dtype).reshape(-1, self.obs_dim)
        for k, layer in enumerate(linears):
            w, b = (weight, bias) if k == 0 else (layer.weight, layer.bias)
            h = torch.addmm(b, h, w.t())
            if k < len(linears) - 1:
                h = nn.functional.silu(h, inplace=True)
        return torch.sigmoid_(h).reshape(states.shape[:-1])

    def fit(self, trajectories: Sequence[Trajectory], epochs: int = 20, batch_size: int = 256,
            lr: float = 1e-3, val_fraction: float = 0.1, seed: int = 0) -> FallRiskFitReport:
        """Fit by binary cross-entropy on :func:`fall_labels` of ``trajectories`` (positives
        weighted up to balance the classes)."""
        x, y = fall_labels(trajectories, self.within)
        if not np.isfinite(x).all():
            raise ACILError("FallRiskModel.fit got non-finite states")
        n = len(x)
        rng = np.random.default_rng(seed)
        perm = rng.permutation(n)
        n_val = int(round(val_fraction * n)) if n >= 20 else 0
        val, train = perm[:n_val], perm[n_val:]
        dev = self.in_mean.device
        self.in_mean.copy_(torch.as_tensor(x[train].mean(0), device=dev))
        self.in_std.copy_(torch.as_tensor(np.maximum(x[train].std(0), 1e-6), device=dev))
        xt, yt = torch.as_tensor(x, device=dev), torch.as_tensor(y, device=dev)
        positives = int(y[train].sum())
        negatives = len(train) - positives
        pos_weight = torch.tensor(negatives / max(positives, 1), device=dev)
        loss_fn = nn.BCEWithLogitsLoss(pos_weight=pos_weight)
        optimiser = torch.optim.Adam(self.parameters(), lr=lr)
        with torch.enable_grad():
            for _ in range(epochs):
                order = torch.as_tensor(rng.permutation(train), device=dev)
                for start in range(0, len(order), batch_size):
                    idx = order[start: start + batch_size]
                    loss = loss_fn(self.logits(xt[idx]), yt[idx])
                    optimiser.zero_grad(set_to_none=True)
                    loss.backward()
                    optimiser.step()
        accuracy = float("nan")
        if n_val:
            with torch.no_grad():
                accuracy = float(((self.logits(xt[val]) > 0).float() == yt[val]).float().mean())
        return FallRiskFitReport(positives, negatives, accuracy)
