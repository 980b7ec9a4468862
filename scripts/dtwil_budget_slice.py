"""The surrogate dataset a finished DTWIL run held after its first N alignment episodes.

Every rollout and its DTW are in the run's checkpoint (``rollouts.npz``, ``state.json``), so
the lowest-DTW surrogate per expert over episodes ``0..N-1`` can be rebuilt without rerunning,
e.g. to compare two runs at the same budget:

    python scripts/dtwil_budget_slice.py --run runs/hcb_medium_s0 --episodes 10 \\
        --out runs/hcb_medium_s0_first10
    python scripts/dtwil_results.py --label HC+B --runs runs/hcb_medium_s0_first10 ...
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

from surrogate.dtwil import DTWILResult, RunState, load_result
from surrogate.export import top_rollouts, write_surrogates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--episodes", type=int, required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    src = Path(args.run) / "dtwil"
    full = load_result(src)
    n = args.episodes
    history = full.state.history[:n]
    sliced = DTWILResult(surrogates={}, best_dtw=[], config=full.config,
                         state=RunState(iteration=len(history), history=history,
                                        env_steps=sum(int(h["steps"]) for h in history)),
                         rollouts=full.rollouts[:n])
    best = {e: (d, t) for e, d, t in top_rollouts(sliced, 1)}
    sliced.surrogates = {e: t for e, (_, t) in best.items()}
    sliced.best_dtw = [best[e][0] if e in best else math.inf for e in range(len(full.best_dtw))]
    sliced.state.best_dtw = [None if math.isinf(d) else d for d in sliced.best_dtw]
    out = Path(args.out)
    (out / "dtwil").mkdir(parents=True, exist_ok=True)
    state = json.loads((src / "state.json").read_text())
    saved = dict(state, run={**state["run"], "iteration": sliced.state.iteration,
                             "env_steps": sliced.state.env_steps,
                             "best_dtw": sliced.state.best_dtw})
    (out / "dtwil" / "state.json").write_text(json.dumps(saved, indent=1))
    shutil.copy(src / "episodes.csv", out / "dtwil" / "episodes_full.csv")
    paths = write_surrogates(sliced, out, command=f"scripts/dtwil_budget_slice.py --run "
                             f"{args.run} --episodes {n}", experts_source="see the source run")
    print(f"{len(best)} surrogates from the first {len(history)} episodes "
          f"({sliced.state.env_steps} env steps): {paths['hdf5']}")


if __name__ == "__main__":
    main()
