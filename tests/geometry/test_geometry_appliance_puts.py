"""Puts into appliances: the first search of a put into a door's opening samples the whole
level and keeps the spots within the opening, so the lanes there are judged against the
jambs once (a level first narrowed to its opening lost them a second time: in a microwave
0.12 of its 0.47 m were left, too narrow for a hand's lane, and the item landed anywhere)."""

from __future__ import annotations

import math

import numpy as np
from first_spot import empty_open_microwave, first_spot

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.motion import BaseChecker
from symplan.geometry.primitives import (
    PUT_BACK,
    carry_config,
    opening,
    reach_stances,
    reaches_for,
)
from symplan.geometry.robot import MOUNT_Y
from symplan.geometry.scene import (
    _lane_free,
    _level_footprints,
    build_scene,
    find_spot,
    leaf_jambs,
    open_lanes,
)
from symplan.geometry.shapes import item_shape
from symplan.world import TaskSampler
from symplan.world.expert import oracle_plan


def test_a_cake_put_into_an_empty_microwave_stands_in_a_lane_behind_its_opening(
        world1, monkeypatch):
    state = world1.initial_state(seed=2)
    cake = next(i for i, c in state.items if c == "poundcake")
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        empty_open_microwave(ex)
        model = geo.models["microwave_1"]
        shape = geo.shapes[cake]
        grasp = next(g for g in shape.grasps if -0.8 < g.approach[2] < -0.3)  # pitched
        point = first_spot(ex, cake, grasp, monkeypatch)
        (region,) = model.regions_for("inside")
        local = tf.invert(geo.frame("microwave_1")) @ np.array([*point, 1.0])
        door = opening(model, region)
        assert abs(local[1] - door.center[1]) <= door.half[1] - min(shape.size[:2]) / 2 + 1e-9
        # The best spot has a hand's lane to the front (a cake 0.22 m long, held pitched,
        # had none there).
        jambs = leaf_jambs(model)
        others = open_lanes(_level_footprints(geo, "microwave_1", region), region, jambs)
        assert any(_lane_free((float(local[0]), float(local[1]), yaw), shape, region, others,
                              jambs) for yaw in (0.0, np.pi / 2))


def test_two_cupcakes_go_into_a_microwave_on_a_counter_one_behind_the_other():
    """Benchmark task 5 (normal split, scene 3): the first cupcake used to land at the front
    of the cavity (a front spot reached from the first stance won over a spot at the back
    reached from another; the straight-in headings lost to turned ones that meet the jamb),
    and the second then found no way past it."""
    sampler = TaskSampler()
    world, state, goal = sampler.initial_state(sampler.task_for("normal", 3, 1004097))
    plan = oracle_plan(world, state, goal).plan
    puts = [k for k, a in enumerate(plan) if a.startswith("(putin cupcake")][:2]
    assert len(puts) == 2 and puts[1] < 10, plan
    with GroundedExecutor(world, state, seed=5) as ex:
        for k, action in enumerate(plan[:puts[1] + 1]):
            step, state = ex.step(state, action, upcoming=plan[k + 1:])
            assert step.ok and not step.disagreements, (action, step.reason)
        geo = ex.geo
        inside = [i for i in geo.in_world if geo.support_of(i) == ("microwave_1", "inside")]
        assert len([i for i in inside if i.startswith("cupcake")]) == 2


def test_a_put_into_a_cavity_prefers_the_heading_that_brings_the_hand_straight_in(world1):
    shape = item_shape("cupcake", world1.catalogue["cupcake"].size)
    with build_scene(world1.scene, None) as geo:
        inv = tf.invert(geo.frame("microwave_1"))
        for seed in range(8):
            pose = find_spot(geo, "microwave_1", "inside", shape, np.random.default_rng(seed),
                             yaws=[0.0, 0.25, -0.25], keep_front=PUT_BACK,
                             straight_first=True)
            local = inv @ pose
            assert abs(math.atan2(local[1, 0], local[0, 0])) < 1e-6, seed


def test_a_stance_the_travel_box_refuses_close_in_is_backed_off_straight(world1):
    """With an item carried, the box around the robot keeps it from standing close in front
    of the raised microwave: the straight stance, backed off until the box is free, is
    offered too (before, only stances far to the side were)."""
    state = world1.initial_state(seed=2)
    cup = next(i for i, c in state.items if c == "cupcake")
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo, robot = ex.geo, ex.robot
        geo.set_door("microwave_1", geo.models["microwave_1"].leaves[0].open_angle)
        shape = geo.shapes[cup]
        grasp = next(g for g in shape.grasps if -0.8 < g.approach[2] < -0.3)
        geo.lift_item(cup)
        robot.attach("right", cup, shape, grasp)
        robot.set_arm("right", carry_config(geo, robot, "right", grasp, cup, ex.rng))
        frame = geo.frame("microwave_1")
        (region,) = geo.models["microwave_1"].regions_for("inside")
        point = (frame @ np.array([-0.05, 0.0, region.center[2] + 0.04, 1.0]))[:3]
        target_z = float(point[2])
        backed: list = []
        stances = reach_stances(geo, robot, "microwave_1", point, "right",
                                reaches_for(robot, target_z, "inside"), backed=backed)
        inv = tf.invert(frame)
        checker = BaseChecker(geo, robot)
        straight = []
        for x, y, yaw in stances + backed:
            local = inv @ np.array([x, y, 0.0, 1.0])
            turn = (yaw - tf.yaw_of(frame) - math.pi + math.pi) % (2 * math.pi) - math.pi
            assert checker.valid(x, y, yaw)
            # straight in front, the right shoulder in line with the point
            if abs(turn) < 1e-6 and abs(local[1] - (-0.0 - MOUNT_Y)) < 1e-6:
                straight.append(local[0])
        assert straight, stances

