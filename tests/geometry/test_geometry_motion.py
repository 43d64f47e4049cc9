"""OMPL motion planning: paths are collision-free when re-checked four times finer than they
were planned, queries are deterministic under a seed, the resolution is derived from metres and
radians, OMPL stays quiet and leaks nothing at exit."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from symplan.geometry import collision as col
from symplan.geometry import transforms as tf
from symplan.geometry.motion import (
    ArmChecker,
    BaseChecker,
    MotionConfig,
    MotionFailure,
    MotionPath,
    MotionPlanner,
    arm_segment,
    base_segment,
    check_order,
    densify,
    resolution_fraction,
    wrap,
)
from symplan.geometry.primitives import approach_poses
from symplan.geometry.robot import MobileManipulator
from symplan.geometry.scene import build_scene


@pytest.fixture(scope="module")
def kitchen(world1):
    state = world1.initial_state(seed=4)
    geo = build_scene(world1.scene, state, rng=np.random.default_rng(0))
    robot = MobileManipulator(geo.client)
    yield geo, robot
    geo.close()


def test_resolution_fraction():
    assert resolution_fraction(0.02, 10.0) == pytest.approx(0.002)
    assert resolution_fraction(5.0, 1.0) == 1.0
    assert sorted(check_order(9)) == list(range(9)) and check_order(9)[0] == 8


def _turned(angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    rot = np.zeros((len(angles), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    return rot


def test_plane_test_agrees_with_the_3d_separating_axis_test():
    """The base checker's four-axis test of upright boxes gives what the 15-axis test gives
    (for pairs whose heights overlap), upside-down boxes included."""
    rng = np.random.default_rng(0)
    n = 20000
    a, b = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    ra, rb = _turned(a), _turned(b)
    flipped = rng.random(n) < 0.3
    rb[flipped] = rb[flipped] @ np.diag([1.0, -1.0, -1.0])
    assert col.upright(rb).all() and not col.upright(rb @ tf.rot_x(0.3)[:3, :3]).any()
    ca = np.c_[rng.uniform(-1, 1, (n, 2)), np.full(n, 0.5)]
    cb = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(0.0, 1.0, n)]
    ha, hb = np.broadcast_to([0.3, 0.31, 0.54], (n, 3)), rng.uniform(0.01, 0.6, (n, 3))
    heights = np.abs(cb[:, 2] - ca[:, 2]) <= ha[:, 2] + hb[:, 2]
    full = col.obb_overlap(ca, ra, ha, cb, rb, hb)
    plane = col.rect_overlap(ca, np.cos(a), np.sin(a), ha, cb, rb, hb) & heights
    assert 0.1 < full.mean() < 0.9 and np.array_equal(full, plane)


def test_cropped_base_checker_is_exact_inside_its_window(kitchen):
    geo, robot = kitchen
    checker = BaseChecker(geo, robot)
    rng = np.random.default_rng(2)
    lo, hi = np.array([0.8, 0.8]), np.array([3.2, 2.4])
    states = np.c_[rng.uniform(lo, hi, (400, 2)), rng.uniform(-np.pi, np.pi, 400)]
    full = [checker.valid(*s) for s in states]
    with checker.cropped(lo, hi):
        assert len(checker.obstacles) < len(checker.all_boxes)
        cropped = [checker.valid(*s) for s in states]
    assert cropped == full and 0 < sum(full) < len(full)


def test_base_path_is_collision_free_at_finer_resolution(kitchen):
    geo, robot = kitchen
    rng = np.random.default_rng(0)
    start = approach_poses(geo, robot, "sink_1", rng, count=1)[0]
    goal = approach_poses(geo, robot, "fridge_1", rng, count=1)[0]
    robot.set_base(*start)
    config = MotionConfig(base_step=0.04, base_yaw_step=0.08)
    result = MotionPlanner(config).plan_base(geo, robot, goal, rng)
    assert isinstance(result, MotionPath), getattr(result, "reason", "")
    path = result.waypoints
    assert np.allclose(path[0][:2], start[:2]) and np.allclose(path[-1][:2], goal[:2])
    assert abs(wrap(path[0][2] - start[2])) < 1e-9 and abs(wrap(path[-1][2] - goal[2])) < 1e-9
    steps = np.abs(np.diff(path[:, :2], axis=0)).max()
    assert steps <= config.base_step + 1e-9
    checker = BaseChecker(geo, robot)
    fine = densify(path, lambda a, b: base_segment(a, b, config.base_step / 4,
                                                   config.base_yaw_step / 4))
    assert all(checker.valid(*p) for p in fine)


def test_arm_path_is_collision_free_at_finer_resolution(kitchen):
    geo, robot = kitchen
    rng = np.random.default_rng(1)
    robot.set_base(*approach_poses(geo, robot, "kitchentable_1", rng, count=1)[0])
    robot.set_lift(0.3)
    arm = robot.arms["right"]
    target = robot.base_pose() @ tf.make(tf.rot_y(np.pi), (0.55, -0.1, 0.95))
    goal = arm.ik(target, rng, restarts=20)
    assert goal is not None
    config = MotionConfig(arm_step=0.04)
    checker = ArmChecker(geo, robot, "right")
    result = MotionPlanner(config).plan_arm(geo, robot, "right", goal, rng, checker=checker)
    assert isinstance(result, MotionPath), getattr(result, "reason", "")
    path = result.waypoints
    assert np.allclose(path[0], arm.q) and np.allclose(path[-1], goal)
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).max() <= config.arm_step + 1e-9
    fine = densify(path, lambda a, b: arm_segment(a, b, config.arm_step / 4))
    assert all(checker.valid(q) for q in fine)


def test_arm_planner_goes_around_an_obstacle(kitchen):
    """A goal the straight line cannot reach: RRTConnect must be used, and its path checks."""
    geo, robot = kitchen
    rng = np.random.default_rng(7)
    robot.set_base(*approach_poses(geo, robot, "fridge_1", rng, count=1)[0])
    arm = robot.arms["left"]
    checker = ArmChecker(geo, robot, "left")
    planner = MotionPlanner(MotionConfig(arm_step=0.05, time_limit=5.0))
    found = None
    for _ in range(200):
        q = rng.uniform(arm.chain.lower, arm.chain.upper)
        line = planner.arm_segment(arm.q, q)
        if checker.valid(q) and not checker.valid_batch(line):
            found = q
            break
    assert found is not None
    result = planner.plan_arm(geo, robot, "left", found, rng, checker=checker)
    assert isinstance(result, MotionPath) and result.planner == "RRTConnect"
    fine = densify(result.waypoints, lambda a, b: arm_segment(a, b, 0.05 / 4))
    assert all(checker.valid(q) for q in fine)


def test_planning_is_deterministic_under_a_seed(kitchen):
    geo, robot = kitchen
    rng = np.random.default_rng(3)
    start = approach_poses(geo, robot, "stove_1", rng, count=1)[0]
    goal = approach_poses(geo, robot, "kitchentable_1", rng, count=1)[0]
    paths = []
    for _ in range(2):
        robot.set_base(*start)
        result = MotionPlanner().plan_base(geo, robot, goal, np.random.default_rng(11))
        assert isinstance(result, MotionPath)
        paths.append(result.waypoints)
    assert np.array_equal(paths[0], paths[1])


def _detour_goal(geo, robot, checker, planner, rng):
    """A free arm goal that the straight line from the tuck cannot reach (so OMPL plans)."""
    arm = robot.arms["left"]
    for _ in range(200):
        q = rng.uniform(arm.chain.lower, arm.chain.upper)
        if checker.valid(q) and not checker.valid_batch(planner.arm_segment(arm.q, q)):
            return q
    raise AssertionError("no detour goal found")


def test_arm_planning_is_deterministic_and_load_independent(kitchen):
    """The same seed gives the same path, whatever the wall-clock limit: planning stops on a
    budget of checked states, the time limit is only a safety net."""
    geo, robot = kitchen
    robot.set_base(*approach_poses(geo, robot, "fridge_1", np.random.default_rng(7), count=1)[0])
    checker = ArmChecker(geo, robot, "left")
    planner = MotionPlanner(MotionConfig(arm_step=0.05))
    goal = _detour_goal(geo, robot, checker, planner, np.random.default_rng(5))
    paths = []
    for limit in (30.0, 60.0, 30.0):
        config = MotionConfig(arm_step=0.05, time_limit=limit)
        result = MotionPlanner(config).plan_arm(geo, robot, "left", goal,
                                                np.random.default_rng(11), checker=checker)
        assert isinstance(result, MotionPath) and result.planner == "RRTConnect"
        paths.append(result.waypoints)
    assert all(np.array_equal(paths[0], p) for p in paths[1:])
    other = MotionPlanner(MotionConfig(arm_step=0.05)).plan_arm(
        geo, robot, "left", goal, np.random.default_rng(12), checker=checker)
    assert isinstance(other, MotionPath) and not np.array_equal(other.waypoints, paths[0])


def test_budget_bounds_the_search(kitchen):
    """A budget too small for the query: the planner gives up after it, and says so."""
    geo, robot = kitchen
    robot.set_base(*approach_poses(geo, robot, "fridge_1", np.random.default_rng(7), count=1)[0])
    checker = ArmChecker(geo, robot, "left")
    planner = MotionPlanner(MotionConfig(arm_step=0.05, max_checks=30, simplify=False))
    goal = _detour_goal(geo, robot, checker, planner, np.random.default_rng(5))
    before = checker.checks
    result = planner.plan_arm(geo, robot, "left", goal, np.random.default_rng(0),
                              checker=checker)
    assert isinstance(result, MotionFailure), "solved in 30 checks: pick a harder query"
    assert "30 checked states" in result.reason
    # The condition is looked at between iterations: one extension may overshoot.
    assert checker.checks - before < 30 + 400


def test_bad_queries_fail_with_a_reason(kitchen):
    geo, robot = kitchen
    rng = np.random.default_rng(0)
    robot.set_base(*approach_poses(geo, robot, "sink_1", rng, count=1)[0])
    inside_fridge = geo.frame("fridge_1")[:3, 3]
    result = MotionPlanner().plan_base(geo, robot, (inside_fridge[0], inside_fridge[1], 0.0), rng)
    assert isinstance(result, MotionFailure) and "collides with" in result.reason
    # It names the fridge, or what stands in it (the first things the box meets).
    hits = result.reason.split("collides with ")[-1].split(", ")
    assert all(h.startswith("fridge_1") or (geo.support_of(h) or ("",))[0] == "fridge_1"
               for h in hits), result.reason
    result = MotionPlanner().plan_base(geo, robot, (100.0, 0.0, 0.0), rng)
    assert isinstance(result, MotionFailure) and "outside" in result.reason
    with pytest.raises(ValueError, match="unknown planner"):
        MotionPlanner(MotionConfig(planner="NoSuchPlanner"))


def test_other_planner_selectable(kitchen):
    geo, robot = kitchen
    rng = np.random.default_rng(4)
    start = approach_poses(geo, robot, "counter_1", rng, count=1)[0]
    goal = approach_poses(geo, robot, "dishwasher_1", rng, count=1)[0]
    robot.set_base(*start)
    result = MotionPlanner(MotionConfig(planner="RRT")).plan_base(geo, robot, goal, rng)
    assert isinstance(result, MotionPath)


def test_ompl_is_quiet_and_leaks_nothing():
    code = textwrap.dedent("""
        import numpy as np
        from symplan.world import HouseholdWorld, load_scene
        from symplan.geometry.scene import build_scene
        from symplan.geometry.robot import MobileManipulator
        from symplan.geometry.motion import MotionPlanner
        from symplan.geometry.primitives import room_pose
        scene = load_scene(1)
        geo = build_scene(scene, None)
        robot = MobileManipulator(geo.client)
        planner = MotionPlanner()
        rng = np.random.default_rng(0)
        robot.set_base(*room_pose(geo, robot, "kitchen", rng))
        result = planner.plan_base(geo, robot, room_pose(geo, robot, "bathroom", rng), rng)
        print("PLANNED", type(result).__name__, getattr(result, "reason", result.planner))
        geo.close()
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert "PLANNED MotionPath RRTConnect" in out.stdout
    text = out.stdout + out.stderr
    for noise in ("leaked", "Info:", "Warning:", "Error:", "Debug:"):
        assert noise not in text, text
