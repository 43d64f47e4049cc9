"""The exact base check: where the travel box touches something, the robot's own solids
decide, so a robot with its arm out over a table can drive away from it (the box alone
refuses the start), and every state it calls free is free for the robot itself."""

from __future__ import annotations

import numpy as np
import pytest

from symplan.geometry import collision as col
from symplan.geometry import transforms as tf
from symplan.geometry.motion import (
    ArmChecker,
    BaseChecker,
    ExactBaseChecker,
    MotionConfig,
    MotionFailure,
    MotionPath,
    MotionPlanner,
    base_segment,
    densify,
    wrap,
)
from symplan.geometry.primitives import Manipulator, approach_poses, room_pose
from symplan.geometry.robot import MobileManipulator
from symplan.geometry.scene import build_scene


@pytest.fixture(scope="module")
def reaching(world1):
    """The robot at the kitchen table, its right hand out 0.6 m, as close as the travel box
    lets it stand: one step closer and only the box touches the table."""
    state = world1.initial_state(seed=4)
    geo = build_scene(world1.scene, state, rng=np.random.default_rng(0))
    robot = MobileManipulator(geo.client)
    rng = np.random.default_rng(1)
    robot.set_base(*approach_poses(geo, robot, "kitchentable_1", rng, count=1)[0])
    robot.set_lift(0.3)
    arm = robot.arms["right"]
    q = arm.ik(robot.base_pose() @ tf.make(tf.rot_y(np.pi), (0.6, -0.1, 1.0)), rng, restarts=20)
    assert q is not None
    robot.set_arm("right", q)
    # Up to the table until the box touches it (its hand is over the top by then).
    box = BaseChecker(geo, robot)
    x, y, yaw = robot.base
    for d in np.arange(0.0, 0.4, 0.02):
        if not box.valid(x + d * np.cos(yaw), y + d * np.sin(yaw), yaw):
            robot.set_base(x + d * np.cos(yaw), y + d * np.sin(yaw), yaw)
            break
    yield geo, robot
    geo.close()


def _robot_free(geo, robot, pose) -> bool:
    """The robot moved to ``pose``, each of its solids checked against the scene."""
    saved = robot.base.copy()
    robot.set_base(*pose)
    try:
        body = not any(col.any_collision(geo.manager, obj) for obj in robot.body_objects.values())
        return body and all(ArmChecker(geo, robot, side).valid(arm.q)
                            for side, arm in robot.arms.items())
    finally:
        robot.set_base(*saved)


def test_exact_check_is_the_robots_own_and_frees_what_the_box_only_touches(reaching):
    geo, robot = reaching
    box, exact = BaseChecker(geo, robot), ExactBaseChecker(geo, robot)
    x, y, yaw = robot.base
    rng = np.random.default_rng(3)
    states = np.c_[x + rng.uniform(-0.6, 0.6, 150), y + rng.uniform(-0.6, 0.6, 150),
                   yaw + rng.uniform(-0.8, 0.8, 150)]
    by_box = [box.valid(*s) for s in states]
    by_exact = [exact.valid(*s) for s in states]
    by_robot = [_robot_free(geo, robot, s) for s in states]
    assert by_exact == by_robot
    assert all(e for b, e in zip(by_box, by_exact, strict=True) if b)  # the box is a prefilter
    freed = sum(e and not b for b, e in zip(by_box, by_exact, strict=True))
    assert freed >= 5 and sum(not e for e in by_exact) >= 5
    assert not box.valid(*robot.base) and exact.valid(*robot.base)


def test_a_drive_the_box_refuses_is_planned_with_the_robots_solids(reaching):
    geo, robot = reaching
    start = robot.base.copy()
    goal = approach_poses(geo, robot, "sink_1", np.random.default_rng(0), count=1)[0]
    boxed = MotionPlanner(MotionConfig(exact_base=False)).plan_base(
        geo, robot, goal, np.random.default_rng(0))
    assert isinstance(boxed, MotionFailure) and "start pose collides" in boxed.reason
    config = MotionConfig()
    result = MotionPlanner(config).plan_base(geo, robot, goal, np.random.default_rng(0))
    assert isinstance(result, MotionPath), getattr(result, "reason", "")
    first = result.waypoints[0]
    assert np.allclose(first[:2], start[:2]) and abs(wrap(first[2] - start[2])) < 1e-9
    assert np.array_equal(robot.base, start)
    fine = densify(result.waypoints, lambda a, b: base_segment(
        a, b, config.base_step / 4, config.base_yaw_step / 4))
    exact = ExactBaseChecker(geo, robot)
    assert all(exact.valid(*p) for p in fine)
    assert all(_robot_free(geo, robot, p) for p in fine[:: max(1, len(fine) // 40)])


def test_a_walk_stands_where_only_the_robot_fits_when_the_box_fits_nowhere(world1, monkeypatch):
    """The hand out to the side at table height: in front of the kitchen cabinet no stance
    is free for the travel box, one is for the robot, and the walk drives there."""
    state = world1.initial_state(seed=4)
    geo = build_scene(world1.scene, state, rng=np.random.default_rng(0))
    try:
        robot = MobileManipulator(geo.client)
        robot.set_base(2.0, 2.0, 0.0)
        robot.set_lift(0.3)
        target = robot.base_pose() @ tf.make(tf.rot_y(np.pi), (0.5, -0.5, 0.9))
        q = robot.arms["right"].ik(target, np.random.default_rng(1), restarts=20)
        assert q is not None
        robot.set_arm("right", q)
        robot.set_base(*room_pose(geo, robot, "kitchen", np.random.default_rng(0),
                                  checker=ExactBaseChecker(geo, robot)))
        assert approach_poses(geo, robot, "cabinet_1", np.random.default_rng(0)) == []
        # The walk keeps the arm as it is (its travel posture would fold it in).
        monkeypatch.setattr(Manipulator, "_travel_posture", lambda self, motion: None)
        manipulator = Manipulator(geo, robot, MotionPlanner(MotionConfig()),
                                  np.random.default_rng(0))
        motion = manipulator.walk_to_furniture("cabinet_1")
        end = motion.base_path()[-1]
        assert ExactBaseChecker(geo, robot).valid(*end) and _robot_free(geo, robot, end)
        assert not BaseChecker(geo, robot).valid(*end)
    finally:
        geo.close()
