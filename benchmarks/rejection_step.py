"""The planner's rejection step on the constraint's row path against the checked API.

DTWIL makes every CEM sample feasible at the state it is applied at (``surrogate.planning.
alignment.AlignmentObjective._make_feasible``): check, redraw the rejected ones up to three
times, project what is left. This times that step three ways, in the same process, on the
state-dependent tasks, with the same draws:

* the reference: the checked API (``is_feasible`` on the whole batch every round, ``project``);
* the row path on the torch forms (``Constraint.gather`` once per horizon step,
  ``feasible_rows`` on only the redrawn rows, ``project_rows``), the float32 kernels turned off;
* the row path as the planner runs it, with the float32 numba kernels
  (``Constraint.float32_rows``) on numpy rows.

It checks that all three return the same bits and prints the ratios to the reference.

    OMP_NUM_THREADS=1 python benchmarks/rejection_step.py [--calls 600] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import time

import torch

import acgym
from acgym.constraints import _float32_rows as F32
from acgym.rollouts import random_rollout_observations
from surrogate.planning.alignment import AlignmentObjective, PlannerConfig

#: Task label -> CEM population of its table1 preset (Maze2d 100, the others 200).
TASKS = {"M+O": 100, "H+M": 200, "HC+O": 200, "W+L2": 200}


def checked_api_step(c, states, actions, redraw, tries: int = 3):
    """The reference: the rejection step written on ``is_feasible`` and ``project``."""
    obs = states if c.needs_obs else None
    bad = ~c.is_feasible(obs, actions, atol=0.0, validate=False)
    for _ in range(tries):
        n_bad = int(bad.sum())
        if n_bad == 0:
            return actions
        actions = actions.clone()
        actions[bad] = redraw(0, n_bad)
        bad = ~c.is_feasible(obs, actions, atol=0.0, validate=False)
    if bool(bad.any()):
        actions = actions.clone()
        actions[bad] = c.project(None if obs is None else obs[bad], actions[bad],
                                 validate=False).to(actions.dtype)
    return actions


def _time(step, c, states, calls: int):
    """CPU seconds of ``calls`` steps and their outputs, with a fixed stream of draws."""
    gen = torch.Generator().manual_seed(0)

    def redraw(h, k):
        return (0.6 * torch.randn((k, c.act_dim), generator=gen)).clamp(-1.0, 1.0)

    outs, start = [], time.process_time()
    for i in range(calls):
        s = states[i % len(states)]
        actions = (0.6 * torch.randn((len(s), c.act_dim), generator=gen)).clamp(-1.0, 1.0)
        outs.append(step(s, actions, redraw))
    return time.process_time() - start, outs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"{'task':6} {'checked API ms':>15} {'row path, torch ms':>19} {'ratio':>6} "
          f"{'row path, kernels ms':>21} {'ratio':>6}  identical")
    for label, population in TASKS.items():
        spec = acgym.get_task(label)
        c = spec.make_constraint()
        obs = torch.as_tensor(random_rollout_observations(spec.base_id, n=population * 20),
                              dtype=torch.float32)
        states = list(obs.split(population))
        objective = AlignmentObjective(_NoModel(), c, PlannerConfig(population=population))

        def kernels(s, a, redraw, c=c, objective=objective):
            return objective._make_feasible(c.gather(s), a, 0, redraw)

        def torch_rows(s, a, redraw, c=c, objective=objective):
            with kernels_off():
                return objective._make_feasible(c.gather(s), a, 0, redraw)

        def reference(s, a, redraw, c=c):
            return checked_api_step(c, s, a, redraw)

        steps = {"reference": reference, "torch rows": torch_rows, "kernels": kernels}
        best = dict.fromkeys(steps, float("inf"))
        outs, same = {}, True
        for _ in range(args.repeats):  # interleaved, best of each
            for name, step in steps.items():
                seconds, outs[name] = _time(step, c, states, args.calls)
                best[name] = min(best[name], seconds)
            same &= all(_bits_equal(x, y) and _bits_equal(x, z) for x, y, z in
                        zip(outs["reference"], outs["torch rows"], outs["kernels"]))
        r, t, k = (best[name] / args.calls * 1e3 for name in steps)
        print(f"{label:6} {r:15.3f} {t:19.3f} {r / t:5.2f}x {k:21.3f} {r / k:5.2f}x  {same}")


@contextlib.contextmanager
def kernels_off():
    """The row path on the torch forms: the float32 kernels report that they do not apply."""
    original = F32.use_kernels
    F32.use_kernels = lambda *arrays: False
    try:
        yield
    finally:
        F32.use_kernels = original


def _bits_equal(x: torch.Tensor, y: torch.Tensor) -> bool:
    return torch.equal(x.contiguous().view(torch.int32), y.contiguous().view(torch.int32))


class _NoModel:
    """The objective's rejection step reads no model; this stands in for the ensemble."""

    ensemble_size, obs_dim = 1, 1

    def step(self, obs, act, generator=None, deterministic=False):
        raise AssertionError("the rejection step never calls the model")


if __name__ == "__main__":
    main()
