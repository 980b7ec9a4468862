"""One DTWIL MPC step at a PETS-like configuration, against a plain PyTorch version of it.

    python benchmarks/mpc_step.py [--repeats 5] [--threads 1] [--breakdown] [--fall-risk]

Configuration: HalfCheetah sizes (17-D state, 6-D action) under the HC+B box, population 400,
horizon 30, 5 CEM iterations, 64 elites, an ensemble of 5 Gaussian MLPs with 4 x 200 SiLU
layers, DTW of every candidate (31 states) against a 30-state expert segment.

Reference ("plain"), in the same process with the same weights: each member an ``nn.Sequential``
of ``nn.Linear`` applied to its share of the particles in a Python loop over members, under
``torch.no_grad``, and DTW as an anti-diagonal wavefront written as a Python loop over
diagonals of torch ops. Ours: :class:`surrogate.planning.alignment.AlignmentController`
(all members in one ``bmm`` per layer, biases folded in, under ``inference_mode``; numba DTW
with progression).

``--fall-risk`` also times our step with the Hopper default's learned fall risk in the cost
(``fall_risk_weight=10``: a 2 x 64 MLP of ``p(fall within 60 steps | s)`` on every predicted
state, ``surrogate.models.FallRiskModel``) and prints its cost relative to our plain step.

Prints the median time of each over interleaved rounds (a change of load hits all alike),
the median per-round ratio, the model's FLOP count and the floor it implies at the
throughput of a large float32 matmul timed in the same rounds (or ``--gflops``; about 200
GFLOP/s on this 2-core CPU with 2 threads and about 110 on 1 when the host is quiet).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch import nn

from acgym.constraints import Box
from surrogate.models import FallRiskModel, ProbabilisticEnsemble
from surrogate.planning.alignment import AlignmentController, PlannerConfig

OBS, ACT, HIDDEN, LAYERS, E = 17, 6, 200, 4, 5


def model_flops(population: int, horizon: int, iterations: int) -> float:
    per_particle_step = 2 * ((OBS + ACT) * HIDDEN + (LAYERS - 1) * HIDDEN**2 + HIDDEN * 2 * OBS)
    return float(per_particle_step) * population * horizon * iterations


class PlainEnsemble(nn.Module):
    """The same network as the ensemble, written the plain way: one Sequential per member."""

    def __init__(self, ens: ProbabilisticEnsemble):
        super().__init__()
        self.ens = ens
        members = []
        for e in range(ens.ensemble_size):
            layers = []
            for layer in ens.hidden_layers:
                lin = nn.Linear(layer.weight.shape[1], layer.weight.shape[2])
                lin.weight.data = layer.weight.data[e].T.clone()
                lin.bias.data = layer.bias.data[e, 0].clone()
                layers += [lin, nn.SiLU()]
            out = nn.Linear(HIDDEN, 2 * OBS)
            out.weight.data = ens.output_layer.weight.data[e].T.clone()
            out.bias.data = ens.output_layer.bias.data[e, 0].clone()
            members.append(nn.Sequential(*layers, out))
        self.members = nn.ModuleList(members)

    def step(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        ens = self.ens
        x = (torch.cat([obs, act], -1) - ens.in_mean) / ens.in_std
        chunks = x.chunk(ens.ensemble_size)
        outs = []
        for member, chunk in zip(self.members, chunks):
            out = member(chunk)
            mean, logvar = out[:, :OBS], out[:, OBS:]
            logvar = ens.max_logvar[0] - nn.functional.softplus(ens.max_logvar[0] - logvar)
            logvar = ens.min_logvar[0] + nn.functional.softplus(logvar - ens.min_logvar[0])
            outs.append(mean + torch.randn_like(mean) * torch.exp(0.5 * logvar))
        return obs + torch.cat(outs) * ens.out_std + ens.out_mean


def plain_dtw(cands: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """DTW cost (P,) by an anti-diagonal wavefront, one Python iteration per diagonal."""
    P, n, _ = cands.shape
    m = ref.shape[0]
    cost = torch.cdist(cands, ref.expand(P, m, -1))  # (P, n, m)
    D = torch.full((P, n + 1, m + 1), float("inf"))
    D[:, 0, 0] = 0.0
    for k in range(2, n + m + 1):
        i = torch.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = torch.minimum(torch.minimum(D[:, i - 1, j - 1], D[:, i - 1, j]), D[:, i, j - 1])
        D[:, i, j] = cost[:, i - 1, j - 1] + best
    return D[:, n, m]


def plain_mpc_step(model: PlainEnsemble, state, segment, low, scale, cfg, bound) -> torch.Tensor:
    H, P = cfg.horizon, cfg.population
    mean = torch.zeros(H, ACT)
    var = (0.25 * 2 * bound) ** 2 * torch.ones(H, ACT)
    best, best_cost = mean, float("inf")
    with torch.no_grad():
        for _ in range(cfg.cem_iterations):
            room = torch.minimum(mean + bound, bound - mean)
            std = torch.minimum(var.sqrt(), room / 2)
            acts = (mean + std * torch.randn(P, H, ACT)).clamp(-bound, bound)
            states = [state.expand(P, OBS)]
            for h in range(H):
                states.append(model.step(states[-1], acts[:, h]))
            traj = (torch.stack(states, 1) - low) * scale
            costs = plain_dtw(traj, segment)
            order = torch.argsort(costs)
            elite = acts[order[: cfg.elites]]
            if costs[order[0]] < best_cost:
                best_cost, best = float(costs[order[0]]), acts[order[0]]
            mean = cfg.alpha * mean + (1 - cfg.alpha) * elite.mean(0)
            var = cfg.alpha * var + (1 - cfg.alpha) * elite.var(0, unbiased=False)
    return best[0]


def step_parts(ens: ProbabilisticEnsemble, cfg: PlannerConfig) -> dict:
    """The ACIL step's parts, each as a function to time alone: the model calls of one step
    (fast predictor on ``(E, P / E, .)``), only their square hidden-layer matmuls, and the DTW
    calls on random candidates of the step's shape."""
    from acgym.dtw import batched_dtw
    from surrogate.models.fast_predictor import build_predictor

    step = build_predictor(ens)
    n_calls = cfg.cem_iterations * cfg.horizon
    B = cfg.population // E
    obs, act = torch.randn(E, B, OBS), torch.rand(E, B, ACT) - 0.5
    gen = torch.Generator().manual_seed(0)
    x, w = torch.randn(E, B, HIDDEN + 1), torch.randn(E, HIDDEN + 1, HIDDEN + 1)
    rng = np.random.default_rng(0)
    z = rng.random((cfg.population, cfg.horizon + 1, OBS), dtype=np.float32)
    seg = rng.random((cfg.horizon + 1, OBS), dtype=np.float32)

    def model_calls():
        s = obs
        for _ in range(n_calls):
            s = step(s, act, generator=gen)

    def square_matmuls():
        for _ in range(n_calls * (LAYERS - 1)):
            torch.bmm(x, w)

    def dtw():
        for _ in range(cfg.cem_iterations):
            batched_dtw(z, seg, return_progression=True, first=1)

    return {"model calls": model_calls, "square matmuls": square_matmuls, "dtw": dtw}


