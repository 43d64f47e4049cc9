"""Plates into a dishwasher: flat, a 0.24 m plate takes a level's whole reachable depth, so
a third one found no spot in a two-level dishwasher (benchmark task 5). It now stands on
edge behind a flat one (``scene.find_edge_spot``, ``Manipulator._stand_and_place``), its well
to the front, held by a rim pinch taken again from above; and a plate put into a sink's
basin goes into a corner, where a second one fits beside it (``find_spot(pack=True)``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import STABLE_DRIFT, Pose, PrimitiveFailure
from symplan.geometry.scene import (
    GAP,
    edge_rotations,
    find_edge_spot,
    find_spot,
    packing_gap,
    resting_half,
    spot_half,
)
from symplan.geometry.shapes import item_shape
from symplan.world import TaskSampler
from symplan.world.expert import oracle_plan


@pytest.fixture(scope="module")
def third_plate():
    """Benchmark task 5 (normal split, scene 3) symbolically up to its last action, the put
    of a third plate into the dishwasher; in the scene the two plates already inside lie
    flat at the front of its two levels, where the robot's flat puts left them."""
    sampler = TaskSampler()
    world, state, goal = sampler.initial_state(sampler.task_for("normal", 3, 1004097))
    plan = oracle_plan(world, state, goal).plan
    assert plan[-1] == "(putin plate_3 dishwasher_1 left)", plan
    for action in plan[:-1]:
        state = world.apply(state, action)
    ex = GroundedExecutor(world, state, seed=5)
    geo = ex.geo
    frame = geo.frame("dishwasher_1")
    levels = geo.models["dishwasher_1"].regions_for("inside")
    for item, region, (x, y) in zip(("plate_4", "plate_1"), levels,
                                    ((0.105, 0.014), (0.131, -0.025)), strict=True):
        z = region.center[2] + geo.shapes[item].half_height + GAP
        geo.set_item_pose(item, frame @ tf.make(tf.rot_z(-math.pi / 2), (x, y, z)))
    yield ex
    ex.close()


def test_a_plate_on_edge_stands_on_a_facet_and_counts_as_inside(third_plate):
    ex = third_plate
    geo = ex.geo
    shape = geo.shapes["plate_3"]
    upper = geo.models["dishwasher_1"].regions_for("inside")[1]
    pose = find_edge_spot(geo, "dishwasher_1", shape, np.random.default_rng(0), (upper,))
    assert pose is not None
    local = tf.invert(geo.frame("dishwasher_1")) @ pose
    assert abs(local[0, 2] - 1.0) < 1e-9  # the well faces the front
    hx, hy, hz = resting_half(shape, local[:3, :3])
    assert hx == pytest.approx(0.015) and hz == pytest.approx(0.12)
    assert local[2, 3] - hz == pytest.approx(upper.center[2] + GAP)
    moved, turned = geo.settle_drift("plate_3", pose)
    assert moved <= STABLE_DRIFT[0] and turned <= STABLE_DRIFT[1]
    # a rim pinch from above comes in level from the front there
    rim = next(g for g in shape.grasps if g.item_T_grasp[2, 2] < -0.99)
    approach = (local @ rim.item_T_grasp)[:3, 2]
    assert approach == pytest.approx([-1.0, 0.0, 0.0], abs=1e-9)
    for rotation in edge_rotations():  # every facet at the bottom: the ring stands on it
        assert resting_half(shape, rotation)[2] == pytest.approx(0.12)


def test_the_third_plate_goes_in_on_edge_where_flat_it_finds_no_spot(third_plate):
    ex = third_plate
    geo, m = ex.geo, ex.manipulator
    start = Pose.of(ex.robot)
    motion = m._stand_and_place("plate_3", "dishwasher_1", "inside", "left")
    release = [seg for seg in motion.segments if seg.kind == "release"][-1]
    local = tf.invert(geo.frame("dishwasher_1")) @ release.pose
    assert abs(local[2, 2]) < 1e-6  # on edge
    holding = geo.item_poses["plate_3"].copy()
    geo.drop_item("plate_3", release.pose)
    try:
        assert geo.support_of("plate_3") == ("dishwasher_1", "inside")
        assert not geo.colliding_owners(geo.item_objects("plate_3", release.pose),
                                        frozenset({"plate_3"}))
    finally:
        geo.lift_item("plate_3")
        geo.set_item_pose("plate_3", holding)
    start.restore(ex.robot)  # (as the executor does after planning)
    # flat, the plate finds no way in (``place`` then stands it on edge)
    with pytest.raises(PrimitiveFailure) as flat:
        m._place_flat("plate_3", "dishwasher_1", "inside", "left")
    assert flat.value.kind in ("no_space", "unreachable")


def test_plates_in_a_basin_go_into_corners_and_two_fit(world1):
    shape = item_shape("plate", world1.catalogue["plate"].size)
    assert spot_half(shape, 0.5) == (0.12, 0.12)  # its circle, not the box turned
    state = world1.initial_state(seed=2)
    plate = next(i for i, c in state.items if c == "plate")
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        (basin,) = geo.models["sink_1"].regions_for("inside")
        rng = np.random.default_rng(3)
        first = find_spot(geo, "sink_1", "inside", shape, rng, pack=True, round_dish=True)
        assert first is not None
        local = tf.invert(geo.frame("sink_1")) @ first
        spot = (float(local[0, 3]), float(local[1, 3]), 0.0)
        assert packing_gap(spot, (0.12, 0.12), basin, []) < 0.02
        geo.set_item_pose(plate, first)
        second = find_spot(geo, "sink_1", "inside", shape, rng, pack=True, round_dish=True)
        assert second is not None
        assert geo.support_of(plate) == ("sink_1", "inside")
