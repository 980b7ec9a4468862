"""The planner's rejection step on the constraint's row path against the checked API.

DTWIL makes every CEM sample feasible at the state it is applied at (``surrogate.planning.
alignment.AlignmentObjective._make_feasible``): check, redraw the rejected ones up to three
times, project what is left. This times that step, as the planner runs it (``Constraint.gather``
once per horizon step, ``feasible_rows`` on only the redrawn rows, ``project_rows``), against the
same step on the checked API (``is_feasible`` on the whole batch every round, ``project``), in
the same process, on the state-dependent tasks, with the same draws; it checks that both return
the same bits and prints the ratio.

    OMP_NUM_THREADS=1 python benchmarks/rejection_step.py [--calls 600] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import torch

import acgym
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
    print(f"{'task':6} {'checked API ms':>15} {'row path ms':>12} {'ratio':>6}  identical")
    for label, population in TASKS.items():
        spec = acgym.get_task(label)
        c = spec.make_constraint()
        obs = torch.as_tensor(random_rollout_observations(spec.base_id, n=population * 20),
                              dtype=torch.float32)
        states = list(obs.split(population))
        objective = AlignmentObjective(_NoModel(), c, PlannerConfig(population=population))

        def ours(s, a, redraw, c=c, objective=objective):
            return objective._make_feasible(c.gather(s), a, 0, redraw)

        def reference(s, a, redraw, c=c):
            return checked_api_step(c, s, a, redraw)

        best = {"reference": float("inf"), "ours": float("inf")}
        for _ in range(args.repeats):  # interleaved, best of each
            for name, step in (("reference", reference), ("ours", ours)):
                seconds, outs = _time(step, c, states, args.calls)
                best[name] = min(best[name], seconds)
                if name == "reference":
                    ref_outs = outs
                else:
                    same = all(torch.equal(x, y) for x, y in zip(ref_outs, outs))
        r, o = (best[k] / args.calls * 1e3 for k in ("reference", "ours"))
        print(f"{label:6} {r:15.3f} {o:12.3f} {r / o:5.2f}x  {same}")


class _NoModel:
    """The objective's rejection step reads no model; this stands in for the ensemble."""

    ensemble_size, obs_dim = 1, 1

    def step(self, obs, act, generator=None, deterministic=False):
        raise AssertionError("the rejection step never calls the model")


if __name__ == "__main__":
    main()
