"""RegressionPlanner on hand-built tasks: mutex pruning, negative subgoals, goal-group bindings."""

from __future__ import annotations

import pytest
from planner_tasks import blocks_task, check_plan, make_task, with_true_mutexes

from symplan.planners import RegressionPlanner, Status
from symplan.planners.regression import RegressionSpace, drop_redundant
from symplan.task import GoalGroup, Operator, Task


@pytest.mark.parametrize("mode,heuristic", [("greedy", "add"), ("greedy", "max"),
                                            ("wastar", "add"), ("wastar", "max")])
def test_blocks(mode, heuristic):
    task = blocks_task(4)
    result = RegressionPlanner(mode, heuristic=heuristic).solve(task)
    assert result.status is Status.SOLVED
    check_plan(task, result.plan)


def test_mutexes_prune_the_search():
    task = blocks_task(4)
    bare = task.__class__(task.name, task.facts, task.init, task.goal, task.operators)
    with_mutex = RegressionPlanner(h2=False).solve(task)
    without = RegressionPlanner(h2=False).solve(bare)
    assert with_mutex.solved and without.solved
    check_plan(bare, without.plan)
    assert with_mutex.stats.pruned > 0
    assert with_mutex.stats.expanded < without.stats.expanded
    # With h2 the planner finds the mutexes itself, which recovers the pruning.
    recovered = RegressionPlanner(h2=True).solve(bare)
    check_plan(bare, recovered.plan)
    assert recovered.stats.expanded <= with_mutex.stats.expanded


def test_regression_respects_deletes_and_negative_subgoals():
    # "b" needs "a" false, but "a" holds and only "clean" removes it; "clean" also deletes "c",
    # so the plan must clean before making c.
    facts = ["a", "b", "c"]
    ops = [("clean", [], [], ["a", "c"]), ("make-b", [], ["b"], [], ["a"]),
           ("make-c", [], ["c"], [])]
    task = make_task(facts, ["a"], ["b", "c"], ops)
    result = RegressionPlanner().solve(task)
    assert result.plan in (["clean", "make-b", "make-c"], ["clean", "make-c", "make-b"])
    check_plan(task, result.plan)
    task = make_task(facts, ["a"], ["b"], ops, neg_goal=("c",))
    result = RegressionPlanner().solve(task)
    check_plan(task, result.plan)


def test_operator_that_adds_a_forbidden_fact_is_not_regressed():
    # The goal forbids "a"; the only achiever of "g" adds "a" too.
    ops = [("bad", [], ["g", "a"], [])]
    task = make_task(["a", "g"], [], ["g"], ops, neg_goal=("a",))
    assert RegressionPlanner().solve(task).status is Status.UNSOLVABLE


def test_goal_group_binding_by_cost_and_backoff():
    # At least two distinct keys among: p (key x, 1 step), q (key x, 1 step), r (key y, 2 steps),
    # s (key z, 1 step but needs "blocked" false, which never happens).
    facts = ["p", "q", "r", "s", "m", "blocked"]
    ops = [("make-p", [], ["p"], []), ("make-q", [], ["q"], []),
           ("make-m", [], ["m"], []), ("make-r", ["m"], ["r"], []),
           ("make-s", [], ["s"], [], ["blocked"])]
    groups = ((2, (("p",), ("q",), ("r",), ("s",)), ("x", "x", "y", "z")),)
    task = make_task(facts, ["blocked"], [], ops, groups=groups)
    space = RegressionSpace(task, additive=True)
    choices, complete = space.goal_choices(limit=8)
    assert complete
    names = [sorted(task.facts[f] for f in range(len(facts)) if pos >> f & 1)
             for pos, _ in choices]
    assert names[:2] == [["p", "s"], ["q", "s"]]  # cheapest first (1 + 1), both hopeless
    result = RegressionPlanner().solve(task)
    assert result.status is Status.SOLVED
    check_plan(task, result.plan)
    assert len(result.plan) == 3  # p (or q), then m and r
    # With only the first choice allowed the planner cannot prove anything.
    assert RegressionPlanner(max_binding_choices=1).solve(task).status is Status.EXHAUSTED


