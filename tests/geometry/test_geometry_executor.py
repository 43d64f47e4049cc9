"""Grounded execution: an oracle plan carried out by the robot, the symbolic state agreeing
with the geometry after every step; failures reported with a reason and nothing moved."""

from __future__ import annotations

import json

import numpy as np

from symplan.geometry.executor import GroundedExecutor, check_agreement, execute_grounded
from symplan.planners import get_planner
from symplan.world import parse_goal
from symplan.world.solve import household_problem, resolve_task
from symplan.world.state import WorldState


def _oracle(goal: str, scene: int, seed: int):
    task = resolve_task(goal, scene=scene, seed=seed)
    problem, world, state, _ = household_problem(task)
    result = get_planner("regression").solve(problem)
    assert result.solved
    return world, state, result.plan


def test_oracle_plan_is_carried_out_and_state_agrees_with_geometry():
    world, state, plan = _oracle("ON(milk, kitchentable)", 1, 7)
    seen = []
    run = execute_grounded(world, state, plan, seed=0, render_size=24,
                           progress=lambda done, total: seen.append((done, total)))
    failure = run.failure
    assert run.success, f"{failure.action}: {failure.reason}" if failure else ""
    assert seen[-1] == (len(plan), len(plan))
    assert world.is_goal(run.final_state, parse_goal("ON(milk, kitchentable)"))
    for step in run.steps:
        assert step.disagreements == [], (step.action, step.disagreements)
        assert step.frames and step.frames[0]["rgb"].shape == (24, 24, 3)
        assert step.frames[0]["depth"].dtype == np.float32
        json.dumps(step.to_dict())  # everything serialises
    walks = [s for s in run.steps if s.action.startswith("(walk")]
    assert all(len(s.base_path) >= 1 for s in walks)
    grab = next(s for s in run.steps if s.action.startswith("(grab"))
    assert grab.arm_paths and grab.arm_trajectory().shape[1] == 8
    milk = run.steps[-1].object_poses["milk_1"]
    table = world.scene.piece("kitchentable_1")
    assert milk[2] > table.center[2] + table.size[2] / 2  # resting on the table top


def test_failures_are_reported_and_nothing_moves(world1):
    state = world1.initial_state(seed=3)
    with GroundedExecutor(world1, state, seed=0) as ex:
        before = ex.object_poses()
        base = ex.robot.base.copy()
        # Symbolically impossible: the agent is not at the fridge.
        step, after = ex.step(state, "(open fridge_1)")
        assert not step.ok and step.kind == "symbolic" and "walk to fridge_1" in step.reason
        assert after is state and ex.object_poses() == before
        assert np.array_equal(ex.robot.base, base)
        assert check_agreement(ex.geo, ex.robot, world1, state) == []


def test_geometric_failure_no_space(world1):
    """Putting a pillow into the microwave is fine symbolically but it does not fit."""
    base = world1.initial_state(seed=3)
    pillow = next(i for i, c in base.items if c == "pillow")
    holder = base.holder_of(pillow)
    facts = set(base.facts)
    facts -= {f for f in facts if f[0] in ("in", "on", "inside") and f[1] == pillow}
    facts -= {("free", "right"), ("agent-at", base.agent_place()), ("closed", "microwave_1")}
    facts |= {("holding", "right", pillow), ("agent-at", "microwave_1"),
              ("accessible", "microwave_1")}
    slots = {k: v for k, v in base.slots.items() if k != pillow}
    state = WorldState(frozenset(facts), base.items, slots)
    assert holder is not None
    with GroundedExecutor(world1, state, seed=0) as ex:
        assert check_agreement(ex.geo, ex.robot, world1, state) == []
        before = ex.object_poses()
        step, after = ex.step(state, f"(putin {pillow} microwave_1 right)")
        assert not step.ok and step.kind == "no_space"
        assert "microwave_1" in step.reason and after is state
        assert ex.object_poses() == before
        assert ex.robot.holding() == {"right": pillow}


