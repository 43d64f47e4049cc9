"""Grabs out of real shelves: a plate on a 0.3 m cabinet level (taken by a rim pinch pitched
along the rim), a milk carton at the back of a fridge level behind a pancake (the hand passes
over low items), and the placement that keeps a hand's lane to every item it can."""

from __future__ import annotations

import numpy as np

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import approach_poses
from symplan.geometry.robot import GRASP_LINK, HAND_LINK, MobileManipulator
from symplan.geometry.scene import (
    _clear_lanes,
    _level_footprints,
    build_scene,
    find_spot,
    half_footprint,
    hand_lanes,
    leaf_jambs,
    open_lanes,
)
from symplan.geometry.shapes import DISH_PITCH, item_shape
from symplan.world.placement import slot_position


def _only_on_level(geo, furniture: str, region, keep: str, local_xy) -> None:
    """Take every other item off ``region`` of ``furniture`` (out of the collision world)
    and stand ``keep`` at ``local_xy`` on it."""
    inv = tf.invert(geo.frame(furniture))
    for other in list(geo.in_world):
        local = inv @ geo.item_poses[other]
        bottom = local[2, 3] - geo.shapes[other].half_height
        if other != keep and geo.support_of(other) == (furniture, "inside") \
                and abs(bottom - region.center[2]) < 0.05:
            geo.lift_item(other)
    z = region.center[2] + geo.shapes[keep].half_height + 0.001
    geo.set_item_pose(keep, geo.frame(furniture) @ tf.translation(local_xy[0], local_xy[1], z))


def _open_and_stand_before(ex, furniture: str) -> None:
    """Open ``furniture``'s doors and stand the robot in front of it (geometry only: the
    grab below is planned from there)."""
    geo = ex.geo
    geo.set_door(furniture, geo.models[furniture].leaves[0].open_angle)
    ex.robot.set_base(*approach_poses(geo, ex.robot, furniture, ex.rng, count=1)[0])


def test_a_plate_on_a_cabinet_level_is_taken_by_a_pitched_rim_pinch(world1):
    state = world1.initial_state(seed=3)
    assert state.holder_of("plate_1") == "cabinet_1"
    with GroundedExecutor(world1, state, seed=0) as ex:
        _open_and_stand_before(ex, "cabinet_1")
        low = ex.geo.models["cabinet_1"].regions_for("inside")[0]
        assert low.clearance <= 0.31  # the kitchen cabinet's level: too low for an upright hand
        _only_on_level(ex.geo, "cabinet_1", low, "plate_1", (low.half[0] - 0.13, -0.15))
        motion = ex.manipulator.grab("plate_1", "cabinet_1", "right")
        (attach,) = [s for s in motion.segments if s.kind == "attach"]
        pitched = f"p{round(np.degrees(DISH_PITCH))}"
        assert attach.item == "plate_1" and pitched in attach.grasp.label


def test_a_milk_at_the_back_of_a_fridge_level_is_taken_over_a_pancake(world1):
    state = world1.initial_state(seed=3)
    with GroundedExecutor(world1, state, seed=0) as ex:
        _open_and_stand_before(ex, "fridge_1")
        geo = ex.geo
        level = geo.models["fridge_1"].regions_for("inside")[2]
        back = -level.half[0] + 0.06
        _only_on_level(geo, "fridge_1", level, "milk_1", (back, -0.1))
        pancake = next(i for i, c in state.items if c == "pancake")
        z = level.center[2] + geo.shapes[pancake].half_height + 0.001
        front = level.half[0] - 0.09
        geo.drop_item(pancake, geo.frame("fridge_1") @ tf.translation(front, -0.1, z))
        # The carton's lane to the front is clear: the pancake is below the hand.
        shape = geo.shapes["milk_1"]
        others = [f for f in _level_footprints(geo, "fridge_1", level) if f[0] > back + 0.05]
        jambs = leaf_jambs(geo.models["fridge_1"])
        hx, hy = half_footprint(shape, 0.0)
        assert _clear_lanes(back - hx, hand_lanes(shape, -0.1, hy), level, others, jambs)
        motion = ex.manipulator.grab("milk_1", "fridge_1", "right")
        assert any(s.kind == "attach" and s.item == "milk_1" for s in motion.segments)


def test_pitched_rim_pinches_close_across_the_wall_and_clear_the_shelf(world1):
    """The fingers close radially across the rim (as the upright pinch does), the approach
    leans along the rim, and the open hand stays above the shelf the plate stands on."""
    shape = item_shape("plate", world1.catalogue["plate"].size)
    pitched = [g for g in shape.grasps if "p" in g.label.rstrip("~").split("rim")[1]]
    assert len(pitched) == 32
    with build_scene(world1.scene, None) as geo:
        robot = MobileManipulator(geo.client)
        chain = robot.chain
        for g in pitched:
            t = g.item_T_grasp
            radial = t[:3, 3] * [1, 1, 0] / np.linalg.norm(t[:2, 3])
            assert abs(abs(float(t[:3, 1] @ radial)) - 1.0) < 1e-9  # closing: radial
            assert abs(float(t[2, 2]) + np.cos(DISH_PITCH)) < 1e-9  # approach: pitched
            hand = t @ tf.invert(chain.after7[GRASP_LINK]) @ chain.after7[HAND_LINK]
            lowest = min(float(s.extreme_points(hand)[:, 2].min())
                         for s in chain.shapes[HAND_LINK])
            assert lowest > -shape.size[2] / 2, g.label


def test_items_go_on_the_level_of_their_slot_and_keep_a_lane(world1):
    """The plinth raises the geometric levels over the symbolic ones: an item still goes to
    the level its slot names. Placement leaves most items in containers a hand's lane."""
    fridge = world1.scene.piece("fridge_1")
    shape = item_shape("milk", world1.catalogue["milk"].size)
    rng = np.random.default_rng(0)
    with build_scene(world1.scene, None) as geo:
        regions = geo.models["fridge_1"].regions_for("inside")
        per_level = -(-fridge.capacity // len(regions))
        for level in range(len(regions)):
            hint = slot_position(fridge, level * per_level, shape.size, "inside")
            pose = find_spot(geo, "fridge_1", "inside", shape, rng, hint=hint)
            local = tf.invert(geo.frame("fridge_1")) @ pose
            bottom = local[2, 3] - shape.half_height
            assert abs(bottom - regions[level].center[2]) < 0.01, level
    reachable = total = 0
    for seed in (3, 4):
        with build_scene(world1.scene, world1.initial_state(seed=seed),
                         rng=np.random.default_rng(seed)) as geo:
            for fid, model in geo.models.items():
                jambs = leaf_jambs(model)
                for region in model.regions_for("inside") if model.leaves else ():
                    footprints = _level_footprints(geo, fid, region)
                    for k, f in enumerate(footprints):
                        others = open_lanes(footprints[:k] + footprints[k + 1:], region, jambs)
                        total += 1
                        reachable += bool(_clear_lanes(f[0], f[5], region, others, jambs))
    assert total > 20 and reachable >= 0.8 * total, (reachable, total)


def test_placement_draws_once_from_the_callers_generator(world1):
    """However many samples the shelves take, building a scene takes one draw from ``rng``:
    what the caller samples next does not depend on the placement."""
    rng = np.random.default_rng(11)
    with build_scene(world1.scene, world1.initial_state(seed=4), rng=rng):
        pass
    expected = np.random.default_rng(11)
    expected.integers(2**63)
    assert rng.random() == expected.random()