def test_goal_group_without_enough_keys_is_unsolvable():
    ops = [("make-p", [], ["p"], []), ("make-q", [], ["q"], [])]
    groups = ((2, (("p",), ("q",)), ("x", "x")),)
    task = make_task(["p", "q"], [], [], ops, groups=groups)
    assert RegressionPlanner().solve(task).status is Status.UNSOLVABLE


def test_mutex_goal_is_unsolvable_without_search():
    task = with_true_mutexes(blocks_task(3))
    facts = task.fact_index()
    bad = task.__class__(task.name, task.facts, task.init,
                         (facts["(holding b0)"], facts["(handempty)"]), task.operators,
                         mutexes=task.mutexes)
    result = RegressionPlanner().solve(bad)
    assert result.status is Status.UNSOLVABLE and result.stats.expanded == 0


def test_h2_auto_probes_before_computing_mutexes():
    task = blocks_task(4)
    bare = task.__class__(task.name, task.facts, task.init, task.goal, task.operators)
    # Solved inside the probe: the same search as without h^2.
    auto = RegressionPlanner().solve(bare)
    assert auto.plan == RegressionPlanner(h2=False).solve(bare).plan
    # A probe too short to settle it: h^2 is computed and the search starts again with it.
    from symplan.planners import regression

    old = regression.H2_PROBE_EXPANSIONS
    regression.H2_PROBE_EXPANSIONS = 2
    try:
        retried = RegressionPlanner().solve(bare)
    finally:
        regression.H2_PROBE_EXPANSIONS = old
    with_h2 = RegressionPlanner(h2=True).solve(bare)
    assert retried.plan == with_h2.plan
    assert retried.stats.expanded == with_h2.stats.expanded + 2


def test_bad_options():
    with pytest.raises(ValueError, match="unknown regression mode"):
        RegressionPlanner("bfs")
    with pytest.raises(ValueError, match="h2 must be"):
        RegressionPlanner(h2="always")


def _conflicting_counts_task(fillers: int = 4):
    """Three objects in A and two in B, five objects, "in A" and "in B" mutex per object; plus
    ``fillers`` one-of-nine groups that multiply the combinations. Ranked group by group, both
    counting goals pick the same cheapest objects, so every combination of the groups' own
    cheapest choices is inconsistent."""
    objects = [f"o{i}" for i in range(5)]
    facts = [f"in-{p}-{o}" for p in "AB" for o in objects]
    ops = [(f"put-A-{o}", [], [f"in-A-{o}"], [f"in-B-{o}"]) for o in objects]
    ops += [(f"put-B-{o}", [], [f"in-B-{o}"], [f"in-A-{o}"]) for o in objects]
    groups = [(3, tuple((f"in-A-{o}",) for o in objects), tuple(objects)),
              (2, tuple((f"in-B-{o}",) for o in objects), tuple(objects))]
    for g in range(fillers):
        names = [f"f{g}-{j}" for j in range(9)]
        facts += names
        ops += [(f"make-{name}", [], [name], []) for name in names]
        groups.append((1, tuple((name,) for name in names), tuple(names)))
    mutexes = tuple((f"in-A-{o}", f"in-B-{o}") for o in objects)
    return make_task(facts, [], [], ops, groups=tuple(groups), mutexes=mutexes)


def test_goal_groups_are_bound_jointly():
    # The household pattern (N=200, K=10 returned EXHAUSTED without expanding a node): counting
    # goals over the same objects must get disjoint bindings, found however many groups follow.
    task = _conflicting_counts_task()
    space = RegressionSpace(task, additive=True)
    choices, complete = space.goal_choices(limit=8)
    assert len(choices) == 8 and not complete
    a = [f"in-A-o{i}" for i in range(5)]
    b = [f"in-B-o{i}" for i in range(5)]
    for pos, _ in choices:
        names = {task.facts[f] for f in range(len(task.facts)) if pos >> f & 1}
        assert len(names & set(a)) == 3 and len(names & set(b)) == 2
        assert all(not (f"in-A-o{i}" in names and f"in-B-o{i}" in names) for i in range(5))
    result = RegressionPlanner().solve(task)
    assert result.status is Status.SOLVED
    check_plan(task, result.plan)
    assert len(result.plan) == 3 + 2 + 4


