"""Recovery from geometric failures: how many failing oracle plans still reach the goal.

    python benchmarks/grounded_recovery.py [--tasks 21] [--scenes 1,2,3] [--seed 0]
                                           [--split normal] [--max-replans 10] [--only 3,5]
                                           [--verbose]

The same tasks as benchmarks/grounded_execution.py (its ``sample_tasks``: same split, scenes,
seed and order, and the same motion seed per task), but each oracle plan is carried out by
``solve_grounded``: a failed action is retried or excluded and the planner replans around it
(docs/geometry.md, grounded solving). A task *reaches the goal* when the symbolic goal holds
at the end and the geometry agreed with the symbolic state after every step
(``GroundedStep.disagreements`` empty); a disagreement stops the run.

Prints one row per task (oracle length, first failure, failures, replans, actions carried
out, CPU seconds, outcome, the last failure), then, over the tasks whose plan failed
geometrically at least once: how many reached the goal, the replans they used, and why the
others stopped (stop reason, and the kind and verb of their last failure); how often a retry
with fresh samples worked; the failed attempts by kind and verb.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from grounded_execution import add_task_arguments, tasks_from_arguments  # noqa: E402

from symplan.geometry.executor import GroundedExecutor  # noqa: E402
from symplan.geometry.grounded_expert import solve_grounded  # noqa: E402
from symplan.world import TaskSampler  # noqa: E402
from symplan.world.expert import oracle_plan  # noqa: E402


def run_task(sampler: TaskSampler, task, seed: int, max_replans: int,
             verbose: bool = False) -> dict | None:
    """One task with replanning; None if it has no oracle plan. ``verbose``: print every
    failure, the decision taken, and every replan as they happen."""
    world, state, goal = sampler.initial_state(task)
    oracle = oracle_plan(world, state, goal)
    if not oracle.solved:
        return None
    c0 = time.process_time()
    with GroundedExecutor(world, state, seed=seed) as executor:
        run = solve_grounded(world, state, goal, oracle.plan, executor,
                             max_replans=max_replans,
                             on_step=_print_failure if verbose else None,
                             on_replan=_print_replan if verbose else None)
    failed = [s for s in run.steps if not s.ok]
    return {"task": task, "oracle": len(oracle.plan), "run": run, "failed": failed,
            "cpu": time.process_time() - c0,
            "agrees": not any(s.disagreements for s in run.steps)}


def _print_failure(step, decision) -> None:
    if not step.ok:
        print(f"    FAILED {step.action} [{step.kind}] {step.reason} -> {decision}", flush=True)


def _print_replan(recovery) -> None:
    text = recovery.describe() if recovery is not None else "no plan"
    plan = " ".join(recovery.plan) if recovery is not None else ""
    print(f"    replanned: {text}: {plan}", flush=True)


def verb(action: str) -> str:
    return action.strip("()").split()[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_task_arguments(ap)
    ap.add_argument("--max-replans", type=int, default=10)
    ap.add_argument("--only", default="", help="task numbers to run (0-based), e.g. 3,5")
    ap.add_argument("--verbose", action="store_true", help="print failures and replans")
    args = ap.parse_args(argv)
    sampler, tasks = tasks_from_arguments(args)
    only = {int(k) for k in args.only.split(",") if k.strip()}

    print("| # | scene | seed | oracle | first failure | failures | replans | actions | CPU s | "
          "outcome | last failure |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for k, task in enumerate(tasks):
        if only and k not in only:
            continue
        row = run_task(sampler, task, seed=k, max_replans=args.max_replans,
                       verbose=args.verbose)
        if row is None:
            continue
        rows.append(row)
        run, failed = row["run"], row["failed"]
        first = f"{failed[0].action} [{failed[0].kind}]" if failed else ""
        last = f"{failed[-1].action} [{failed[-1].kind}] {failed[-1].reason}" if failed else ""
        outcome = "goal" if run.success and row["agrees"] else run.stop_reason
        print(f"| {k} | {task.scene} | {task.seed} | {row['oracle']} | {first} | {len(failed)} | "
              f"{run.replans} | {len(run.executed)} | {row['cpu']:.0f} | {outcome} | {last} |",
              flush=True)

    failing = [r for r in rows if r["failed"]]
    recovered = [r for r in failing if r["run"].success and r["agrees"]]
    clean = sum(1 for r in rows if not r["failed"] and r["run"].success and r["agrees"])
    print(f"\n## Recovery from geometric failures, {args.split} split, scenes {args.scenes}, "
          f"seed {args.seed}, max replans {args.max_replans}\n")
    print("| tasks | carried out without failure | failed geometrically | reached the goal "
          "after a failure | replans used (median, max) | median CPU s per failing task |")
    print("| --- | --- | --- | --- | --- | --- |")
    replans = [r["run"].replans for r in recovered]
    used = f"{statistics.median(replans):g}, {max(replans)}" if replans else "-"
    cpu = f"{statistics.median(r['cpu'] for r in failing):.0f}" if failing else "-"
    print(f"| {len(rows)} | {clean} | {len(failing)} | {len(recovered)} | {used} | {cpu} |")
    stopped = [r for r in failing if r not in recovered]
    if stopped:
        why: collections.Counter = collections.Counter()
        for r in stopped:
            last = r["failed"][-1]
            reason = r["run"].stop_reason if r["agrees"] else "disagreement"
            why[(reason.split(":")[0], last.kind, verb(last.action))] += 1
        print("\n| stopped: reason | last failure kind | last failing verb | tasks |")
        print("| --- | --- | --- | --- |")
        for (reason, kind, v), n in why.most_common():
            print(f"| {reason} | {kind} | {v} | {n} |")
    retried = worked = 0  # a failed attempt whose next attempt was the same action
    for r in failing:
        steps = r["run"].steps
        for a, b in zip(steps, steps[1:], strict=False):
            if not a.ok and b.action == a.action:
                retried += 1
                worked += b.ok
    print(f"\nRetries with fresh samples: {retried}, of which {worked} succeeded.")
    kinds = collections.Counter((s.kind, verb(s.action)) for r in failing for s in r["failed"])
    if kinds:
        print("\n| failed attempts: kind | verb | attempts |\n| --- | --- | --- |")
        for (kind, v), n in kinds.most_common():
            print(f"| {kind} | {v} | {n} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
