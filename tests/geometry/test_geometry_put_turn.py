"""A held item's heading is fixed by its grasp (the hand comes straight in): where no spot in
a container fits that heading, the put sets the item down on a top nearby turned, takes it
again by a side a quarter turn round and puts it in (``Manipulator._turn_and_place``)."""

from __future__ import annotations

import math

import numpy as np

from symplan.geometry import primitives
from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import approach_poses, carry_config
from symplan.world import TaskSampler


def _stove_with_two_cakes_at_its_front():
    """The stove of benchmark task 4 (normal split, scene 2) with pound cakes at its front,
    left and right, 0.185 m apart, and a plate at its back: the chicken, held by its long
    side, is 0.24 m wide there and finds no spot; by its short side (0.18 m) it does."""
    sampler = TaskSampler()
    world, state, _goal = sampler.initial_state(sampler.task_for("normal", 2, 1030782))
    ex = GroundedExecutor(world, state, seed=4)
    geo, robot = ex.geo, ex.robot
    frame = geo.frame("stove_1")
    (region,) = geo.models["stove_1"].regions_for("inside")
    for item in list(geo.in_world):
        if geo.support_of(item) == ("stove_1", "inside"):
            geo.lift_item(item)
            geo.set_item_pose(item, tf.translation(0.0, 0.0, -5.0))
    cakes = [i for i, c in state.items if c == "poundcake"][:3]
    for cake, (y, k) in zip(cakes, ((-0.14, 0), (-0.14, 1), (0.115, 0)), strict=True):
        half = geo.shapes[cake].half_height
        z = region.center[2] + 0.001 + half + k * (2 * half + 0.001)
        geo.lift_item(cake)
        geo.drop_item(cake, frame @ tf.translation(0.14, y, z))
    # ... and a plate at its back: for the chicken held by its long side no spot is left
    plate = next(i for i, c in state.items if c == "plate")
    geo.lift_item(plate)
    geo.drop_item(plate, frame @ tf.translation(
        -0.14, 0.0, region.center[2] + 0.001 + geo.shapes[plate].half_height))
    chicken = next(i for i, c in state.items if c == "chicken")
    geo.set_door("stove_1", geo.models["stove_1"].leaves[0].open_angle)
    shape = geo.shapes[chicken]
    grasp = next(g for g in shape.grasps if g.label == "edge1-")
    geo.lift_item(chicken)
    robot.attach("right", chicken, shape, grasp)
    robot.set_base(*approach_poses(geo, robot, "stove_1", ex.rng, count=1)[0])
    robot.set_arm("right", carry_config(geo, robot, "right", grasp, chicken, ex.rng))
    return ex, chicken, grasp


def test_turned_grasps_are_a_quarter_turn_round_and_only_for_an_oblong_item():
    sampler = TaskSampler()
    world, state, _goal = sampler.initial_state(sampler.task_for("normal", 2, 1030782))
    with GroundedExecutor(world, state, seed=0) as ex:
        geo = ex.geo
        chicken = next(i for i, c in state.items if c == "chicken")
        shape = geo.shapes[chicken]
        grasp = next(g for g in shape.grasps if g.label == "edge1-")
        groups = primitives.turned_grasps(geo, shape, grasp, "stove_1", "inside")
        assert {round(math.degrees(d)) for d, _ in groups} == {90, -90}
        for _delta, grasps in groups:
            assert all(abs(g.approach[1]) < 1e-6 for g in grasps)  # along the long side
        cup = next(i for i, c in state.items if c == "cupcake")
        assert primitives.turned_grasps(geo, geo.shapes[cup], geo.shapes[cup].grasps[0], "stove_1",
                             "inside") == []


def test_a_chicken_that_fits_the_stove_only_turned_is_turned_and_put_in():
    ex, chicken, grasp = _stove_with_two_cakes_at_its_front()
    with ex:
        motion = ex.manipulator.place(chicken, "stove_1", "inside", "right")
        releases = [seg for seg in motion.segments if seg.kind == "release"]
        attaches = [seg for seg in motion.segments if seg.kind == "attach"]
        assert len(releases) == 2 and len(attaches) == 1  # set down, taken again, put in
        taken = attaches[0].grasp
        a, b = grasp.approach, taken.approach
        assert abs(float(np.dot(a, b))) < 0.2  # a quarter turn round
        geo = ex.geo
        local = tf.invert(geo.frame("stove_1")) @ releases[-1].pose
        (region,) = geo.models["stove_1"].regions_for("inside")
        assert abs(local[2, 3] - geo.shapes[chicken].half_height - region.center[2]) < 0.01
        # the long side now runs front to back
        assert abs(local[0, 0]) > 0.95
