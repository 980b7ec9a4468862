"""The planner's frozen TS-inf step: the ensemble's forward pass with its overheads removed.

One DTWIL MPC step at a PETS-like size calls the model 150 times on ``(5, 80, 23)`` inputs, so
the fixed cost of each operator call matters as much as the matmuls (``benchmarks/mpc_step.py``).
Two things are folded away at snapshot time, neither of which changes the function:

* **Biases ride inside the matmuls.** Every layer's input carries one extra constant column
  equal to :data:`CONSTANT` (20), and every weight matrix one extra row holding ``bias / 20``,
  so ``torch.bmm`` replaces ``torch.baddbmm`` and the bias broadcast copy per layer is gone.
  Each hidden layer also gets one extra output unit with zero weights and pre-activation
  exactly 20; ``silu(20) = 20 / (1 + e^-20)`` rounds to exactly 20.0 in float32 and bfloat16, so
  the constant column reproduces itself through the SiLU for the next layer.
* **Normalisation is folded into the weights:** the input standardisation into the first
  layer, the output de-standardisation (``delta * out_std + out_mean``) into the mean columns of
  the last layer.

The ``N(0, 1)`` draws come from ``torch.randn`` with the caller's generator in the same order as
:meth:`~surrogate.models.ensemble.ProbabilisticEnsemble.step`, so a seed gives the same noise.
(A numba kernel for the sampling tail was tried and measured 6x slower than the torch
operations it would replace: scalar ``exp``/``log1p`` per element against torch's vectorised
ones.)
"""

from __future__ import annotations

import torch
from torch import nn

#: Value of the constant input column that carries the biases (exact under SiLU, see above).
CONSTANT = 20.0


def build_predictor(model, dtype: torch.dtype = torch.float32):
    """The frozen fast step of a :class:`~surrogate.models.ProbabilisticEnsemble`.

    Returns:
        ``step(obs (E, B, obs_dim), act (E, B, act_dim), generator=None,
        deterministic=False) -> (E, B, obs_dim)`` (float32).
    """
    d = model.obs_dim
    with torch.no_grad():
        first = model.hidden_layers[0]
        folded_first = (first.weight / model.in_std[None, :, None],
                        first.bias - ((model.in_mean / model.in_std) @ first.weight)[:, None, :])
        layers = []
        for w, b in [folded_first] + [(m.weight, m.bias) for m in model.hidden_layers[1:]]:
            E, n_in, n_out = w.shape
            aug = torch.zeros(E, n_in + 1, n_out + 1, device=w.device)
            aug[:, :n_in, :n_out] = w
            aug[:, n_in, :n_out] = b[:, 0] / CONSTANT
            aug[:, n_in, n_out] = 1.0  # the constant unit: 20 * 1 = 20 before the SiLU
            layers.append(aug.to(dtype))
        w_out, b_out = model.output_layer.weight, model.output_layer.bias
        E, n_in, n_out = w_out.shape
        scale = torch.cat([model.out_std, torch.ones(d, device=w_out.device)])
        shift = torch.cat([model.out_mean, torch.zeros(d, device=w_out.device)])
        out_aug = torch.zeros(E, n_in + 1, n_out, device=w_out.device)
        out_aug[:, :n_in] = w_out * scale
        out_aug[:, n_in] = (b_out[:, 0] * scale + shift) / CONSTANT
        out_aug = out_aug.to(dtype)
        max_lv = model.max_logvar.detach().reshape(d).clone()
        min_lv = model.min_logvar.detach().reshape(d).clone()
        # logvar = min + softplus(max - min - softplus(max - raw)), and
        # sigma * out_std = exp(0.5 * softplus(...) + (0.5 * min + log(out_std)))
        span = max_lv - min_lv
        log_scale = 0.5 * min_lv + torch.log(model.out_std.detach())
        const = torch.full((1, 1, 1), CONSTANT, device=w_out.device)
    silu, softplus = nn.functional.silu, nn.functional.softplus

    @torch.inference_mode()
    def step(obs, act, generator=None, deterministic=False):
        E, B, _ = obs.shape
        x = torch.cat([obs, act, const.expand(E, B, 1)], dim=-1).to(dtype)
        for w in layers:
            x = silu(torch.bmm(x, w))
        out = torch.bmm(x, out_aug).float()
        if deterministic:
            return obs + out[..., :d]
        noise = torch.randn((E, B, d), generator=generator, device=obs.device)
        above_min = softplus(span - softplus(max_lv - out[..., d:]))
        sigma = torch.exp(torch.add(log_scale, above_min, alpha=0.5))
        return torch.addcmul(obs + out[..., :d], noise, sigma)

    return step


__all__ = ["CONSTANT", "build_predictor"]
