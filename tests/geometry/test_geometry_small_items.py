"""Pancakes, appliances and puts into small cavities: a pancake is a low dish taken by an
upright rim pinch (a flat disc had only grasps whose lower finger went into the shelf), an
appliance's door opening ends at its control strip, a put into a shelf leaves the front free
for the next item, and a dish held by its pitched pinch is regrasped before going into a
basin."""

from __future__ import annotations

import math

import numpy as np

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.furniture import INSET, STRIP
from symplan.geometry.primitives import PUT_BACK, approach_poses, opening, suits
from symplan.geometry.robot import GRASP_LINK, HAND_LINK, MobileManipulator
from symplan.geometry.scene import build_scene, find_spot, leaf_jambs
from symplan.geometry.shapes import DISH_PINCH, DISH_PITCH, item_shape
from symplan.world.scene import WALL


def _lowest_open_hand(chain, grasp) -> float:
    hand = grasp.item_T_grasp @ tf.invert(chain.after7[GRASP_LINK]) @ chain.after7[HAND_LINK]
    return min(float(s.extreme_points(hand)[:, 2].min()) for s in chain.shapes[HAND_LINK])


def test_a_pancake_is_a_low_dish_whose_pinches_clear_its_support(world1):
    pancake = item_shape("pancake", world1.catalogue["pancake"].size)
    plate = item_shape("plate", world1.catalogue["plate"].size)
    assert pancake.family == "dish" and pancake.size[2] <= 0.02
    # No pitched pinch: tilted, the fingertips of one 2 cm high would be in the shelf.
    assert pancake.grasps and all(abs(g.approach[2] + 1.0) < 1e-9 for g in pancake.grasps)
    # A plate keeps its pinch depth.
    top = plate.size[2] / 2
    assert any(abs(g.item_T_grasp[2, 3] - (top - DISH_PINCH)) < 1e-9 for g in plate.grasps)
    with build_scene(world1.scene, None) as geo:
        chain = MobileManipulator(geo.client).chain
        for g in pancake.grasps:
            assert _lowest_open_hand(chain, g) > -pancake.size[2] / 2, g.label


def test_a_pancake_is_taken_from_a_fridge_level(world1):
    state = world1.initial_state(seed=3)
    pancake = next(i for i, c in state.items if c == "pancake")
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        geo.set_door("fridge_1", geo.models["fridge_1"].leaves[0].open_angle)
        ex.robot.set_base(*approach_poses(geo, ex.robot, "fridge_1", ex.rng, count=1)[0])
        level = geo.models["fridge_1"].regions_for("inside")[2]
        inv = tf.invert(geo.frame("fridge_1"))
        for other in list(geo.in_world):  # the level to itself
            local = inv @ geo.item_poses[other]
            if other != pancake and geo.support_of(other) == ("fridge_1", "inside") and \
                    abs(local[2, 3] - geo.shapes[other].half_height - level.center[2]) < 0.05:
                geo.lift_item(other)
        z = level.center[2] + geo.shapes[pancake].half_height + 0.001
        geo.set_item_pose(pancake, geo.frame("fridge_1")
                          @ tf.translation(level.half[0] - 0.12, -0.1, z))
        motion = ex.manipulator.grab(pancake, "fridge_1", "right")
        (attach,) = [s for s in motion.segments if s.kind == "attach"]
        assert attach.item == pancake and attach.grasp.label.startswith("rim")


def test_an_appliance_is_reached_through_its_door_not_behind_its_control_strip(world1):
    with build_scene(world1.scene, None) as geo:
        model = geo.models["microwave_1"]
        lo, hi = leaf_jambs(model)
        (region,) = model.regions_for("inside")
        w = model.piece.size[1] - 2 * INSET
        # The lanes end where the strip begins (the cavity itself goes on behind it).
        assert abs((region.half[1] - hi) - (w / 2 - STRIP * w)) < 1e-9
        assert region.half[1] == model.piece.size[1] / 2 - WALL
        assert leaf_jambs(geo.models["cabinet_1"])[1] < hi
        # A put looks right behind the opening first.
        door = opening(model, region)
        assert abs((door.center[1] - door.half[1]) - (region.center[1] - region.half[1] + lo)) \
            < 1e-9
        assert abs((door.center[1] + door.half[1]) - (region.center[1] + region.half[1] - hi)) \
            < 1e-9


def test_a_put_into_a_small_cavity_leaves_its_front_free(world1):
    """The first cupcake into an empty microwave goes ``PUT_BACK`` behind the front edge,
    where without it it stands nearer the front."""
    shape = item_shape("cupcake", world1.catalogue["cupcake"].size)
    with build_scene(world1.scene, None) as geo:
        for item in list(geo.in_world):
            geo.lift_item(item)
        (region,) = geo.models["microwave_1"].regions_for("inside")
        edge = region.center[0] + region.half[0]
        inv = tf.invert(geo.frame("microwave_1"))
        fronts = []
        for keep in (0.0, PUT_BACK):
            pose = find_spot(geo, "microwave_1", "inside", shape, np.random.default_rng(0),
                             keep_front=keep)
            fronts.append(edge - ((inv @ pose)[0, 3] + shape.size[0] / 2))
        assert fronts[0] < PUT_BACK <= fronts[1] + 1e-9


def test_a_dish_held_by_its_pitched_pinch_is_regrasped_for_a_basin(world1):
    with build_scene(world1.scene, None) as geo:
        assert not suits(geo, -math.cos(DISH_PITCH), "sink_1", "inside")
        assert suits(geo, -1.0, "sink_1", "inside")  # an upright pinch from above
        assert suits(geo, -math.sin(math.radians(40)), "sink_1", "inside")  # a glass's
        assert suits(geo, -math.cos(DISH_PITCH), "cabinet_1", "inside")
