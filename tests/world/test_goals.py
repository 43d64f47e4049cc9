"""Goal text, the LID pools, the sampler, the splits and task files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from symplan.errors import InputError
from symplan.pddl.model import CountGoal, Literal
from symplan.world import (
    Goal,
    GoalPredicate,
    format_goal,
    load_pools,
    load_splits,
    load_tasks,
    parse_goal,
    replay_plan,
    save_tasks,
)
from symplan.world.scripted import scripted_plan

DISH = ["cutleryfork", "plate", "waterglass", "wineglass"]
FOOD = ["milk", "chicken", "cupcake", "pancake", "poundcake"]


def test_parse_and_format_the_lid_example():
    text = "INSIDE(plate, dishwasher):2; CLOSE(dishwasher); TURNON(dishwasher)"
    goal = parse_goal(text)
    assert goal.predicates == (GoalPredicate("INSIDE", ("plate", "dishwasher"), 2),
                               GoalPredicate("CLOSE", ("dishwasher",)),
                               GoalPredicate("TURNON", ("dishwasher",)))
    assert format_goal(goal) == text and goal.units == 4
    assert parse_goal(" inside( plate ,dishwasher ) :1 ;close(fridge);") == parse_goal(
        "INSIDE(plate, dishwasher); CLOSE(fridge)")


_pred = st.one_of(
    st.builds(lambda r, a, b, n: GoalPredicate(r, (a, b), n), st.sampled_from(["INSIDE", "ON"]),
              st.sampled_from(DISH + FOOD), st.sampled_from(["sink", "fridge", "kitchentable"]),
              st.integers(1, 9)),
    st.builds(lambda r, a: GoalPredicate(r, (a,)), st.sampled_from(["CLOSE", "TURNON"]),
              st.sampled_from(["stove", "microwave"])))


@settings(max_examples=150, deadline=None)
@given(st.lists(_pred, min_size=1, max_size=8, unique_by=lambda p: p.key))
def test_format_parse_round_trip(preds):
    goal = Goal(tuple(preds))
    assert parse_goal(format_goal(goal)) == goal


@pytest.mark.parametrize("text, column, words", [
    ("INSIDE(plate dishwasher)", 14, "expected ',' or ')'"),
    ("INSIDE(plate, dishwasher):0", 27, "multiplicity"),
    ("HOLD(plate)", 1, "unknown relation 'HOLD'"),
    ("CLOSE(fridge):2", 15, "only be 1"),
    ("ON(plate)", 9, "takes 2"),
    ("ON(plate, sink); ON(plate, sink)", 18, "appears twice"),
    ("ON(plate, sink);;", 17, "expected a relation"),
    ("", 1, "empty goal"),
    ("ON(plate, sink) CLOSE(fridge)", 17, "';'"),
    ("ON(plate, sink)!", 16, "unexpected character"),
    ("ON(plate, sink", 15, "end of the goal"),
    ("ON(Plate, sink)", 15, "lower-case"),
])
def test_bad_goal_text_reports_the_column(text, column, words):
    with pytest.raises(InputError) as err:
        parse_goal(text)
    assert err.value.column == column and words in str(err.value)


def test_goals_that_name_impossible_classes_are_rejected(world3):
    state = world3.initial_state(0)
    for text, words in [("INSIDE(plate, kitchentable)", "not a container"),
                        ("ON(plate, fridge)", "not a surface"), ("CLOSE(sink)", "cannot be opened"),
                        ("TURNON(fridge)", "no switch"), ("INSIDE(fridge, sink)", "furniture"),
                        ("ON(teapot, sink)", "unknown class 'teapot'")]:
        with pytest.raises(InputError, match=words):
            world3.to_problem(state, parse_goal(text))


def test_pools_are_exactly_the_lid_pools():
    pools = load_pools()
    train = {str(p) for p in pools["train"]}
    novel = {str(p) for p in pools["novel"]}
    expected_train = {f"ON({x}, kitchentable)" for x in DISH}
    expected_train |= {f"INSIDE({x}, {t})" for x in DISH for t in ("dishwasher", "sink")}
    expected_train |= {f"INSIDE({f}, fridge)" for f in FOOD}
    expected_train |= {f"ON({f}, kitchentable)" for f in FOOD}
    expected_train |= {f"INSIDE({g}, {t})" for g in FOOD[1:] for t in ("microwave", "stove")}
    expected_train |= {f"CLOSE({c})" for c in ("stove", "dishwasher", "microwave", "fridge")}
    expected_train |= {f"TURNON({c})" for c in ("stove", "dishwasher", "microwave")}
    expected_novel = {f"INSIDE({f}, dishwasher)" for f in FOOD[:4]}
    expected_novel |= {f"ON({f}, sink)" for f in FOOD[:4]}
    expected_novel |= {f"INSIDE({x}, fridge)" for x in DISH}
    expected_novel |= {f"INSIDE({y}, {t})" for y in DISH + ["milk"] for t in ("microwave", "stove")}
    assert len(pools["train"]) == 37 and train == expected_train
    assert len(pools["novel"]) == 22 and novel == expected_novel


def test_goal_to_problem_uses_counting_goals(world3):
    state = world3.initial_state(0)
    problem = world3.to_problem(state, parse_goal("INSIDE(plate, dishwasher):2; TURNON(stove)"))
    count, lit = problem.goal
    assert isinstance(count, CountGoal) and count.count == 2 and count.variable.type == "plate"
    assert str(count.body[0].atom) == f"(inside ?x {world3.scene.first_of_class('dishwasher').id})"
    assert isinstance(lit, Literal) and str(lit.atom) == "(switched-on stove_1)"


def test_goal_progress_counts_units(world3):
    state = world3.initial_state(0)
    goal = parse_goal("INSIDE(plate, sink):2; CLOSE(fridge); TURNON(stove)")
    assert world3.goal_progress(state, goal) == pytest.approx(1 / 4)  # the fridge is closed
    plan = scripted_plan(world3, state, goal)
    progress = []
    for action in plan:
        state = world3.apply(state, action)
        progress.append(world3.goal_progress(state, goal))
    assert progress[-1] == 1.0 and world3.is_goal(state, goal)
    assert sorted(set(progress)) == [0.25, 0.5, 0.75, 1.0]


def test_splits_hold_out_placements_and_a_layout():
    splits = load_splits()
    training = {"train", "train-short"}
    assert set(splits) == training | {"normal", "abnormal-init", "zero-shot",
                                      "abnormal-zero-shot", "normal-short", "zero-shot-short"}
    train = splits["train"]
    for name in training:
        assert 7 not in splits[name].scenes and splits[name].mode == "normal"
        assert splits[name].pool == "train" and splits[name].seeds == train.seeds
    for name, split in splits.items():
        if name not in training:
            assert 7 in split.scenes
            assert split.seeds[0] >= train.seeds[1] or split.seeds[1] <= train.seeds[0]
    evals = sorted(s.seeds for n, s in splits.items() if n not in training)
    assert all(a[1] <= b[0] for a, b in zip(evals, evals[1:], strict=False))
    assert splits["zero-shot"].pool == "novel" and splits["abnormal-zero-shot"].mode == "abnormal"
    assert splits["zero-shot"].predicates == (2, 8) and splits["normal"].predicates == (2, 10)
    for name in ("train-short", "normal-short", "zero-shot-short"):
        assert splits[name].predicates == (2, 3) and splits[name].multiplicity == (1, 2)
    assert splits["zero-shot-short"].pool == "novel" and splits["normal-short"].pool == "train"


@pytest.mark.parametrize("split", ["train", "normal", "abnormal-init", "zero-shot",
                                   "abnormal-zero-shot", "train-short", "normal-short",
                                   "zero-shot-short"])
def test_sampled_tasks_are_feasible_solvable_and_deterministic(sampler, split):
    spec = sampler.split(split)
    pool = {p.key for p in sampler.pools[spec.pool]}
    for i in range(25):
        task = sampler.task(split, i)
        assert task == sampler.task(split, i)
        assert task.scene in spec.scenes and spec.seeds[0] <= task.seed < spec.seeds[1]
        world, state, goal = sampler.initial_state(task)
        assert spec.predicates[0] <= len(goal.predicates) <= spec.predicates[1]
        for pred in goal.predicates:
            assert pred.key in pool
            if pred.relation in ("CLOSE", "TURNON"):
                assert pred.count == 1
            else:
                assert spec.multiplicity[0] <= pred.count <= spec.multiplicity[1]
        assert not world.is_goal(state, goal)
        plan = scripted_plan(world, state, goal)
        assert len(plan) <= spec.max_plan_length
        replay_plan(world, state, goal, plan)


def test_task_files_round_trip_and_bad_files_are_clear(tmp_path, sampler):
    tasks = [sampler.task("normal", i) for i in range(3)]
    save_tasks(tmp_path / "t.jsonl", tasks)
    assert load_tasks(tmp_path / "t.jsonl") == tasks
    save_tasks(tmp_path / "one.json", tasks[:1])
    assert load_tasks(tmp_path / "one.json") == tasks[:1]
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps(tasks[0].to_dict()) + "\n" +
                   json.dumps({"scene": 1, "seed": 0, "goal": "ON(plate, sink"}) + "\n")
    with pytest.raises(InputError) as err:
        load_tasks(bad)
    assert err.value.line == 2 and err.value.column == 15 and "bad.jsonl" in str(err.value)
    bad.write_text(json.dumps({"scene": 1, "goal": "ON(plate, sink)"}))
    with pytest.raises(InputError, match="'seed' is missing"):
        load_tasks(bad)


def test_sampler_is_seeded(sampler):
    a = sampler.sample("zero-shot", np.random.default_rng(5))
    assert a == sampler.sample("zero-shot", np.random.default_rng(5))


@pytest.mark.parametrize("split", ["train", "normal", "abnormal-init", "zero-shot",
                                   "abnormal-zero-shot"])
def test_the_regression_planner_solves_sampled_tasks(sampler, split):
    from symplan.planners import get_planner

    for i in range(4):
        world, state, goal = sampler.initial_state(sampler.task(split, i))
        result = get_planner("regression").solve(world.to_problem(state, goal, prune=True),
                                                  time_limit=20)
        assert result.solved, (split, i, result.status)
        replay_plan(world, state, goal, result.plan)


def test_rejections_do_not_skew_the_number_of_predicates(sampler):
    """A goal the caller rejects is redrawn at the same size: a rejection that hits large goals
    far more often (here, like the plan-length cap: more than 14 units) leaves sizes uniform."""
    from collections import Counter

    from symplan.world.goals import sample_goal

    pool = sampler.pools["train"]
    available = {p.args[0]: 10 for p in pool if p.relation in ("INSIDE", "ON")}
    room = {p.args[1]: 30 for p in pool if p.relation in ("INSIDE", "ON")}
    present = {p.args[-1] for p in pool}
    rng = np.random.default_rng(0)
    sizes = Counter()
    for _ in range(450):
        goal = sample_goal(pool, rng, (2, 10), (1, 3), available, room, present,
                           satisfied=lambda g: g.units > 14)
        assert goal.units <= 14
        sizes[len(goal.predicates)] += 1
    # Uniform is 50 per size; redrawing the size on rejection leaves well under 25 at size 10.
    assert set(sizes) == set(range(2, 11))
    assert all(25 <= n <= 75 for n in sizes.values()), sizes
