"""Grabs and puts in crowded, low shelves, on real scenes: a pound cake in the fridge lies
front to back, is taken by its end with the hand pitched down, and goes into the microwave's
0.29 m level held that way (from above, the wrist would meet the microwave's top); pitched
hands move level in and out of a shelf; spots within reach of a table's or a low level's
front come first; a wine glass is lifted over the plate in front of it; a glass in front of
another is moved aside within the grab; a failed action lists every distinct reason its
attempts gave."""

from __future__ import annotations

import json
import math

import numpy as np

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import PRE_GRASP, grab_poses, level_moves
from symplan.geometry.scene import ON_REACH, find_spot, front_yaws
from symplan.geometry.shapes import BOX_PITCH, item_shape


def test_a_low_box_has_pitched_grasps_and_lies_front_to_back_in_a_shelf():
    shape = item_shape("poundcake", (0.22, 0.07, 0.07))
    tag = f"p{round(math.degrees(BOX_PITCH))}"
    pitched = [g for g in shape.grasps if tag in g.label]
    assert pitched
    for g in pitched:
        a, closing = g.approach, g.item_T_grasp[:3, 1]
        assert abs(a[2] + math.sin(BOX_PITCH)) < 1e-9  # pitched down, not level or above
        assert abs(closing[2]) < 1e-9  # the fingers close horizontally, across the box
        # ... across its 7 cm side, never its 22 cm length
        assert abs(closing[0]) < 1e-9
    # Lying across a shelf it could only be taken from above: front to back it has an end.
    assert sorted(front_yaws(shape)) == [0.0, math.pi]
    # A carton that stands upright has a grasp from the front at every heading.
    assert len(front_yaws(item_shape("milk", (0.07, 0.07, 0.22)))) == 4
    # A fork is taken pitched by its handle's free end: that end faces the front.
    fork = item_shape("cutleryfork", (0.2, 0.03, 0.02))
    assert any(g.label.startswith("end-p") for g in fork.grasps)
    assert front_yaws(fork) == [math.pi]


def test_a_pound_cake_goes_from_the_fridge_into_the_microwave_held_pitched(world1):
    state = world1.initial_state(seed=3)
    assert state.holder_of("poundcake_2") == "fridge_1"
    plan = ["(walk kitchen bedroom)", "(walk fridge_1 kitchen)", "(open fridge_1)",
            "(grab poundcake_2 fridge_1 right)", "(walk microwave_1 fridge_1)",
            "(open microwave_1)", "(putin poundcake_2 microwave_1 right)"]
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        local = tf.invert(geo.frame("fridge_1")) @ geo.item_poses["poundcake_2"]
        assert abs(local[0, 0]) > 0.99  # its length runs into the fridge
        microwave = geo.models["microwave_1"].regions_for("inside")[0]
        assert microwave.clearance < 0.3
        for k, action in enumerate(plan):
            step, state = ex.step(state, action, upcoming=plan[k + 1:])
            assert step.ok, (action, step.reasons)
            assert step.disagreements == []
            if action.startswith("(grab"):
                label = ex.robot.arms["right"].held.grasp.label
                assert f"p{round(math.degrees(BOX_PITCH))}" in label
        assert geo.support_of("poundcake_2") == ("microwave_1", "inside")