def test_joint_binding_proves_too_few_objects_unsolvable():
    # Four objects cannot be three in A and two in B: every binding is inconsistent.
    task = _conflicting_counts_task(fillers=1)
    four = [i for i, name in enumerate(task.facts) if not name.endswith("o4")]
    index = {f: k for k, f in enumerate(four)}
    groups = tuple(GoalGroup(g.count, tuple((index[o[0]],) for o in g.options if o[0] in index),
                             tuple(k for o, k in zip(g.options, g.keys, strict=True)
                                   if o[0] in index))
                   for g in task.goal_groups)
    ops = tuple(Operator(op.name, (), (), tuple(index[f] for f in op.add),
                         tuple(index[f] for f in op.delete))
                for op in task.operators if all(f in index for f in op.add))
    mutexes = frozenset((index[f], index[g]) for f, g in task.mutexes if f in index)
    small = Task("four", tuple(task.facts[f] for f in four), 0, (), ops, (), groups, mutexes)
    result = RegressionPlanner().solve(small)
    assert result.status is Status.UNSOLVABLE and result.stats.expanded == 0


def test_detours_are_dropped_from_the_plan():
    # pick/put-back is a detour; "open" twice is one too many; only make-g is needed.
    facts = ["holding", "open", "g"]
    ops = [("pick", [], ["holding"], []), ("put", ["holding"], [], ["holding"]),
           ("open", [], ["open"], []), ("make-g", ["open"], ["g"], [])]
    task = make_task(facts, [], ["g"], ops)
    names = [op.name for op in task.operators]
    plan = [names.index(n) for n in ("pick", "open", "put", "open", "make-g")]
    short = drop_redundant(task, plan)
    assert [names[i] for i in short] == ["open", "make-g"]
    check_plan(task, [names[i] for i in short])
    # A plan with nothing to spare is left alone.
    assert drop_redundant(task, short) == short


def test_plans_option_keeps_the_shortest_plan_over_binding_choices():
    """``plans=k`` solves from the k cheapest goal bindings and keeps the shortest plan: valid,
    and here shorter than the first binding's (three cupcakes: the relaxed costs cannot see
    which ones share a trip)."""
    from symplan.validate import validate_plan
    from symplan.world import HouseholdTask, household_problem

    task = HouseholdTask(4, 5000203, "INSIDE(cupcake, stove):3; CLOSE(stove)", "normal", 200)
    problem = household_problem(task, prune=True)[0]
    first = RegressionPlanner().solve(problem)
    best = RegressionPlanner(plans=8).solve(problem)
    assert first.solved and best.solved
    assert validate_plan(problem, best.plan).valid
    assert len(best.plan) < len(first.plan)


def test_relaxed_plan_cost_counts_a_shared_operator_once():
    # Both items need the cabinet opened: summed fact costs say 4, a relaxed plan 3.
    facts = ["open", "a", "b"]
    ops = [("open", [], ["open"], []), ("get-a", ["open"], ["a"], []),
           ("get-b", ["open"], ["b"], [])]
    task = make_task(facts, [], ["a", "b"], ops)
    space = RegressionSpace(task, additive=True)
    both = (1 << task.facts.index("a")) | (1 << task.facts.index("b"))
    assert space.h(both, 0) == 4
    assert space.relaxed_plan_cost(both) == 3


def test_bindings_that_share_a_trip_are_tried_first():
    """Two chickens onto the table and a poundcake into the stove: the chicken already in the
    stove shares its trip; summed fact costs rank the one in the closed dishwasher first (a
    10-step plan; lama-first finds 9), the relaxed plans see the shared trip."""
    from symplan.validate import validate_plan
    from symplan.world import HouseholdTask, household_problem

    task = HouseholdTask(3, 5000202, "ON(chicken, kitchentable):2; INSIDE(poundcake, stove)",
                         "normal", 200)
    problem = household_problem(task, prune=True)[0]
    result = RegressionPlanner(plans=8).solve(problem)
    assert result.solved and validate_plan(problem, result.plan).valid
    assert len(result.plan) <= 8
