"""``symplan solve DOMAIN TASK``: plan for a PDDL problem or a household goal and print the plan."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from symplan.atomic import write_text_atomic
from symplan.errors import ExitCode
from symplan.planners.result import SearchResult, Status

EXIT_CODES_HELP = """exit codes:
  0   solved (plan printed)
  10  unsolvable: the goal is not even relaxed-reachable
  11  unsolvable: the search exhausted the reachable space
  12  search gave up without a proof (incomplete search)
  23  time limit reached
  30  internal error
  31  input error in a PDDL, task or scene file (file:line:column: what was expected)
  34  unsupported PDDL feature
  36  usage error or missing file, or --ground without the geometry extra

with --ground (household only): the plan is carried out by the robot in the PyBullet scene,
one line per action ("ok", or "FAILED" with the failure kind and reason), then the plan
actually carried out. After a geometric failure the action is retried once with fresh samples
or excluded, and the planner replans around it (another item, hand, destination or route;
put the item down and grasp it anew; clear a full shelf). Exit codes with --ground:
  0   the goal holds in the scene (--plan-file gets the actions actually carried out)
  1   the goal was not reached: the replanning could not get around the geometry
  11  the task has no symbolic plan (as without --ground)
  31  the scene cannot be built solid (an item fits nowhere)
"""

STATUS_EXIT = {
    Status.SOLVED: ExitCode.SOLVED,
    Status.UNSOLVABLE: ExitCode.UNSOLVABLE,
    Status.EXHAUSTED: ExitCode.EXHAUSTED,
    Status.TIMEOUT: ExitCode.OUT_OF_TIME,
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "solve",
        help="solve a PDDL problem, or a household goal",
        description="Solve TASK in DOMAIN. DOMAIN is a PDDL domain file or the name of a shipped "
        "domain (e.g. 'blocks', 'household'). TASK is a PDDL problem file; for the household "
        "domain it may also be a goal string such as 'INSIDE(plate, dishwasher):2; "
        "CLOSE(dishwasher)' or a task file.",
        epilog=EXIT_CODES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("domain", help="PDDL domain file or shipped domain name")
    p.add_argument("task", help="PDDL problem file (household: goal string or task file)")
    p.add_argument("--planner", default="regression",
                   choices=("regression", "gbfs", "astar", "wastar"))
    p.add_argument("--heuristic", default=None, choices=("ff", "add", "max"),
                   help="heuristic (default: add for regression, ff for gbfs/wastar, "
                   "max for astar)")
    p.add_argument("--weight", type=float, default=None, help="weight for weighted A* modes")
    p.add_argument("--time-limit", type=float, default=None, metavar="SECONDS")
    p.add_argument("--plan-file", type=Path, default=None, help="also write the plan to this file")
    p.add_argument("--json", action="store_true", help="print plan and statistics as JSON")
    p.add_argument("--scene", default=None, help="household: scene index or file")
    p.add_argument("--seed", type=int, default=0, help="household: placement seed")
    p.add_argument("--ground", action="store_true",
                   help="household: carry the plan out with the robot in the PyBullet scene, "
                   "replanning after geometric failures (needs the geometry extra)")
    p.add_argument("--motion-seed", type=int, default=0,
                   help="--ground: seed of the geometric sampling (IK, motions, spots)")
    p.add_argument("--max-replans", type=int, default=10,
                   help="--ground: replans after geometric failures before giving up (10)")
    p.add_argument("--gui", action="store_true", help="--ground: show the PyBullet GUI")
    p.set_defaults(run=run)


def planner_options(args: argparse.Namespace) -> dict:
    options: dict = {}
    if args.heuristic is not None:
        options["heuristic"] = args.heuristic
    if args.weight is not None:
        options["weight"] = args.weight
    return options


def format_plan(result: SearchResult) -> str:
    """Fast Downward's plan format: one ``(action args)`` per line and a cost comment."""
    lines = list(result.plan)
    lines.append(f"; cost = {result.cost} (unit cost)")
    return "\n".join(lines) + "\n"


def _solve_pddl(args: argparse.Namespace) -> SearchResult:
    from symplan.pddl import load_problem, resolve_domain
    from symplan.planners import get_planner

    domain = resolve_domain(args.domain)
    problem = load_problem(Path(args.task), domain)  # a missing file is a MissingFileError (36)
    planner = get_planner(args.planner, **planner_options(args))
    return planner.solve(problem, time_limit=args.time_limit)


def _solve_household(args: argparse.Namespace) -> SearchResult:
    from symplan.world import solve_household

    _, result = solve_household(args.task, scene=args.scene, seed=args.seed, planner=args.planner,
                                time_limit=args.time_limit, **planner_options(args))
    return result