def test_pitched_moves_and_spots_within_reach(world1):
    """Pitched hands move level in and out of a shelf; a table gets items within reach of
    its front edge first; an empty low cabinet level gets them within reach of its front."""
    from symplan.geometry.scene import DEEP_REACH, LOW_LEVEL

    state = world1.initial_state(seed=3)
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        shape = geo.shapes["poundcake_2"]
        pose = geo.item_poses["poundcake_2"]
        front = np.array([*geo.front("fridge_1"), 0.0])
        pitched = [pose @ g.item_T_grasp for g in shape.grasps if "p40" in g.label]
        world = max(pitched, key=lambda w: float(np.dot(w[:3, 2], -front)))
        assert level_moves(shape, world, "inside") and not level_moves(shape, world, "on")
        stage, pre, at, lifted, back, out = grab_poses(geo, "fridge_1", world, "inside",
                                                       0.025, level=True)
        # In and out at the height of the grasp (and of the lifted item): backing out along
        # a 40-degree approach would raise the hand 6 cm into the level above.
        for p, q in ((stage, at), (pre, at), (back, lifted), (out, lifted)):
            assert abs(p[2, 3] - q[2, 3]) < 1e-9
        assert abs(np.linalg.norm(pre[:3, 3] - at[:3, 3]) - PRE_GRASP) < 1e-9
        local = tf.invert(geo.frame("fridge_1")) @ np.append(stage[:3, 3], 1.0)
        assert local[0] > geo.piece("fridge_1").size[0] / 2  # outside the front

        # A table deeper than an arm reaches well: spots near its front edge first.
        cake = item_shape("poundcake", (0.22, 0.07, 0.07))
        region = geo.models["kitchentable_1"].regions_for("on")[0]
        assert 2 * region.half[0] > 2 * ON_REACH
        edge = region.center[0] + region.half[0]
        rng = np.random.default_rng(0)
        for _ in range(10):
            spot = find_spot(geo, "kitchentable_1", "on", cake, rng)
            local = tf.invert(geo.frame("kitchentable_1")) @ spot
            half = abs(local[0, 0]) * cake.size[0] / 2 + abs(local[0, 1]) * cake.size[1] / 2
            assert edge - (local[0, 3] + half) <= ON_REACH + 1e-9

        # The lowest level of a kitchen cabinet, emptied: a glass goes where a hand reaches.
        for item in list(geo.in_world):
            if geo.support_of(item) == ("cabinet_1", "inside"):
                geo.lift_item(item)
        low = geo.models["cabinet_1"].regions_for("inside")[0]
        assert geo.frame("cabinet_1")[2, 3] + low.center[2] < LOW_LEVEL
        glass = item_shape("wineglass", (0.08, 0.08, 0.2))
        for seed in range(5):
            spot = find_spot(geo, "cabinet_1", "inside", glass, np.random.default_rng(seed),
                             regions=(low,))
            local = tf.invert(geo.frame("cabinet_1")) @ spot
            assert low.center[0] + low.half[0] - local[0, 3] <= DEEP_REACH[True]


def test_a_failed_grab_lists_every_distinct_reason(world1, monkeypatch):
    """A grab that no inverse kinematics reaches fails; its step carries the reasons of
    every attempt (each grasp tried, distinct, the summary first), JSON-able, and nothing
    moved."""
    from test_geometry_grasps import _open_and_stand_before

    import symplan.geometry.primitives as primitives

    state = world1.initial_state(seed=3)
    with GroundedExecutor(world1, state, seed=0) as ex:
        # The walks and the opening symbolically; the scene to match (no motions needed).
        for action in ("(walk kitchen bedroom)", "(walk fridge_1 kitchen)", "(open fridge_1)"):
            state = world1.apply(state, world1.complete(state, action))
        _open_and_stand_before(ex, "fridge_1")
        before = ex.object_poses()
        monkeypatch.setattr(primitives, "ik_chain", lambda *a, **k: None)
        step, after = ex.step(state, "(grab poundcake_2 fridge_1 right)")
        assert not step.ok and after is state and ex.object_poses() == before
        assert step.reasons[0] == step.reason
        assert len(step.reasons) >= 2 and len(step.reasons) == len(set(step.reasons))
        assert all("no inverse kinematics for a" in r for r in step.reasons)
        assert json.loads(json.dumps(step.to_dict()))["reasons"] == step.reasons


def test_what_stands_in_front_of_an_item_must_be_low_enough_to_lift_it_over():
    """A lane passes over lower items only as far as the item comes out lifted: a wine
    glass's hand passes over a bowl, the glass itself does not."""
    from symplan.geometry.primitives import LIFT_OVER
    from symplan.geometry.scene import PASS_OVER, hand_lanes

    assert LIFT_OVER[-1] > PASS_OVER
    glass = item_shape("wineglass", (0.08, 0.08, 0.2))
    assert all(floor <= PASS_OVER for _lo, _hi, floor in hand_lanes(glass, 0.0, 0.04))


