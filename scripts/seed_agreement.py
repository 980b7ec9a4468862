"""How far a protocol's learner seeds disagree, against how far their test episodes spread, and
where each cell's chosen checkpoint sits on its validation curve.

For every pair of seeds of the same learner, task and data it prints the difference of their
test scores in standard errors of that difference,
``z = |s_b - s_a| / sqrt(se_a**2 + se_b**2)``, taking each cell's test episodes as
independent: ``se = return_std / sqrt(n)`` on return-scored tasks, and on Maze2d (scored by
success) the binomial ``se = sqrt(max(p (1 - p), 1 / n) / n)``, floored at one episode's worth
so that two cells that both succeed every time do not divide by zero. A large ``z`` says the
seed, not the test starts, sets the number: the report's ± over seeds is the uncertainty to
read.

From each cell's validation curve (``evals.csv``) it counts the cells whose best checkpoint
(``best_step`` in ``result.json``, the one the test episodes evaluate) is not the last, and
those whose last checkpoint has fallen more than half way from the best back to the worst.

Reads only stored results (``acil reproduce --export`` layout); runs nothing.

Example:
    python scripts/seed_agreement.py --results results/table1 --seeds 0 1 --z 3 --out FILE.json
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import sys
from collections import Counter
from pathlib import Path

from acgym.errors import ACILError
from acgym.io_utils import atomic_path
from acil.protocol import load_protocol
from acil.reproduce.report import collect


def standard_error(final: dict, success_scored: bool) -> float:
    """The standard error of a cell's test score (``final`` of its ``result.json``)."""
    n = int(final["n_episodes"])
    if success_scored:
        p = float(final["score"])
        return math.sqrt(max(p * (1.0 - p), 1.0 / n) / n)
    return float(final["return_std"]) / math.sqrt(n)


def learner_cells(stored: dict, seeds: list[int], include_bc: bool) -> dict:
    """The finished learner cells of ``seeds`` (BC's only with ``include_bc``)."""
    return {cell: result for cell, result in stored.items()
            if cell.kind == "learner" and cell.seed in seeds
            and (include_bc or cell.method != "bc")}


def seed_pairs(cells: dict) -> list[dict]:
    """One row per (task, method, data) and pair of seeds that both finished in ``cells``."""
    by_key: dict[tuple, dict[int, dict]] = {}
    for cell, result in cells.items():
        by_key.setdefault((cell.task, cell.method, cell.data), {})[cell.seed] = result
    rows = []
    for (task, method, data), runs in sorted(by_key.items()):
        success = task.startswith("M+")
        for a, b in itertools.combinations(sorted(runs), 2):
            fa, fb = runs[a]["final"], runs[b]["final"]
            se = math.hypot(standard_error(fa, success), standard_error(fb, success))
            diff = float(fb["score"]) - float(fa["score"])
            rows.append({"task": task, "method": method, "data": data, "seed_a": a, "seed_b": b,
                         "score_a": float(fa["score"]), "score_b": float(fb["score"]),
                         "se_difference": se, "z": abs(diff) / se if se > 0 else math.inf})
    return rows


def checkpoint_position(folder: Path, best_step: int) -> dict | None:
    """Where the chosen checkpoint sits on a cell's validation curve, or None without one."""
    path = folder / "evals.csv"
    if not path.exists():
        return None
    with path.open() as f:
        curve = [(int(float(r["step"])), float(r["score"])) for r in csv.DictReader(f)
                 if r["score"] not in ("", "nan")]
    if not curve:
        return None
    scores = {step: score for step, score in curve}
    last_step, last = curve[-1]
    best = scores.get(best_step, max(s for _, s in curve))
    worst = min(s for _, s in curve)
    fallen = (best - last) / (best - worst) if best > worst else 0.0
    return {"best_step": best_step, "last_step": last_step, "best": best, "last": last,
            "worst": worst, "best_not_last": best_step != last_step,
            "fallen_share": fallen}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--protocol", default="table1", help="protocol name or file")
    parser.add_argument("--results", default="results/table1",
                        help="folder of stored cells (the --export layout)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1],
                        help="learner seeds to pair (every pair of them)")
    parser.add_argument("--z", type=float, default=3.0,
                        help="a pair 'disagrees' above this many standard errors")
    parser.add_argument("--include-bc", action="store_true", help="pair BC's cells too")
    parser.add_argument("--list", type=int, default=10,
                        help="print this many of the widest pairs")
    parser.add_argument("--out", help="write every pair and checkpoint row to this JSON file")
    args = parser.parse_args(argv)
    try:
        protocol = load_protocol(args.protocol)
        if not Path(args.results).is_dir():
            raise ACILError(f"--results {args.results!r} is not a folder; pass the folder "
                            "`acil reproduce --export` wrote (e.g. results/table1)")
        if len(set(args.seeds)) < 2:
            raise ACILError("--seeds needs at least two different seeds to pair")
    except ACILError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    _, stored = collect(protocol, args.results)
    cells = learner_cells(stored, args.seeds, args.include_bc)
    pairs = seed_pairs(cells)
    if not pairs:
        print(f"no learner cell of seeds {args.seeds} has finished at every seed of a pair")
        return 1
    over = [p for p in pairs if p["z"] > args.z]
    families = Counter(protocol.family(p["task"]) for p in pairs)
    over_families = Counter(protocol.family(p["task"]) for p in over)
    print(f"{len(over)} of {len(pairs)} seed pairs differ by more than {args.z:g} standard "
          "errors of the difference")
    for family in sorted(families):
        print(f"  {family:12s} {over_families[family]:3d} of {families[family]}")
    print(f"widest {min(args.list, len(pairs))}:")
    for p in sorted(pairs, key=lambda p: -p["z"])[:args.list]:
        print(f"  {p['task']:5s} {p['method']:8s} {p['data']:9s} seeds {p['seed_a']}/"
              f"{p['seed_b']}: {p['score_a']:9.2f} vs {p['score_b']:9.2f}  z = {p['z']:.0f}")

    positions = []
    for cell, result in sorted(cells.items(), key=lambda kv: kv[0].folder):
        pos = checkpoint_position(Path(args.results) / cell.folder, int(result["best_step"]))
        if pos is not None:
            positions.append({"task": cell.task, "method": cell.method, "data": cell.data,
                              "seed": cell.seed, **pos})
    not_last = sum(p["best_not_last"] for p in positions)
    fallen = sum(p["fallen_share"] > 0.5 for p in positions)
    print(f"checkpoints, {len(positions)} cells: the best is not the last in {not_last}; the "
          f"last has fallen more than half way from the best to the worst in {fallen}")

    if args.out:
        with atomic_path(args.out) as tmp:
            Path(tmp).write_text(json.dumps({"seeds": args.seeds, "z": args.z,
                                             "pairs": pairs, "checkpoints": positions},
                                            indent=1))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
