"""Probabilistic ensemble dynamics (PETS): Gaussian MLPs predicting state deltas.

All members' weights are stored as ``(E, in, out)`` tensors and applied with one batched matmul
(``torch.baddbmm``) per layer for every member at once. Outputs are a mean and a log-variance
per state dimension; the log-variance is soft-bounded by learned ``max_logvar``/``min_logvar``
(PETS), and the NLL loss adds a small penalty on those bounds. Inputs are normalised by the
training data's mean and standard deviation; targets are ``next_obs - obs``.

Propagation is TS-inf: each particle keeps the same member for the whole horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from acgym.errors import ACILError


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    """``"auto"`` is CUDA when available, else the CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


class _EnsembleLinear(nn.Module):
    def __init__(self, ensemble_size: int, in_dim: int, out_dim: int):
        super().__init__()
        bound = 1.0 / math.sqrt(in_dim)
        self.weight = nn.Parameter(torch.empty(ensemble_size, in_dim, out_dim).uniform_(-bound,
                                                                                        bound))
        self.bias = nn.Parameter(torch.zeros(ensemble_size, 1, out_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # x: (E, B, in) -> (E, B, out)
        return torch.baddbmm(self.bias, x, self.weight)


@dataclass
class EnsembleFitReport:
    """What one call to :meth:`ProbabilisticEnsemble.fit` did."""

    epochs: int
    train_nll: float
    val_mse: float
    """Held-out mean squared error of the mean prediction (normalised delta units)."""
    val_nll: float


class ProbabilisticEnsemble(nn.Module):
    """Ensemble of ``E`` Gaussian MLPs ``(s, a) -> N(s + mu, diag(exp(logvar)))``.

    Args:
        obs_dim: state size.
        act_dim: action size.
        ensemble_size: members (PETS: 5).
        hidden: width of each hidden layer (PETS/mbrl-lib HalfCheetah: 200).
        n_layers: hidden layers (4).
        device: ``"auto"``, ``"cpu"`` or ``"cuda"``.
        seed: initialisation seed.
    """

    def __init__(self, obs_dim: int, act_dim: int, ensemble_size: int = 5, hidden: int = 200,
                 n_layers: int = 4, device: str = "auto", seed: int = 0):
        super().__init__()
        self.obs_dim, self.act_dim, self.ensemble_size = obs_dim, act_dim, ensemble_size
        generator_state = torch.random.get_rng_state()
        torch.manual_seed(seed)
        dims = [obs_dim + act_dim] + [hidden] * n_layers
        self.hidden_layers = nn.ModuleList(
            _EnsembleLinear(ensemble_size, i, o) for i, o in zip(dims[:-1], dims[1:])
        )
        self.output_layer = _EnsembleLinear(ensemble_size, hidden, 2 * obs_dim)
        torch.random.set_rng_state(generator_state)
        self.max_logvar = nn.Parameter(torch.full((1, 1, obs_dim), 0.5))
        self.min_logvar = nn.Parameter(torch.full((1, 1, obs_dim), -10.0))
        self.register_buffer("in_mean", torch.zeros(obs_dim + act_dim))
        self.register_buffer("in_std", torch.ones(obs_dim + act_dim))
        self.register_buffer("out_mean", torch.zeros(obs_dim))
        self.register_buffer("out_std", torch.ones(obs_dim))
        self.device = resolve_device(device)
        self.to(self.device)

    # ------------------------------------------------------------------ core
    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalised inputs ``(E, B, obs+act)`` -> normalised delta mean and log-variance,
        each ``(E, B, obs_dim)``."""
        for layer in self.hidden_layers:
            x = nn.functional.silu(layer(x))
        out = self.output_layer(x)
        mean, logvar = out[..., : self.obs_dim], out[..., self.obs_dim :]
        logvar = self.max_logvar - nn.functional.softplus(self.max_logvar - logvar)
        logvar = self.min_logvar + nn.functional.softplus(logvar - self.min_logvar)
        return mean, logvar

    def _normalise(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return (torch.cat([obs, act], dim=-1) - self.in_mean) / self.in_std

    @torch.inference_mode()
    def step(self, obs: torch.Tensor, act: torch.Tensor, generator: torch.Generator | None = None,
             deterministic: bool = False) -> torch.Tensor:
        """One TS-inf step for particles laid out by member.

        Args:
            obs: ``(E, B, obs_dim)`` states; particle ``(e, b)`` uses member ``e``.
            act: ``(E, B, act_dim)`` actions.

        Returns:
            ``(E, B, obs_dim)`` sampled next states.
        """
        mean, logvar = self(self._normalise(obs, act))
        if not deterministic:
            noise = torch.randn(mean.shape, generator=generator, device=mean.device,
                                dtype=mean.dtype)
            mean = mean + noise * torch.exp(0.5 * logvar)
        return obs + mean * self.out_std + self.out_mean

    def predictor(self, dtype: torch.dtype = torch.float32):
        """A fast TS-inf step for planning, frozen at the current weights.

        Biases and both normalisations are folded into the weights (see
        :mod:`surrogate.models.fast_predictor`); the network runs in
        ``dtype`` (``torch.bfloat16`` uses AMX/AVX-512-BF16 matmul units on recent CPUs and
        tensor cores on GPUs, with about 3 significant digits per layer); the log-variance
        bounds, the sampling and the state update stay in float32. Retrain, then call again:
        the snapshot does not follow later weight updates.

        Returns:
            ``step(obs (E, B, obs_dim), act (E, B, act_dim), generator=None,
            deterministic=False) -> (E, B, obs_dim)``.
        """
        from surrogate.models.fast_predictor import build_predictor

        return build_predictor(self, dtype)

    # ------------------------------------------------------------------ training
    def fit(self, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray, epochs: int = 50,
            batch_size: int = 256, lr: float = 1e-3, weight_decay: float = 5e-5,
            val_fraction: float = 0.1, patience: int = 5, seed: int = 0,
            progress: bool = False, max_batches: int | None = None) -> EnsembleFitReport:
        """Fit every member by Gaussian NLL on bootstrapped transitions, with early stopping.

        Args:
            obs: ``(N, obs_dim)``; act: ``(N, act_dim)``; next_obs: ``(N, obs_dim)``.
            epochs: maximum passes over the data.
            val_fraction: share of transitions held out for early stopping (on mean MSE).
            patience: epochs without held-out improvement before stopping; the best weights
                are restored.
            max_batches: stop after this many gradient steps (the epoch they end in is scored
                on the held-out data as a whole one); None: no cap.
        """
        obs, act, next_obs = (np.asarray(x, dtype=np.float32) for x in (obs, act, next_obs))
        n = len(obs)
        if not (len(act) == n == len(next_obs)) or n < 2:
            raise ACILError(f"fit needs matching (N, .) arrays with N >= 2, got {len(obs)}, "
                            f"{len(act)}, {len(next_obs)}")
        if not (np.isfinite(obs).all() and np.isfinite(act).all()
                and np.isfinite(next_obs).all()):
            raise ACILError("fit got non-finite transitions")
        rng = np.random.default_rng(seed)
        perm = rng.permutation(n)
        n_val = max(1, int(round(val_fraction * n))) if n >= 10 else 0
        val_idx, train_idx = perm[:n_val], perm[n_val:]
        inputs = np.concatenate([obs, act], axis=1)
        deltas = next_obs - obs
        self._set_normalisers(inputs[train_idx], deltas[train_idx])
        dev = self.device
        x_all = torch.as_tensor(inputs, device=dev)
        y_all = (torch.as_tensor(deltas, device=dev) - self.out_mean) / self.out_std
        x_all = (x_all - self.in_mean) / self.in_std
        optimiser = torch.optim.Adam(self.parameters(), lr=lr, weight_decay=weight_decay)
        E = self.ensemble_size
        best, best_state, stale, epoch, train_nll = np.inf, None, 0, 0, np.nan
        val_mse = val_nll = np.nan
        batches, capped = 0, False
        iterator = range(epochs)
        if progress:
            from tqdm.auto import tqdm

            iterator = tqdm(iterator, desc="dynamics", leave=False)
        for epoch in iterator:  # noqa: B007 (reported after the loop)
            # bootstrap: each member sees its own resampling of the training set
            boot = torch.as_tensor(rng.choice(train_idx, size=(E, len(train_idx))), device=dev)
            losses = []
            for start in range(0, len(train_idx), batch_size):
                idx = boot[:, start : start + batch_size]  # (E, b)
                mean, logvar = self(x_all[idx])
                inv_var = torch.exp(-logvar)
                nll = (((mean - y_all[idx]) ** 2) * inv_var + logvar).mean()
                loss = nll + 0.01 * (self.max_logvar.sum() - self.min_logvar.sum())
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                optimiser.step()
                losses.append(nll.item())
                batches += 1
                capped = max_batches is not None and batches >= max_batches
                if capped:
                    break
            train_nll = float(np.mean(losses))
            if n_val > 0:
                val_mse, val_nll = self._evaluate(x_all[val_idx], y_all[val_idx])
                if val_mse < best - 1e-6:
                    best, stale = val_mse, 0
                    best_state = {k: v.detach().clone() for k, v in self.state_dict().items()}
                else:
                    stale += 1
                    if stale >= patience:
                        break
            if capped:
                break
        if best_state is not None:
            self.load_state_dict(best_state)
            val_mse, val_nll = self._evaluate(x_all[val_idx], y_all[val_idx])
        return EnsembleFitReport(epoch + 1, train_nll, float(val_mse), float(val_nll))

    @torch.no_grad()
    def _evaluate(self, x: torch.Tensor, y: torch.Tensor) -> tuple[float, float]:
        mean, logvar = self(x.expand(self.ensemble_size, *x.shape))
        mse = ((mean - y) ** 2).mean().item()
        nll = ((((mean - y) ** 2) * torch.exp(-logvar)) + logvar).mean().item()
        return mse, nll

    def _set_normalisers(self, inputs: np.ndarray, deltas: np.ndarray) -> None:
        dev = self.device
        self.in_mean.copy_(torch.as_tensor(inputs.mean(0), device=dev))
        self.in_std.copy_(torch.as_tensor(np.maximum(inputs.std(0), 1e-6), device=dev))
        self.out_mean.copy_(torch.as_tensor(deltas.mean(0), device=dev))
        self.out_std.copy_(torch.as_tensor(np.maximum(deltas.std(0), 1e-6), device=dev))