def test_a_wine_glass_behind_a_plate_comes_out_lifted_over_it(world1):
    from test_geometry_grasps import _only_on_level, _open_and_stand_before

    state = world1.initial_state(seed=3)
    assert state.holder_of("wineglass_1") == state.holder_of("plate_1") == "cabinet_1"
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        _open_and_stand_before(ex, "cabinet_1")
        level = geo.models["cabinet_1"].regions_for("inside")[1]
        front = level.half[0]
        _only_on_level(geo, "cabinet_1", level, "wineglass_1", (front - 0.2, 0.1))
        frame = geo.frame("cabinet_1")
        z = level.center[2] + geo.shapes["plate_1"].half_height + 0.001
        geo.lift_item("plate_1")
        geo.drop_item("plate_1", frame @ tf.translation(front - 0.04, 0.1, z))
        plate_top = level.center[2] + geo.shapes["plate_1"].size[2]
        motion = ex.manipulator.grab("wineglass_1", "cabinet_1", "right")
        inv = tf.invert(frame)
        over = []

        def watch(kind: str) -> None:
            local = inv @ geo.item_poses["wineglass_1"]
            if ex.robot.arms["right"].held is not None and \
                    abs(local[0, 3] - (front - 0.04)) < 0.12 and abs(local[1, 3] - 0.1) < 0.12:
                over.append(local[2, 3] - geo.shapes["wineglass_1"].half_height)

        motion.apply(geo, ex.robot, watch)
        assert over and min(over) > plate_top  # it passed over the plate, clear of it


def test_a_glass_in_front_of_another_is_moved_aside_within_the_grab(world1):
    """A water glass stands in front of another at the back of a cabinet level: the grab
    takes the front one out, puts it back inside the cabinet out of the other's way, and
    takes the other; the moved glass stays inside (the symbolic state agrees)."""
    from test_geometry_grasps import _only_on_level, _open_and_stand_before

    from symplan.geometry.primitives import in_the_way

    state = world1.initial_state(seed=3)
    assert state.holder_of("waterglass_1") == state.holder_of("waterglass_2") == "cabinet_1"
    with GroundedExecutor(world1, state, seed=0) as ex:
        for action in ("(walk kitchen bedroom)", "(walk cabinet_1 kitchen)",
                       "(open cabinet_1)"):
            state = world1.apply(state, world1.complete(state, action))
        _open_and_stand_before(ex, "cabinet_1")
        geo = ex.geo
        level = geo.models["cabinet_1"].regions_for("inside")[1]
        front = level.half[0]
        _only_on_level(geo, "cabinet_1", level, "waterglass_1", (-front + 0.15, 0.0))
        away = [other for other in geo.item_poses
                if other not in geo.in_world and other != "waterglass_2"]
        for other in away:  # the rest of the level out of the physics too
            geo.set_item_pose(other, tf.translation(0.0, 0.0, -5.0))
        z = level.center[2] + geo.shapes["waterglass_2"].half_height + 0.001
        geo.lift_item("waterglass_2")
        geo.drop_item("waterglass_2",
                      geo.frame("cabinet_1") @ tf.translation(front - 0.05, 0.0, z))
        assert in_the_way(geo, "waterglass_1", "cabinet_1") == ["waterglass_2"]
        before = geo.item_poses["waterglass_2"].copy()
        step, after = ex.step(state, "(grab waterglass_1 cabinet_1 right)")
        assert step.ok, step.reasons
        # (only the items this test took off the level disagree: they are nowhere now)
        assert all(d.split()[0] in away for d in step.disagreements), step.disagreements
        assert ex.robot.holding() == {"right": "waterglass_1"}
        assert geo.support_of("waterglass_2") == ("cabinet_1", "inside")
        assert float(np.linalg.norm(geo.item_poses["waterglass_2"][:3, 3] - before[:3, 3])) > 0.1
