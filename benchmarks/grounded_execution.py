"""Grounded execution of oracle plans: how many normal-split plans the robot carries out.

    python benchmarks/grounded_execution.py [--tasks 21] [--scenes 1,2,3] [--seed 0]
                                            [--split normal] [--details] [--only 3,5]

Tasks are sampled with ``TaskSampler.task_for(split, scene, seed)`` round-robin over the
scenes, with placement seeds drawn from the split's seed range by a seeded generator. Each
task's oracle plan (``oracle_plan``: planned the way the expert plans, with every
item's place known) is carried out by
``execute_grounded`` in a fresh scene without any symbolic replanning. A plan is "carried
out" when every action succeeds and the symbolic state agrees with the geometry after every
step (``GroundedStep.disagreements`` empty).

Prints one row per task (``--details``), the fraction carried out, seconds per plan and per
action (wall and process CPU), and the failures tabulated by kind and by the verb of the
failing action. With ``--details`` each failure also lists every distinct reason its attempts
gave (``GroundedStep.reasons``: each stance, torso height and grasp that was tried), grasp
labels folded together, most frequent first, and a last table counts those reasons over all
failing plans (instances folded into their classes: "wineglass", "cabinet").
"""

from __future__ import annotations

import argparse
import collections
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from symplan.geometry.executor import execute_grounded  # noqa: E402
from symplan.world import TaskSampler  # noqa: E402
from symplan.world.expert import oracle_plan  # noqa: E402


def sample_tasks(sampler: TaskSampler, split: str, scenes: list[int], count: int, seed: int):
    """``count`` tasks of ``split``, round-robin over ``scenes``, placement seeds from the
    split's seed range drawn by ``seed``."""
    s = sampler.split(split)
    rng = np.random.default_rng(seed)
    lo, hi = s.seeds
    return [sampler.task_for(split, scenes[k % len(scenes)], int(rng.integers(lo, hi)))
            for k in range(count)]


def run_task(sampler: TaskSampler, task, seed: int):
    world, state, goal = sampler.initial_state(task)
    oracle = oracle_plan(world, state, goal)
    if not oracle.solved:
        return None
    c0 = time.process_time()
    run = execute_grounded(world, state, oracle.plan, seed=seed)
    cpu = time.process_time() - c0
    disagree = next((s for s in run.steps if s.disagreements), None)
    return run, cpu, disagree, len(oracle.plan)


def distinct_reasons(reasons: list[str]) -> list[tuple[str, int]]:
    """The reasons with grasp labels and numbers folded ("no inverse kinematics for a
    side1~ grasp of wineglass_3" -> "... for a grasp of wineglass_3"), counted, most
    frequent first."""
    folded = [re.sub(r"\d+\.\d+", "N", re.sub(r"for an? \S+ grasp", "for a grasp", r))
              for r in reasons]
    return collections.Counter(folded).most_common()


def add_task_arguments(ap: argparse.ArgumentParser) -> None:
    """The options that choose the benchmark's tasks (shared with grounded_recovery.py)."""
    ap.add_argument("--tasks", type=int, default=21)
    ap.add_argument("--scenes", default="1,2,3")
    ap.add_argument("--split", default="normal")
    ap.add_argument("--seed", type=int, default=0)


def tasks_from_arguments(args: argparse.Namespace):
    """The sampler and the tasks ``add_task_arguments``' options name."""
    scenes = [int(s) for s in args.scenes.split(",")]
    sampler = TaskSampler()
    return sampler, sample_tasks(sampler, args.split, scenes, args.tasks, args.seed)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_task_arguments(ap)
    ap.add_argument("--details", action="store_true", help="one row per task")
    ap.add_argument("--only", default="", help="task numbers to run (0-based), e.g. 3,5")
    args = ap.parse_args(argv)
    sampler, tasks = tasks_from_arguments(args)
    only = {int(k) for k in args.only.split(",") if k.strip()}

    done = plans = actions = 0
    walls, cpus = [], []
    kinds: collections.Counter = collections.Counter()
    verbs: collections.Counter = collections.Counter()
    reasons: list[str] = []
    all_reasons: collections.Counter = collections.Counter()
    if args.details:
        print("| task | scene | seed | plan length | carried out | actions done | wall s | "
              "failure |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for k, task in enumerate(tasks):
        if only and k not in only:
            continue
        out = run_task(sampler, task, seed=k)
        if out is None:
            continue
        run, cpu, disagree, length = out
        plans += 1
        walls.append(run.wall_time)
        cpus.append(cpu)
        ok_steps = sum(s.ok for s in run.steps)
        actions += ok_steps
        failure = run.failure
        what = ""
        if failure is not None:
            kinds[failure.kind] += 1
            verbs[failure.action.strip("()").split()[0]] += 1
            what = f"{failure.action}: [{failure.kind}] {failure.reason}"
            counted = distinct_reasons(failure.reasons or [failure.reason])
            for text, _n in counted:
                all_reasons[re.sub(r"\b([a-z]+)_\d+\b", r"\1", text)] += 1
            if args.details and len(counted) > 1:
                what += " (all reasons: " + "; ".join(
                    f"{text} x{n}" if n > 1 else text for text, n in counted) + ")"
        elif disagree is not None:
            kinds["disagreement"] += 1
            verbs[disagree.action.strip("()").split()[0]] += 1
            what = f"{disagree.action}: [disagreement] {'; '.join(disagree.disagreements)}"
        else:
            done += 1
        if what:
            reasons.append(f"scene {task.scene} seed {task.seed}: {what}")
        if args.details:
            done_mark = "yes" if not what else "no"
            print(f"| {k} | {task.scene} | {task.seed} | {length} | {done_mark} | "
                  f"{ok_steps} | {run.wall_time:.1f} | {what} |", flush=True)

    print(f"\n## Grounded execution of oracle plans, {args.split} split, scenes {args.scenes}, "
          f"seed {args.seed}\n")
    print("| plans | carried out | fraction | actions carried out | median s per plan (wall) | "
          "median s per plan (CPU) | CPU s per action |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    if plans:
        print(f"| {plans} | {done} | {done / plans:.0%} | {actions} | "
              f"{statistics.median(walls):.1f} | {statistics.median(cpus):.1f} | "
              f"{sum(cpus) / max(actions, 1):.2f} |")
    if kinds:
        print("\n| failure kind | plans |\n| --- | --- |")
        for kind, n in kinds.most_common():
            print(f"| {kind} | {n} |")
        print("\n| failing action | plans |\n| --- | --- |")
        for verb, n in verbs.most_common():
            print(f"| {verb} | {n} |")
        print("\nFailures:")
        for r in reasons:
            print(f"- {r}")
        if args.details:
            print("\n| reason (any attempt of a failing action) | plans |\n| --- | --- |")
            for text, n in all_reasons.most_common():
                print(f"| {text} | {n} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
