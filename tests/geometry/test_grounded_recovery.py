"""Recovery from a real geometric failure, end to end: the scene refuses an action, the expert
replans around it, and the goal is reached in the scene with the symbolic state agreeing with
the geometry after every step (the scripted failures are in test_grounded_cli.py)."""

from __future__ import annotations

from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.grounded_expert import solve_grounded
from symplan.world import TaskSampler, parse_goal
from symplan.world.solve import replay_plan

# Scene 1 (a normal-split placement): a chicken goes into the microwave, then the robot
# brings a pound cake to it. The microwave is too small for both.
PREFIX = ["(walk fridge_1 kitchen)", "(open fridge_1)", "(grab chicken_3 fridge_1 left)",
          "(walk microwave_1 fridge_1)", "(open microwave_1)",
          "(putin chicken_3 microwave_1 left)", "(walk counter_1 microwave_1)",
          "(grab poundcake_1 counter_1 left)", "(walk microwave_1 counter_1)"]
PLACE = "(putin poundcake_1 microwave_1 left)"


def test_a_full_microwave_is_cleared_and_the_goal_reached_in_the_scene():
    sampler = TaskSampler()
    world, state, _ = sampler.initial_state(sampler.task_for("normal", 1, 1085062))
    for action in PREFIX:
        state = world.apply(state, action)
    goal = parse_goal("INSIDE(poundcake, microwave)")
    recoveries = []
    with GroundedExecutor(world, state, seed=0) as executor:
        run = solve_grounded(world, state, goal, [PLACE], executor, max_replans=4,
                             on_replan=lambda r: recoveries.append(
                                 (r.clears, list(r.plan)) if r else None))
        support = executor.geo.support_of("poundcake_1")
        held = executor.robot.holding()
    tried = [(s.action, s.ok, s.kind, s.reason) for s in run.steps]
    # the real failure: no free, stable spot beside the chicken
    assert tried[0][:3] == (PLACE, False, "no_space"), tried
    # no other pound cake is fetched (it has the same shape): the microwave is cleared
    clear = "(grab chicken_3 microwave_1 right)"
    assert recoveries[0] == (("chicken_3", "microwave_1"), [clear]), (recoveries, tried)
    assert run.success and run.stop_reason == "success", (run.stop_reason, tried)
    # (a motion query cut short by its time limit on a loaded machine is retried, and may
    # cost a replan; on an idle one the run is exactly: fail, clear, place)
    assert run.executed == [clear, PLACE] and run.replans >= 2, tried
    # the geometry agreed after every step, and the goal holds there as well as symbolically
    assert all(not s.disagreements for s in run.steps)
    assert support == ("microwave_1", "inside") and held == {"right": "chicken_3"}
    assert world.is_goal(run.final_state, goal)
    replay_plan(world, state, goal, run.executed)
