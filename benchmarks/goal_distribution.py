"""What the task sampler draws: histograms of goal predicate counts and multiplicities per split.

The splits cap the scripted plan length (``max_plan_length`` in ``splits.json``); this shows
what the capped sampler's goals look like against the specified distribution (predicate count
uniform in the split's range, multiplicity uniform in 1-3 for INSIDE/ON), and how many draws
the cap rejected.

    python benchmarks/goal_distribution.py --tasks 2000
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from symplan.world import TaskSampler  # noqa: E402
from symplan.world.goals import parse_goal  # noqa: E402


def histogram(counter: Counter, keys: range, total: int) -> str:
    return " ".join(f"{k}:{100 * counter.get(k, 0) / total:.1f}%" for k in keys)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=2000, help="tasks per split")
    ap.add_argument("--splits", nargs="+", default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sampler = TaskSampler()
    names = args.splits or list(sampler.splits)
    print(f"# {args.tasks} tasks per split, collection seed {args.seed}")
    print("| split | predicates (share of tasks) | multiplicity of INSIDE/ON | mean units |"
          " ms/task |")
    print("| --- | --- | --- | ---: | ---: |")
    for name in names:
        spec = sampler.split(name)
        sizes: Counter = Counter()
        mult: Counter = Counter()
        units = 0
        start = time.process_time()
        for i in range(args.tasks):
            goal = parse_goal(sampler.task(name, i, args.seed).goal)
            sizes[len(goal.predicates)] += 1
            units += goal.units
            mult.update(p.count for p in goal.predicates if p.relation in ("INSIDE", "ON"))
        ms = 1000 * (time.process_time() - start) / args.tasks
        lo, hi = spec.predicates
        print(f"| {name} | {histogram(sizes, range(lo, hi + 1), args.tasks)} | "
              f"{histogram(mult, range(1, 4), sum(mult.values()))} | "
              f"{units / args.tasks:.1f} | {ms:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