def interleaved_times(fns: dict, repeats: int) -> dict[str, np.ndarray]:
    """Time each function ``repeats`` times, round robin, so that a change in the machine's
    load hits every method alike; returns the per-round times (seconds) of each."""
    for fn in fns.values():
        fn()  # warm-up (numba compilation, allocator)
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: np.asarray(t) for name, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--breakdown", action="store_true",
                        help="also time, in the same rounds, the step's parts alone: the 150 "
                        "model calls, their 450 square 201 x 201 matmuls, and the 5 DTW calls")
    parser.add_argument("--fall-risk", action="store_true",
                        help="also time the step with the learned fall risk in the cost "
                        "(fall_risk_weight=10, the Hopper default)")
    parser.add_argument("--gflops", type=float, default=None,
                        help="matmul throughput for the floor (GFLOP/s); default: measured in "
                        "this process on a 2048 x 2048 float32 matmul, interleaved with the "
                        "steps, so that the floor moves with the machine's load")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = PlannerConfig(horizon=30, population=400, elites=64, cem_iterations=5, erc_beta=0.0)
    bound = 0.5
    ens = ProbabilisticEnsemble(OBS, ACT, E, HIDDEN, LAYERS, device="cpu")
    expert_obs = np.cumsum(rng.normal(size=(200, OBS)), axis=0) * 0.1
    expert_act = rng.uniform(-1, 1, size=(199, ACT))
    ctl = AlignmentController(ens, Box(ACT, bound), expert_obs, expert_act, cfg, seed=0)
    cfg16 = PlannerConfig(**{**cfg.__dict__, "model_dtype": "bfloat16"})
    ctl16 = AlignmentController(ens, Box(ACT, bound), expert_obs, expert_act, cfg16, seed=0)
    state = expert_obs[0]

    def ours(controller=ctl):
        controller.t_pg = 0
        controller.act(state)

    plain = PlainEnsemble(ens)
    low = torch.as_tensor(expert_obs.min(0), dtype=torch.float32)
    scale = torch.as_tensor(1 / (expert_obs.max(0) - expert_obs.min(0)), dtype=torch.float32)
    segment = (torch.as_tensor(expert_obs[:30], dtype=torch.float32) - low) * scale
    s0 = torch.as_tensor(state, dtype=torch.float32)

    big = torch.randn(2048, 2048)
    fns = {
        "ours": ours, "bf16": lambda: ours(ctl16),
        "plain": lambda: plain_mpc_step(plain, s0, segment, low, scale, cfg, bound),
        "matmul": lambda: torch.mm(big, big),
    }
    if args.breakdown:
        fns.update(step_parts(ens, cfg))
    if args.fall_risk:
        cfg_fr = PlannerConfig(**{**cfg.__dict__, "fall_risk_weight": 10.0})
        risk = FallRiskModel(OBS, within=60, seed=0)
        ctl_fr = AlignmentController(ens, Box(ACT, bound), expert_obs, expert_act, cfg_fr,
                                     seed=0, fall_risk=risk.probability)
        fns["fall risk"] = lambda: ours(ctl_fr)
    times = interleaved_times(fns, args.repeats)
    t_ours, t_bf16, t_plain = (float(np.median(times[k])) for k in ("ours", "bf16", "plain"))
    flops = model_flops(cfg.population, cfg.horizon, cfg.cem_iterations)
    measured_gflops = 2 * 2048**3 / float(np.median(times["matmul"])) / 1e9
    gflops = args.gflops or measured_gflops
    floor = flops / (gflops * 1e9)
    print(f"config: population {cfg.population}, horizon {cfg.horizon}, "
          f"{cfg.cem_iterations} CEM iterations, {E} members of {LAYERS} x {HIDDEN}, "
          f"torch threads {args.threads}")
    ratio = float(np.median(times["plain"] / times["ours"]))
    ratio16 = float(np.median(times["plain"] / times["bf16"]))
    print(f"medians of {args.repeats} interleaved rounds")
    print(f"plain PyTorch step   {t_plain * 1e3:8.1f} ms")
    print(f"ACIL step            {t_ours * 1e3:8.1f} ms   speed-up x{ratio:.2f}")
    print(f"ACIL step, bfloat16  {t_bf16 * 1e3:8.1f} ms   speed-up x{ratio16:.2f} "
          "(model_dtype='bfloat16')")
    print(f"large float32 matmul in this process: {measured_gflops:.0f} GFLOP/s")
    print(f"model FLOPs {flops / 1e9:.1f} GFLOP -> floor {floor * 1e3:.0f} ms at "
          f"{gflops:.0f} GFLOP/s; ACIL is x{t_ours / floor:.2f} the floor "
          f"(bfloat16 x{t_bf16 / floor:.2f})")
    if args.fall_risk:
        t_fr = float(np.median(times["fall risk"]))
        extra = float(np.median(times["fall risk"] / times["ours"]))
        print(f"ACIL step + fall risk {t_fr * 1e3:7.1f} ms   x{extra:.3f} the ACIL step "
              "(fall_risk_weight=10)")
    if args.breakdown:
        n_square = cfg.cem_iterations * cfg.horizon * (LAYERS - 1)
        t_square = float(np.median(times["square matmuls"]))
        square_gflops = 2 * E * (cfg.population // E) * (HIDDEN + 1) ** 2 * n_square / t_square
        print("parts of the ACIL step, each alone (medians):")
        print(f"  model calls          {np.median(times['model calls']) * 1e3:8.1f} ms "
              f"({cfg.cem_iterations * cfg.horizon} calls of the fast predictor)")
        print(f"  square matmuls       {t_square * 1e3:8.1f} ms "
              f"({n_square} bmm of ({E}, {cfg.population // E}, {HIDDEN + 1}) x "
              f"({HIDDEN + 1}, {HIDDEN + 1}): {square_gflops / 1e9:.0f} GFLOP/s)")
        print(f"  DTW                  {np.median(times['dtw']) * 1e3:8.1f} ms "
              f"({cfg.cem_iterations} batched calls)")


if __name__ == "__main__":
    main()
