"""The surrogate dataset a finished DTWIL run held after its first N alignment episodes.

Every rollout and its DTW are in the run's checkpoint (``rollouts.npz``, ``episodes.csv``), so
the lowest-DTW surrogate per expert over episodes ``0..N-1`` can be rebuilt without rerunning,
e.g. to compare two runs at the same budget:

    python scripts/dtwil_budget_slice.py --run runs/hcb_medium_s0 --episodes 10 \\
        --out runs/hcb_medium_s0_first10
    python scripts/dtwil_results.py --label HC+B --runs runs/hcb_medium_s0_first10 ...
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

from surrogate.dtwil import DTWILConfig, DTWILResult, RunState, _trajs_from_arrays
from surrogate.export import write_surrogates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True)
    parser.add_argument("--episodes", type=int, required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    src = Path(args.run) / "dtwil"
    rows = list(csv.DictReader(open(src / "episodes.csv")))[: args.episodes]
    rollouts = _trajs_from_arrays(src / "rollouts.npz")
    state = json.loads((src / "state.json").read_text())
    best: dict[int, tuple[float, int]] = {}
    for i, row in enumerate(rows):
        e, d = int(row["expert"]), float(row["dtw"])
        if e not in best or d < best[e][0]:
            best[e] = (d, i)
    surrogates = {e: rollouts[i] for e, (_, i) in best.items()}
    out = Path(args.out)
    (out / "dtwil").mkdir(parents=True, exist_ok=True)
    steps = sum(int(r["steps"]) for r in rows)
    n_experts = len(state["run"]["best_dtw"])
    run = RunState(iteration=len(rows), env_steps=steps,
                   best_dtw=[best[e][0] if e in best else None for e in range(n_experts)],
                   history=state["run"]["history"][: len(rows)])
    saved = dict(state, run={**state["run"], "iteration": run.iteration,
                             "env_steps": run.env_steps, "best_dtw": run.best_dtw})
    (out / "dtwil" / "state.json").write_text(json.dumps(saved, indent=1))
    shutil.copy(src / "episodes.csv", out / "dtwil" / "episodes_full.csv")
    result = DTWILResult(surrogates=surrogates, best_dtw=run.best_dtw, state=run,
                         config=DTWILConfig.from_dict(state["config"]))
    paths = write_surrogates(result, out, command=f"scripts/dtwil_budget_slice.py --run "
                             f"{args.run} --episodes {args.episodes}",
                             experts_source="see the source run")
    print(f"{len(surrogates)} surrogates from the first {len(rows)} episodes ({steps} env "
          f"steps): {paths['hdf5']}")


if __name__ == "__main__":
    main()