# Sampled normal-split tasks (the draw of benchmarks/grounded_execution.py: scenes 1-3,
# placement seeds from the split's range by default_rng(0)) whose oracle plans are short
# enough for a unit test: every one of the first 80 draws with at most 8 actions.
SHORT_NORMAL_TASKS = [(2, 1060663), (1, 1084031)]
FAILURE_KINDS = {"symbolic", "no_space", "unreachable", "blocked", "grasp", "place", "carry",
                 "hands", "motion", "state", "robot_in_way"}


def _normal_oracle(scene: int, seed: int):
    from symplan.world import TaskSampler
    from symplan.world.expert import oracle_plan

    sampler = TaskSampler()
    world, state, goal = sampler.initial_state(sampler.task_for("normal", scene, seed))
    oracle = oracle_plan(world, state, goal)
    assert oracle.solved
    return world, state, goal, oracle.plan


def test_sampled_normal_task_oracle_plan_is_carried_out():
    world, state, goal, plan = _normal_oracle(*SHORT_NORMAL_TASKS[0])
    run = execute_grounded(world, state, plan, seed=0)
    failure = run.failure
    assert run.success, f"{failure.action}: {failure.reason}" if failure else ""
    assert world.is_goal(run.final_state, goal)
    for step in run.steps:
        assert step.disagreements == [], (step.action, step.disagreements)


def test_sampled_normal_tasks_every_step_agrees_or_fails_cleanly():
    """Step by step: a step that succeeds leaves geometry and symbols agreeing; one that
    fails says why, with a documented kind, and moves nothing."""
    for scene, seed in SHORT_NORMAL_TASKS:
        world, state, _goal, plan = _normal_oracle(scene, seed)
        with GroundedExecutor(world, state, seed=0) as ex:
            for action in plan:
                before, base = ex.object_poses(), ex.robot.base.copy()
                step, after = ex.step(state, action)
                if step.ok:
                    assert step.disagreements == [], (scene, seed, action, step.disagreements)
                    assert check_agreement(ex.geo, ex.robot, world, after) == []
                    state = after
                    continue
                assert step.kind in FAILURE_KINDS and step.reason, (step.kind, step.reason)
                assert after is state and ex.object_poses() == before
                assert np.array_equal(ex.robot.base, base)
                assert check_agreement(ex.geo, ex.robot, world, state) == []
                break


def test_a_sampling_failure_is_planned_again_and_a_statement_is_not(world1, monkeypatch):
    """``execute_grounded`` plans an action whose sampling failed once more from the same
    state (``GroundedStep.tries``); a failure that states something about the scene
    (``no_space``) is final at once, as it is with ``retries=0`` for any kind. The retry, not
    the first try, checks the base exactly where the travel box fails (``exact_base``)."""
    from symplan.geometry.executor import RETRY_KINDS
    from symplan.geometry.primitives import PrimitiveFailure

    state = world1.initial_state(seed=3)
    plan = ["(walk kitchen)"]
    real = GroundedExecutor._plan
    calls = []

    def flaky(kind):
        def plan_once(self, act, upcoming=()):
            calls.append(self.planner.config.exact_base)
            if len(calls) == 1:
                raise PrimitiveFailure(kind, "no path this time")
            return real(self, act, upcoming)
        return plan_once

    assert "unreachable" in RETRY_KINDS and "no_space" not in RETRY_KINDS
    monkeypatch.setattr(GroundedExecutor, "_plan", flaky("unreachable"))
    run = execute_grounded(world1, state, plan, seed=0)
    assert run.success and run.steps[0].tries == 2 and calls == [False, True]
    assert run.steps[0].to_dict()["tries"] == 2
    for kind, retries in (("unreachable", 0), ("no_space", 1)):
        calls.clear()
        monkeypatch.setattr(GroundedExecutor, "_plan", flaky(kind))
        run = execute_grounded(world1, state, plan, seed=0, retries=retries)
        assert not run.success and run.steps[0].tries == 1 and len(calls) == 1
        assert run.failure.kind == kind and run.failure.reasons == ["no path this time"]
