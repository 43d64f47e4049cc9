"""Household planning with full observability: symplan against Fast Downward and pyperplan.

Instances: for N in ``--objects`` placed items and K in ``--predicates`` goal predicates,
``--instances`` tasks on the seven layouts (normal placement, placement seeds outside every
split's range), each goal K distinct predicates of the LID training pool with multiplicities
1-3, so nearly every goal has counting parts. Each task is exported once as the whole scene in
plain PDDL, counting goals lowered to existentials (``symplan export household``), and every
planner reads those files:

- ``symplan``: ``symplan solve DOMAIN PROBLEM`` (regression planner) on the exported files;
- ``household``: ``symplan solve household TASK.json``, symplan's own pipeline from the task:
  the problem built in Python with the household relevance pruning (same solvability), no PDDL
  text; its plans are checked against the same full PDDL problem;
- ``fd``: Fast Downward ``--alias lama-first`` on the exported files;
- ``pyperplan``: pyperplan ``gbf`` + ``hff``. pyperplan reads neither existential goals nor
  negative preconditions, so it gets the same task compiled to STRIPS: every action also needs
  ``(acting)``, a ``finish`` action ends acting, and one ``achieve-i`` action per counting goal
  (parameters: N variables of the class, pairwise ``distinct`` static facts) adds ``(done-i)``,
  which replaces the counting goal. Its plan minus those bookkeeping actions is validated on the
  original problem, and its length is counted without them.
- ``fd-strips``: Fast Downward lama-first on that STRIPS compilation. Its translator grounds
  the lowered existential goal as one axiom over every combination of candidate objects, which
  at N=200 alone can exceed the time limit; this row shows FD without that cost.

Every run is a subprocess timed end to end (``peers.py``); solved instances run ``--repeats``
times and the median counts. Plans are validated with ``symplan.validate``. The table gives per
(N, K) each planner's coverage, median end-to-end time and median plan length over the instances
every planner solved, and the ratio of symplan's median time to lama-first's over the instances
both solved, with the share of those where symplan's plan is no longer than lama-first's.

    python benchmarks/household_planning.py --quick
    nice python benchmarks/household_planning.py --instances 5 --repeats 3 --time-limit 120 \\
        --results bench-household.json --out bench-household.md

``--results`` keeps every finished run (rewritten atomically); rerun with the same file to resume.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import peers

from symplan.atomic import write_text_atomic  # noqa: E402

if importlib.util.find_spec("symplan") is None:  # run from a checkout without `pip install -e`
    sys.path.insert(0, str(peers.REPO_ROOT))

from symplan.commands.export import export_texts, write_pair  # noqa: E402
from symplan.pddl import load_domain, load_problem, write_domain, write_problem  # noqa: E402
from symplan.pddl.model import (  # noqa: E402
    Action,
    Atom,
    CountGoal,
    Literal,
    Predicate,
    Problem,
    TypedName,
)
from symplan.validate import validate_plan  # noqa: E402
from symplan.world import HouseholdTask, TaskSampler, save_tasks, scene_indices  # noqa: E402

PLANNERS = ("symplan", "household", "fd", "fd-strips", "pyperplan")
LABELS = {"symplan": "symplan regression (PDDL)", "household": "symplan household pipeline",
          "fd": "FD lama-first", "fd-strips": "FD lama-first (STRIPS compile)",
          "pyperplan": "pyperplan gbf+hff"}
SEED_BASE = 5_000_000  # placement seeds beyond every split's range
QUICK = {"objects": [10, 50], "predicates": [2, 5], "instances": 2, "repeats": 1,
         "time_limit": 30.0}


def make_instances(objects: list[int], predicates: list[int], instances: int, seed: int,
                   folder: Path) -> list[dict]:
    """Sample the tasks and export each to ``folder/N{n}-K{k}-{r}/``; return their descriptions."""
    sampler = TaskSampler()
    pool = sampler.pools["train"]
    scenes = scene_indices()
    found = []
    for n in objects:
        for k in predicates:
            for r in range(instances):
                scene = scenes[r % len(scenes)]
                placement = SEED_BASE + 1000 * seed + 100 * k + r
                world = sampler.world(scene)
                state = world.initial_state(placement, "normal", n)
                goal = sampler.sample_goal(world, state, pool, (k, k), (1, 3),
                                           np.random.default_rng([seed, n, k, r]))
                task = HouseholdTask(scene, placement, str(goal), "normal", n)
                where = folder / f"N{n}-K{k}-{r}"
                if not (where / "strips" / "problem.pddl").is_file():
                    problem = world.to_problem(state, goal, name=f"household-n{n}-k{k}-{r}")
                    write_pair(where, *export_texts(problem))
                    write_pair(where / "strips", *strips_compile(problem))
                    save_tasks(where / "task.json", [task])
                found.append({"id": where.name, "n": n, "k": k, "dir": str(where),
                              "goal": str(goal), "scene": scene, "seed": placement})
    return found


def strips_compile(problem: Problem) -> tuple[str, str]:
    """The task in plain STRIPS for pyperplan (see the module docstring)."""
    domain = problem.domain
    acting, finished = Atom("acting"), Atom("finished")
    actions = [replace(a, precondition=(*a.precondition, Literal(acting)))
               for a in domain.actions]
    actions.append(Action("finish", (), (Literal(acting),), (finished,), (acting,)))
    predicates = [*domain.predicates, Predicate("acting"), Predicate("finished"),
                  Predicate("distinct", (TypedName("?a", "item"), TypedName("?b", "item")))]
    goal: list = []
    distinct_classes = set()
    for i, item in enumerate(problem.goal):
        if not isinstance(item, CountGoal):
            goal.append(item)
            continue
        names = [f"?x{j}" for j in range(1, item.count + 1)]
        pre = [Literal(finished)]
        for name in names:
            for lit in item.body:
                args = tuple(name if a == item.variable.name else a for a in lit.atom.args)
                pre.append(Literal(Atom(lit.atom.predicate, args), lit.positive))
        for a_i, a in enumerate(names):
            for b in names[a_i + 1:]:
                pre.append(Literal(Atom("distinct", (a, b))))
        if item.count > 1:
            distinct_classes.add(item.variable.type)
        done = f"done-{i}"
        predicates.append(Predicate(done))
        actions.append(Action(f"achieve-{i}", tuple(TypedName(n, item.variable.type)
                                                    for n in names),
                              tuple(pre), (Atom(done),), ()))
        goal.append(Literal(Atom(done)))
    members = {}
    for obj in problem.objects:
        if obj.type in distinct_classes:
            members.setdefault(obj.type, []).append(obj.name)
    distinct = [Atom("distinct", (a, b)) for group in members.values() for a in group
                for b in group if a != b]
    # Objects the achieve actions name (the goal targets) must be domain constants.
    named = {a for act in actions[len(domain.actions) + 1:] for lit in act.precondition
             for a in lit.atom.args if not a.startswith("?")}
    constants = tuple(o for o in problem.objects if o.name in named)
    new_domain = replace(domain, requirements=(":strips", ":typing"),
                         constants=(*domain.constants, *constants),
                         predicates=tuple(predicates), actions=tuple(actions))
    new_problem = replace(problem, domain=new_domain,
                          objects=tuple(o for o in problem.objects if o.name not in named),
                          init=(*problem.init, acting, *distinct), goal=tuple(goal),
                          meta=dict(problem.meta))
    return write_domain(new_domain), write_problem(new_problem)


def run_planner(planner: str, instance: dict, limits: peers.Limits) -> peers.Run:
    where = Path(instance["dir"])
    domain, problem = where / "domain.pddl", where / "problem.pddl"
    if planner == "symplan":
        return peers.run_symplan(domain, problem, "regression", None, limits)
    if planner == "fd":
        return peers.run_fast_downward(domain, problem, limits, "lama-first")
    if planner in ("pyperplan", "fd-strips"):
        strips = (where / "strips" / "domain.pddl", where / "strips" / "problem.pddl")
        if planner == "pyperplan":
            run = peers.run_pyperplan(*strips, limits, "gbf", "hff")
        else:
            run = peers.run_fast_downward(*strips, limits, "lama-first")
        if run.plan is not None:
            run.plan = [a for a in run.plan if not a.startswith(("(finish", "(achieve-"))]
        return run
    with tempfile.TemporaryDirectory(prefix="symplan-bench-household-") as tmp:
        cmd = [sys.executable, "-m", "symplan", "solve", "household",
               str((where / "task.json").resolve()), "--time-limit",
               f"{limits.wall_seconds:g}", "--plan-file", "plan.txt"]
        finished = peers.run_command(cmd, Path(tmp), limits, env=peers._symplan_env(None))
        return peers._outcome("symplan-household", finished, peers._SYMPLAN_EXIT,
                              Path(tmp) / "plan.txt")


def measure(planner: str, instance: dict, args: argparse.Namespace, problem: Problem) -> dict:
    """Run ``planner`` up to ``--repeats`` times; the median wall and CPU seconds of the runs
    (a failed repeat of a solved instance counts as the limit)."""
    times, cpus, run = [], [], None
    limits = peers.Limits(args.time_limit, args.memory_limit, clock=args.clock)
    for attempt in range(args.repeats):
        current = run_planner(planner, instance, limits)
        if attempt == 0:
            run = current
        if not current.solved:
            if attempt == 0:
                break
            times.append(limits.wall_seconds)
            cpus.append(args.time_limit)
        else:
            times.append(current.wall_time)
            cpus.append(current.cpu_time if current.cpu_time is not None else current.wall_time)
    assert run is not None
    valid = None
    if run.solved and not args.no_validate:
        valid = validate_plan(problem, run.plan).valid
    return {"status": run.status if valid is not False else "invalid",
            "time": statistics.median(times) if times else run.wall_time,
            "cpu": statistics.median(cpus) if cpus else run.cpu_time,
            "runs": len(times), "length": run.length, "detail": run.detail}


def _save(path: Path, results: dict) -> None:
    write_text_atomic(path, json.dumps(results, indent=1))


def table(instances: list[dict], results: dict, planners: list[str]) -> str:
    """One row per (N, K). Medians are over the instances every planner solved; where there are
    none, over each planner's own solved instances, marked ``*``. Ratios pair a symplan row
    with an FD row over the instances both solved: median CPU (and wall) seconds of the one
    over the other, and how many of those plans are no longer than FD's."""
    cells = sorted({(i["n"], i["k"]) for i in instances})
    pairs = [(m, f) for m in ("symplan", "household") for f in ("fd", "fd-strips")
             if m in planners and f in planners]
    head = ["N", "K"]
    for p in planners:
        head += [f"{LABELS[p]} solved", "median CPU s", "median wall s", "median len"]
    for mine, fd in pairs:
        head += [f"{mine} / {fd} CPU (wall)", f"{mine} len <= {fd}"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for n, k in cells:
        group = [i for i in instances if (i["n"], i["k"]) == (n, k)]
        got = {p: {i["id"]: results.get(f"{i['id']}/{p}") for i in group} for p in planners}
        solved = {p: {i for i, r in got[p].items() if r and r["status"] == "solved"}
                  for p in planners}
        common = set.intersection(*solved.values())
        row = [str(n), str(k)]
        for p in planners:
            over, mark = (common, "") if common else (solved[p], "*")
            t = [got[p][i]["time"] for i in over]
            c = [got[p][i].get("cpu", got[p][i]["time"]) for i in over]
            ln = [got[p][i]["length"] for i in over]
            row += [f"{len(solved[p])}/{len(group)}",
                    f"{statistics.median(c):.2f}{mark}" if c else "-",
                    f"{statistics.median(t):.2f}{mark}" if t else "-",
                    f"{statistics.median(ln):g}{mark}" if ln else "-"]
        for mine, fd in pairs:
            both = solved[mine] & solved[fd]
            if not both:
                row += ["-", "-"]
                continue

            mine_cpu = [got[mine][i].get("cpu") or got[mine][i]["time"] for i in both]
            fd_cpu = [got[fd][i].get("cpu") or got[fd][i]["time"] for i in both]
            cpu_ratio = statistics.median(mine_cpu) / statistics.median(fd_cpu)
            wall_ratio = statistics.median(got[mine][i]["time"] for i in both) / \
                statistics.median(got[fd][i]["time"] for i in both)
            no_longer = sum(got[mine][i]["length"] <= got[fd][i]["length"] for i in both)
            row += [f"{cpu_ratio:.3f} ({wall_ratio:.3f}) n={len(both)}",
                    f"{no_longer}/{len(both)}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", type=int, nargs="+", default=[10, 50, 200])
    ap.add_argument("--predicates", type=int, nargs="+", default=[2, 5, 10])
    ap.add_argument("--instances", type=int, default=5, help="tasks per (N, K) cell")
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--time-limit", type=float, default=120.0)
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="what --time-limit limits: wall seconds, or CPU seconds of the planner "
                         "and its children (robust to a loaded machine)")
    ap.add_argument("--memory-limit", type=int, default=peers.DEFAULT_MEMORY_LIMIT_MB)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work-dir", type=Path, default=None,
                    help="where the exported PDDL goes (default: a temporary folder)")
    ap.add_argument("--results", type=Path, default=None, help="JSON file to keep/resume runs")
    ap.add_argument("--out", type=Path, default=None, help="also write the table here")
    ap.add_argument("--no-validate", action="store_true")
    ap.add_argument("--quick", action="store_true", help="N 10 50, K 2 5, 2 instances, 1 run")
    args = ap.parse_args(argv)
    if args.quick:
        for key, value in QUICK.items():
            setattr(args, key, value)
    peers.precompile_symplan()
    results = json.loads(args.results.read_text()) if args.results and args.results.is_file() \
        else {}
    with tempfile.TemporaryDirectory(prefix="symplan-household-bench-") as tmp:
        folder = args.work_dir or Path(tmp)
        instances = make_instances(args.objects, args.predicates, args.instances, args.seed,
                                   folder)
        for inst in instances:
            where = Path(inst["dir"])
            problem = load_problem(where / "problem.pddl", load_domain(where / "domain.pddl"))
            for planner in args.planners:
                key = f"{inst['id']}/{planner}"
                if key in results:
                    continue
                results[key] = measure(planner, inst, args, problem)
                r = results[key]
                print(f"{key}: {r['status']} cpu {r['cpu'] or 0:.2f}s wall {r['time']:.2f}s "
                      f"len {r['length']} {r['detail']}",
                      file=sys.stderr)
                if args.results:
                    _save(args.results, results)
        text = table(instances, results, args.planners)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