def run(args: argparse.Namespace) -> int:
    if args.ground:
        return _run_grounded(args)
    if args.domain == "household":
        result = _solve_household(args)
    else:
        result = _solve_pddl(args)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    elif result.solved:
        sys.stdout.write(format_plan(result))
    else:
        print(f"no plan: {result.status.value}", file=sys.stderr)
        for reason in result.relaxed_proof:
            print(f"  {reason}", file=sys.stderr)
    if result.solved and args.plan_file is not None:
        write_text_atomic(args.plan_file, format_plan(result))
    if result.relaxed_proof:
        return int(ExitCode.UNSOLVABLE_RELAXED)
    return int(STATUS_EXIT[result.status])


# ------------------------------------------------------------------------------ --ground


def _run_grounded(args: argparse.Namespace) -> int:
    """Plan, then carry the plan out in the scene; the geometry is imported only here."""
    from symplan.errors import UsageError

    if args.domain != "household":
        raise UsageError("--ground needs the household domain", file="<command line>")
    if args.max_replans < 0:
        raise UsageError("--max-replans must be at least 0", file="<command line>")
    try:
        from symplan.geometry.executor import GroundedExecutor
        from symplan.geometry.grounded_expert import solve_grounded
    except ModuleNotFoundError as err:
        print(f"symplan: error: --ground needs the geometry extra "
              f"(pip install 'symplan[geometry]'): {err}", file=sys.stderr)
        return int(ExitCode.USAGE_ERROR)
    from symplan.planners import get_planner
    from symplan.world.solve import household_problem, replay_plan, resolve_task

    task = resolve_task(args.task, args.scene, args.seed)
    problem, world, state, goal = household_problem(task, prune=True)
    options = planner_options(args)
    result = get_planner(args.planner, **options).solve(problem, time_limit=args.time_limit)
    if not result.solved:
        if args.json:
            print(json.dumps(result.as_dict(), indent=2))
        print(f"no plan: {result.status.value}", file=sys.stderr)
        if result.relaxed_proof:
            return int(ExitCode.UNSOLVABLE_RELAXED)
        return int(STATUS_EXIT[result.status])
    replay_plan(world, state, goal, list(result.plan))
    out = sys.stdout if not args.json else sys.stderr  # JSON alone on stdout

    def on_step(step, decision) -> None:
        if step.ok:
            print(f"ok      {step.action}  ({step.planning_time:.2f} s planning)", file=out,
                  flush=True)
            return
        then = {"retry": "retrying with new samples", "exclude": "replanning around it",
                None: "stopping"}[decision]
        print(f"FAILED  {step.action}  {step.kind}: {step.reason}; {then}", file=out,
              flush=True)

    def on_replan(recovery) -> None:
        text = recovery.describe() if recovery is not None else "no plan around the failures"
        print(f"  replanned: {text}", file=out, flush=True)

    print(f"; plan of {len(result.plan)} actions, carried out in scene {task.scene}", file=out,
          flush=True)
    with GroundedExecutor(world, state, seed=args.motion_seed, gui=args.gui) as executor:
        run = solve_grounded(world, state, goal, result.plan, executor, planner=args.planner,
                             max_replans=args.max_replans, time_limit=args.time_limit,
                             on_step=on_step, on_replan=on_replan, **options)
    executed = SearchResult(status=Status.SOLVED, plan=list(run.executed),
                            cost=len(run.executed)) if run.success else None
    if args.json:
        data = result.as_dict()
        data["grounded"] = {
            "success": run.success, "stop_reason": run.stop_reason, "replans": run.replans,
            "failures": run.failures, "executed_plan": list(run.executed),
            "wall_time": round(run.wall_time, 3),
            "exclusions": [str(e) for e in run.constraints.exclusions],
            "steps": [{"action": s.action, "ok": s.ok, "kind": s.kind, "reason": s.reason,
                       "planning_time": round(s.planning_time, 4)} for s in run.steps],
        }
        print(json.dumps(data, indent=2))
    if run.success:
        print(f"; goal reached in the scene: {len(run.executed)} actions, {run.failures} "
              f"geometric failure(s), {run.replans} replan(s), {run.wall_time:.1f} s", file=out)
        if not args.json:
            sys.stdout.write(format_plan(executed))
        if args.plan_file is not None:
            write_text_atomic(args.plan_file, format_plan(executed))
        return int(ExitCode.SOLVED)
    print(f"symplan: the goal was not reached in the scene ({run.stop_reason}) after "
          f"{len(run.executed)} actions and {run.replans} replan(s)", file=sys.stderr)
    return int(ExitCode.INVALID_PLAN)
