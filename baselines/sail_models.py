"""SAIL's two state models: the next-state beta-VAE ``g(s) -> s'`` and the WGAN critic ``f(s)``.

Both work on states z-normalised by the experts' statistics; the learner
(:class:`~baselines.sail.SAIL`) trains them and turns them into a policy prior and a reward.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch as th
from torch import nn
from torch.nn import functional as F

from baselines.adversarial.common import mlp
from baselines.common import Standardizer, TransitionStandardizer


class NextStateVAE(nn.Module):
    """SAIL's state-predictive beta-VAE ``g(s) -> s'``.

    The encoder reads ``(s - mean) / std``; the decoder predicts the normalised *step*
    ``(s' - s - dmean) / dstd`` (SAIL's decoder outputs ``s'`` itself; predicting the step keeps
    small per-step motions, such as the maze's, above the reconstruction error).
    :meth:`forward` decodes the latent mean.

    Args:
        obs_dim: observation size.
        hidden: width of every hidden layer (encoder 3 layers, decoder 2; SAIL: 128).
        latent_dim: latent size (SAIL: 128).
    """

    def __init__(self, obs_dim: int, hidden: int = 128, latent_dim: int = 128) -> None:
        super().__init__()
        self.latent_dim = int(latent_dim)
        self.encoder = mlp(obs_dim, [hidden] * 3, 2 * self.latent_dim)
        self.decoder = mlp(self.latent_dim, [hidden] * 2, obs_dim)
        self.normalizer = TransitionStandardizer(obs_dim)

    def set_statistics(self, obs: np.ndarray, next_obs: np.ndarray) -> None:
        """Normalise by ``obs (N, obs_dim)`` and the steps ``next_obs - obs``."""
        self.normalizer.set_statistics(obs, next_obs)

    def encode(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``obs (B, obs_dim)`` -> latent mean and log-std, each ``(B, latent_dim)``."""
        mu, log_std = self.encoder(self.normalizer.state(obs)).chunk(2, dim=1)
        return mu, log_std.clamp(-20.0, 0.5)

    def decode_step(self, latent: th.Tensor) -> th.Tensor:
        """Latent ``(B, latent_dim)`` -> normalised step ``(B, obs_dim)``."""
        return self.decoder(latent)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """Predicted next state ``(B, obs_dim)`` of ``obs (B, obs_dim)`` (latent mean)."""
        mu, _ = self.encode(obs)
        step = self.normalizer.step
        return obs + self.decode_step(mu) * step.std + step.mean

    def loss(self, obs: th.Tensor, next_obs: th.Tensor, beta: float,
             generator: th.Generator | None = None) -> tuple[th.Tensor, th.Tensor]:
        """``(recon + beta * KL, recon)`` of a batch; ``recon`` is the mean squared error of the
        normalised step (sampled latent)."""
        mu, log_std = self.encode(obs)
        std = log_std.exp()
        eps = th.randn(mu.shape, generator=generator).to(mu.device)
        pred = self.decode_step(mu + eps * std)
        step = self.normalizer.step
        target = (next_obs - obs - step.mean) / step.std
        recon = F.mse_loss(pred, target)
        kl = 0.5 * th.mean(mu ** 2 + std ** 2 - 2.0 * log_std - 1.0)
        return recon + beta * kl, recon

    def step_error(self, obs: th.Tensor, next_obs: th.Tensor) -> float:
        """Mean squared error of the normalised step predicted by :meth:`forward`."""
        with th.no_grad():
            pred = (self(obs) - next_obs) / self.normalizer.step.std
        return float(th.mean(pred ** 2))


class StateCritic(nn.Module):
    """The WGAN critic ``f(s)``: an MLP on ``(s - mean) / std`` (expert statistics).

    Args:
        obs_dim: observation size.
        hidden: hidden widths (SAIL: ``(256, 256, 256)``).
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (256, 256, 256)) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1)
        self.obs_norm = Standardizer(obs_dim)

    def set_statistics(self, obs: np.ndarray) -> None:
        """Normalise by the mean / std of ``obs (N, obs_dim)``."""
        self.obs_norm.set_statistics(obs)

    def normalise(self, obs: th.Tensor) -> th.Tensor:
        """``(B, obs_dim)`` -> normalised, clipped to ``[-10, 10]``."""
        return self.obs_norm(obs)

    def forward_normalised(self, z: th.Tensor) -> th.Tensor:
        """``f`` of normalised states ``z (B, obs_dim)`` -> ``(B,)``."""
        return self.net(z).squeeze(-1)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """``f(s)`` of raw states ``obs (B, obs_dim)`` -> ``(B,)``."""
        return self.forward_normalised(self.normalise(obs))

