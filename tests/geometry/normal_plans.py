"""Oracle plans of normal-split tasks, and carrying their actions out in the scene: shared by
the door tests that start from the same task."""

from __future__ import annotations

from symplan.geometry.executor import GroundedExecutor


def normal_task(scene: int, seed: int):
    """(world, initial state, oracle plan) of the normal-split task on this layout and seed."""
    from symplan.world import TaskSampler
    from symplan.world.expert import oracle_plan

    sampler = TaskSampler()
    world, state, goal = sampler.initial_state(sampler.task_for("normal", scene, seed))
    return world, state, oracle_plan(world, state, goal).plan


def carry_out(ex: GroundedExecutor, state, actions, agree: bool = True):
    """The state after ``actions``, each of which must succeed (and with ``agree`` leave the
    geometry agreeing with the symbolic state)."""
    for action in actions:
        step, state = ex.step(state, action)
        assert step.ok, (action, step.reason)
        if agree:
            assert step.disagreements == [], (action, step.disagreements)
    return state
