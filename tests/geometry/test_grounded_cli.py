"""``symplan solve household ... --ground``: the per-action report, the plan actually carried
out, and replanning around geometric failures (no_space, repeated unreachable, a full target)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from symplan.cli import main
from symplan.geometry.executor import GroundedStep
from symplan.geometry.grounded_expert import GeometricConstraints, plan_around, solve_grounded
from symplan.planners import get_planner
from symplan.validate import parse_plan_file
from symplan.world.solve import household_problem, replay_plan, resolve_task

GOAL = "ON(milk, kitchentable)"
REPO = Path(__file__).resolve().parents[2]


class ScriptedExecutor:
    """Stands in for ``GroundedExecutor``: the symbolic simulator, plus failures on cue.

    ``fail`` maps a full action text to the failure kinds it gets, one per attempt; like the
    real executor, a failed step changes nothing.
    """

    def __init__(self, world, fail: dict[str, list[str]]) -> None:
        self.world = world
        self.fail = {k: list(v) for k, v in fail.items()}
        self.attempts: list[str] = []
        self.retries: list[str] = []  # the attempts made as retries

    def step(self, state, action, upcoming=(), retry=False):
        text = "(" + " ".join(self.world.complete(state, action)) + ")"
        self.attempts.append(text)
        if retry:
            self.retries.append(text)
        kinds = self.fail.get(text)
        if kinds:
            kind = kinds.pop(0)
            return GroundedStep(text, False, f"scripted {kind}", kind), state
        return GroundedStep(text, True), self.world.apply(state, text)


def _oracle():
    task = resolve_task(GOAL, scene=1, seed=7)
    problem, world, state, goal = household_problem(task, prune=True)
    plan = get_planner("regression").solve(problem).plan
    return world, state, goal, plan


def _solve_ground(monkeypatch, executor: type, *extra: str) -> int:
    """``symplan solve household GOAL --ground`` with ``executor`` standing in for the real one."""
    import symplan.geometry.executor as executor_module

    monkeypatch.setattr(executor_module, "GroundedExecutor", executor)
    return main(["solve", "household", GOAL, "--scene", "1", "--seed", "7", "--ground", *extra])


def test_solve_ground_reports_each_action_and_writes_the_plan_carried_out(tmp_path, capsys):
    plan_file = tmp_path / "plan.txt"
    code = main(["solve", "household", GOAL, "--scene", "1", "--seed", "7", "--ground",
                 "--plan-file", str(plan_file)])
    out = capsys.readouterr().out
    assert code == 0, out
    world, state, goal, plan = _oracle()
    report = [line for line in out.splitlines() if line.startswith(("ok ", "FAILED "))]
    carried = parse_plan_file(plan_file)
    # one "ok" line per action carried out, in order; the oracle plan is known to execute,
    # though a motion query cut short by its time limit on a loaded machine may fail and be
    # replanned around (then a FAILED line says why)
    assert [line[8:].split("  (")[0] for line in report if line.startswith("ok ")] == carried
    assert "goal reached in the scene" in out
    if "FAILED" not in out:
        assert carried == list(plan)
    replay_plan(world, state, goal, carried)  # reaches the goal symbolically too


class NoSpaceOnce(ScriptedExecutor):
    """For the CLI: the table is full for milk_1 (the oracle's last action), once."""

    def __init__(self, world, state, seed=0, gui=False) -> None:
        super().__init__(world, {"(putback milk_1 kitchentable_1 left)": ["no_space"]})

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def test_cli_replans_after_no_space_and_writes_the_plan_carried_out(tmp_path, capsys,
                                                                     monkeypatch):
    plan_file = tmp_path / "plan.txt"
    code = _solve_ground(monkeypatch, NoSpaceOnce, "--plan-file", str(plan_file))
    out = capsys.readouterr().out
    assert code == 0, out
    assert "FAILED  (putback milk_1 kitchentable_1 left)  no_space" in out
    # no milk fits on the table as it is: an item the goal does not need comes off first
    assert "replanning around it" in out and "  replanned: clear kitchentable_1: take " in out
    carried = parse_plan_file(plan_file)
    world, state, goal, plan = _oracle()
    assert carried[: len(plan) - 1] == list(plan[:-1])
    assert carried[len(plan) - 1].startswith("(grab ") and "kitchentable_1" in carried[-2]
    assert carried[-1] == "(putback milk_1 kitchentable_1 left)"
    replay_plan(world, state, goal, carried)


def test_solve_without_ground_does_not_import_pybullet():
    code = ("import sys; from symplan.cli import main; "
            "rc = main(['solve', 'household', 'ON(milk, kitchentable)', '--scene', '1', "
            "'--seed', '7']); print('pybullet' in sys.modules, rc)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert done.stdout.strip().splitlines()[-1] == "False 0", done.stderr


def test_ground_needs_the_household_domain(capsys):
    assert main(["solve", "blocks", "x.pddl", "--ground"]) == 36


def test_no_space_on_the_destination_is_recovered_by_clearing_it():
    world, state, goal, plan = _oracle()
    place = next(a for a in plan if a.startswith("(putback milk_1"))
    executor = ScriptedExecutor(world, {place: ["no_space"]})
    decisions, recoveries = [], []
    run = solve_grounded(world, state, goal, plan, executor,
                         on_step=lambda s, d: decisions.append((s.action, d)),
                         on_replan=recoveries.append)
    assert run.success and run.stop_reason == "success" and run.replans == 2
    assert (place, "exclude") in decisions
    # no_space holds for every milk (they share milk_1's shape): no other milk is fetched
    milks = [i for i, c in state.items if c == "milk"]
    assert len(milks) > 1
    assert {str(e) for e in run.constraints.exclusions} == {
        f"({verb} {m} kitchentable_1 ...)" for m in milks for verb in ("putin", "putback")}
    # the table is cleared of an item the goal does not need, then milk_1 goes on it
    item, holder = recoveries[0].clears
    assert holder == "kitchentable_1" and not item.startswith("milk_")
    assert run.executed[-2:] == [recoveries[0].plan[-1], place] and place in run.executed
    assert run.constraints.active(run.final_state) == []
    assert world.is_goal(run.final_state, goal)
    replay_plan(world, state, goal, run.executed)


def test_unreachable_is_retried_once_then_avoided():
    world, state, goal, plan = _oracle()
    grab = next(a for a in plan if a.startswith("(grab milk_1"))
    once = solve_grounded(world, state, goal, plan, ScriptedExecutor(world, {grab: ["grasp"]}))
    assert once.success and once.replans == 0 and once.executed == list(plan)  # a retry did it
    executor = ScriptedExecutor(world, {grab: ["unreachable", "unreachable"]})
    twice = solve_grounded(world, state, goal, plan, executor)
    assert twice.success and twice.replans == 1
    assert executor.attempts.count(grab) == 2
    assert executor.retries == [grab]  # the second try is a retry (exact base checks)
    assert grab not in twice.executed
    # with both hands free the other hand fares no better: another milk is taken
    other = grab.replace(" left)", " right)")
    assert other != grab and other not in executor.attempts
    assert not twice.constraints.allows(other)
    replay_plan(world, state, goal, twice.executed)


def test_a_full_target_is_cleared_before_the_item_goes_in():
    world, state, goal, plan = _oracle()
    for action in plan[:-1]:  # holding milk_1 in front of the table
        state = world.apply(state, action)
    constraints = GeometricConstraints()
    for milk in ("milk_1", "milk_2", "milk_3"):
        constraints.record(f"(putback {milk} kitchentable_1 left)", "no_space", "full", state)
    recovery = plan_around(world, state, goal, constraints)
    assert recovery is not None and recovery.clears is not None
    item, holder = recovery.clears
    assert holder == "kitchentable_1" and item in state.contents("kitchentable_1")
    after = state
    for action in recovery.plan:
        after = world.apply(after, action)
    assert after.holder_of(item) != holder
    assert constraints.active(after) == []  # room was made: the placements are allowed again
    final = plan_around(world, after, goal, constraints)
    assert final is not None and final.clears is None
    assert any(a.startswith("(putback milk_") for a in final.plan)


def test_an_item_that_cannot_be_carried_is_put_down_and_grasped_anew():
    world, state, goal, plan = _oracle()
    walk = next(a for a in plan if a.startswith("(walk kitchentable_1"))
    run = solve_grounded(world, state, goal, plan,
                         ScriptedExecutor(world, {walk: ["carry", "carry"]}))
    assert run.success and run.replans == 2
    k = run.executed.index("(grab milk_1 fridge_1 left)")
    # put down where it was grabbed, grabbed again (fresh grasp), then carried to the table
    assert run.executed[k + 1].startswith("(putin milk_1 fridge_1")
    assert run.executed[k + 2].startswith("(grab milk_1 fridge_1")
    assert walk in run.executed[k + 3:]
    assert run.constraints.exclusions == []  # forgotten once milk_1 was put down
    replay_plan(world, state, goal, run.executed)


def test_a_blocked_walk_is_replaced_by_another_route():
    world, state, goal, plan = _oracle()
    executor = ScriptedExecutor(world, {"(walk fridge_1 kitchen)": ["blocked", "blocked"]})
    run = solve_grounded(world, state, goal, plan, executor, max_replans=2)
    assert run.success and "(walk fridge_1 kitchen)" not in run.executed
    replay_plan(world, state, goal, run.executed)


class NothingFits(ScriptedExecutor):
    """Every placement of the task fails with no_space: there is no way around it."""

    def __init__(self, world, state, seed=0, gui=False) -> None:
        super().__init__(world, {})

    def step(self, state, action, upcoming=(), retry=False):
        text = "(" + " ".join(self.world.complete(state, action)) + ")"
        if text.startswith(("(putback", "(putin")):
            return GroundedStep(text, False, "no free, stable spot", "no_space"), state
        return super().step(state, action)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


def test_cli_exits_1_when_the_replanning_cannot_get_around(tmp_path, capsys, monkeypatch):
    plan_file = tmp_path / "plan.txt"
    code = _solve_ground(monkeypatch, NothingFits, "--max-replans", "3", "--plan-file",
                         str(plan_file))
    captured = capsys.readouterr()
    assert code == 1
    assert "FAILED  (putback milk_1 kitchentable_1 left)  no_space" in captured.out
    assert "replanning around it" in captured.out and "replanned:" in captured.out
    assert "the goal was not reached in the scene" in captured.err
    assert not plan_file.exists()  # no plan file for a goal that was not reached


def test_cli_json_carries_the_grounded_run(capsys, monkeypatch):
    import json

    code = _solve_ground(monkeypatch, NoSpaceOnce, "--json")
    captured = capsys.readouterr()
    assert code == 0
    data = json.loads(captured.out)  # JSON alone on stdout, the report on stderr
    grounded = data["grounded"]
    assert grounded["success"] and grounded["replans"] == 2 and grounded["failures"] == 1
    assert [s["kind"] for s in grounded["steps"] if not s["ok"]] == ["no_space"]
    assert grounded["exclusions"][:2] == ["(putin milk_1 kitchentable_1 ...)",
                                          "(putback milk_1 kitchentable_1 ...)"]
    assert len(grounded["executed_plan"]) == len(data["plan"]) + 1  # an item taken off
    assert "FAILED" in captured.err


def test_a_holder_whose_items_are_all_out_of_reach_is_given_up():
    world, state, goal, plan = _oracle()
    for action in plan[:3]:  # at the open fridge
        state = world.apply(state, action)
    constraints = GeometricConstraints(retries=0)
    items = state.contents("fridge_1")
    assert len(items) >= 3
    for item in items[:2]:
        constraints.record(f"(grab {item} fridge_1 left)", "unreachable", "no IK", state)
    assert constraints.allows(f"(grab {items[2]} fridge_1 left)", state)
    constraints.record(f"(grab {items[2]} fridge_1 left)", "unreachable", "no IK", state)
    assert not constraints.allows(f"(grab {items[3 % len(items)]} fridge_1 right)", state)
    assert constraints.allows("(grab apple_2 kitchentable_1 right)", state)


def test_an_unreachable_placement_is_tried_with_the_other_hand_before_it_is_given_up():
    world, state, goal, plan = _oracle()
    place = next(a for a in plan if a.startswith("(putback milk_1"))
    hand = place.split()[-1].rstrip(")")
    other = {"left": "right", "right": "left"}[hand]
    executor = ScriptedExecutor(world, {place: ["unreachable"] * 2})
    run = solve_grounded(world, state, goal, plan, executor)
    assert run.success and run.replans == 1 and executor.attempts.count(place) == 2
    # only this hand is excluded: the milk goes onto the table from the other hand
    assert [str(e) for e in run.constraints.exclusions] == [
        f"(putin milk_1 kitchentable_1 {hand} ...)", f"(putback milk_1 kitchentable_1 {hand} ...)"]
    assert run.constraints.allows(f"(putback milk_1 kitchentable_1 {other})", state)
    assert place not in run.executed  # the other hand, or another milk
    replay_plan(world, state, goal, run.executed)
    # a second round of failures, with the other hand too, excludes the placement for both
    constraints = run.constraints
    for _ in range(2):
        constraints.record(f"(putback milk_1 kitchentable_1 {other})", "unreachable", "no IK",
                           state)
    assert not constraints.allows("(putin milk_1 kitchentable_1 left)", state)
    assert not constraints.allows("(putback milk_1 kitchentable_1 right)", state)


def test_an_unreachable_placement_with_the_other_hand_loaded_puts_that_load_down_first():
    from symplan.world import TaskSampler
    from symplan.world.expert import oracle_plan

    sampler = TaskSampler()  # a normal-split task of benchmarks/grounded_execution.py
    task = sampler.task_for("normal", 3, 1004097)
    world, state, goal = sampler.initial_state(task)
    plan = oracle_plan(world, state, goal).plan
    place = "(putin cupcake_3 microwave_1 right)"  # plate_1 in the left hand then
    assert place in plan
    executor = ScriptedExecutor(world, {place: ["unreachable"] * 2})
    replans = []  # what each recovery was when it was made (its plan is then carried out)
    run = solve_grounded(world, state, goal, plan, executor, on_replan=lambda r: replans.append(
        (r.puts_down, r.describe(), list(r.plan))))
    assert run.success and len(replans) == 2
    assert replans[0][0] == "plate_1" and "free a hand" in replans[0][1]
    # the same hand again, once the other one is free
    k = run.executed.index(place)
    after = state
    for action in run.executed[:k]:
        after = world.apply(after, action)
    assert after.held() == {"right": "cupcake_3"}
    assert executor.attempts.count(place) == 3
    replay_plan(world, state, goal, run.executed)


def test_the_other_hand_is_the_last_resort_for_a_grab_that_failed():
    from symplan.geometry.grounded_expert import Exclusion

    world, state, goal, plan = _oracle()
    for action in plan[:3]:  # at the open fridge, both hands free
        state = world.apply(state, action)
    constraints = GeometricConstraints(retries=0)
    constraints.record("(grab milk_1 fridge_1 left)", "unreachable", "no IK", state)
    assert not constraints.allows("(grab milk_1 fridge_1 right)", state)  # another milk first
    recovery = plan_around(world, state, goal, constraints)
    assert recovery is not None and "(grab milk_1 fridge_1" not in " ".join(recovery.plan)
    # no other milk can be had: then milk_1 with the other hand, before clearing anything
    milks = [i for i, c in state.items if c == "milk" and i != "milk_1"]
    constraints.exclusions += [Exclusion(("grab", m), "unreachable", "test") for m in milks]
    recovery = plan_around(world, state, goal, constraints)
    assert recovery is not None and recovery.clears is None
    assert recovery.plan[0] == "(grab milk_1 fridge_1 right)"
    assert constraints.allows("(grab milk_1 fridge_1 right)", state, soft=False)


def test_the_item_in_the_way_of_a_failed_grab_is_cleared_first():
    from symplan.geometry.grounded_expert import Exclusion

    world, state, goal, plan = _oracle()
    for action in plan[:3]:  # at the open fridge, both hands free
        state = world.apply(state, action)
    constraints = GeometricConstraints(retries=0)
    for hand in ("left", "right"):
        constraints.record(f"(grab milk_1 fridge_1 {hand})", "unreachable", "no IK", state)
    milks = [i for i, c in state.items if c == "milk" and i != "milk_1"]
    constraints.exclusions += [Exclusion(("grab", m), "unreachable", "test") for m in milks]
    others = [i for i in state.contents("fridge_1") if not i.startswith("milk_")]
    blocker = others[-1]  # last in id order: cleared first only because it is in the way
    assert blocker != others[0]
    constraints.blockers["milk_1"] = [blocker]
    recovery = plan_around(world, state, goal, constraints)
    assert recovery is not None and recovery.clears == (blocker, "fridge_1")
