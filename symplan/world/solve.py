"""One household task, planned with full observability: the oracle plan.

This is what ``symplan solve household GOAL --scene N --seed S`` runs, and what the expert uses
as its reference plan. The plan is replayed through the simulator before it is returned, so a
planner bug can never hand out a plan the world would refuse.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from symplan.errors import ExitCode, InputError, MissingFileError, SymplanError
from symplan.pddl.model import Problem
from symplan.planners.result import SearchResult
from symplan.world.datafiles import HOUSEHOLD_DIR
from symplan.world.goals import Goal, parse_goal
from symplan.world.simulator import HouseholdWorld, InfeasibleAction
from symplan.world.state import WorldState
from symplan.world.tasks import HouseholdTask, TaskSampler, load_tasks

DEFAULT_SCENE = 1


class PlanReplayError(SymplanError):
    """A planner returned a plan that the simulator does not accept: a bug, not bad input."""

    exit_code = ExitCode.INTERNAL_ERROR


def resolve_task(task: str | Path | HouseholdTask, scene: int | str | None = None,
                 seed: int = 0, mode: str = "normal", objects: int | None = None
                 ) -> HouseholdTask:
    """A task from goal text (with ``scene``, ``seed``, ``mode``, ``objects``) or a task file.

    A task file fixes its own layout, seed and mode; a ``scene`` given here overrides its layout.
    """
    if isinstance(task, HouseholdTask):
        return task
    text = str(task)
    path = Path(text)
    looks_like_file = text.endswith((".json", ".jsonl")) or (path.is_file() and "(" not in text)
    if looks_like_file:
        tasks = load_tasks(path)
        if len(tasks) != 1:
            raise InputError(f"expected one task, found {len(tasks)}", file=str(path))
        found = tasks[0]
        if scene is not None:
            found = HouseholdTask(_scene_index(scene), found.seed, found.goal, found.mode,
                                  found.objects, found.split)
        return found
    parse_goal(text)
    return HouseholdTask(_scene_index(scene) if scene is not None else DEFAULT_SCENE, seed,
                         text, mode, objects)


def _scene_index(scene: int | str) -> int | str:
    """A layout index, or the path of a layout file (a scene outside ``scenes/``)."""
    if isinstance(scene, int) or str(scene).strip().isdigit():
        return int(scene)
    if not Path(scene).is_file():
        raise MissingFileError(scene, "is neither a scene index nor a layout file")
    return str(scene)


def household_problem(task: HouseholdTask, root: str | Path = HOUSEHOLD_DIR,
                      sampler: TaskSampler | None = None, prune: bool = False
                      ) -> tuple[Problem, HouseholdWorld, WorldState, Goal]:
    """The planning problem a task stands for, with the world, initial state and goal."""
    sampler = sampler or TaskSampler(root)
    world, state, goal = sampler.initial_state(task)
    problem = world.to_problem(state, goal, name=f"household-s{task.scene}-seed{task.seed}",
                               prune=prune)
    problem.meta.update({"seed": task.seed, "mode": task.mode, "objects": len(state.items)})
    return problem, world, state, goal


HOUSEHOLD_PLANS = 8  # binding choices the regression planner solves for a household goal


def solve_household(task: str | Path | HouseholdTask, scene: int | str | None = None,
                    seed: int = 0, planner: str = "regression", time_limit: float | None = None,
                    mode: str = "normal", objects: int | None = None,
                    root: str | Path = HOUSEHOLD_DIR, prune: bool = True,
                    **planner_options: Any) -> tuple[Problem, SearchResult]:
    """Plan for a household goal (text or task file) on a layout and placement seed.

    ``prune`` (default) plans on the objects the goal can need only (see
    ``HouseholdWorld.relevant_objects``): the same solvability, far less grounding. The plan is
    replayed in the simulator before it is returned. The regression planner keeps the
    shortest of its plans for the ``HOUSEHOLD_PLANS`` cheapest goal bindings (``plans``).
    """
    from symplan.planners import get_planner

    resolved = resolve_task(task, scene, seed, mode, objects)
    problem, world, state, goal = household_problem(resolved, root, prune=prune)
    if planner == "regression":
        # One plan from each of the HOUSEHOLD_PLANS cheapest goal bindings, the shortest kept:
        # the searches cost milliseconds next to grounding, and they shorten the plans.
        planner_options.setdefault("plans", HOUSEHOLD_PLANS)
    result = get_planner(planner, **planner_options).solve(problem, time_limit=time_limit)
    if result.solved:
        replay_plan(world, state, goal, result.plan)
    return problem, result


def replay_plan(world: HouseholdWorld, state: WorldState, goal: Goal, plan: list[str]
                ) -> WorldState:
    """Execute ``plan`` in the simulator; the final state, which must satisfy ``goal``."""
    for step, action in enumerate(plan, 1):
        try:
            state = world.apply(state, action)
        except InfeasibleAction as err:
            raise PlanReplayError(f"plan step {step} {err.action} fails in the simulator: "
                                  f"{err.reason}") from None
    if not world.is_goal(state, goal):
        raise PlanReplayError(f"the plan ends in a state that does not satisfy {goal}")
    return state
