"""Grabs from a corner behind a door's stile that the straight grasps cannot make: a cupcake
in a fridge's hinge-side corner with a pancake between it and the middle (benchmark task
14). From the front the palm (21 cm across) meets the stile or the side wall, level from
the side it meets the pancake, and from above the hand fits but no arm posture does: the
grab takes the cupcake by a side grasp pitched 40 degrees down, its wrist over the pancake.
The hand comes in from the front beside the cupcake, 0.4 m into the fridge, and the move
in follows the hand's straight line (the joint-space line bows into the carcass)."""

from __future__ import annotations

import numpy as np
import pytest
from test_geometry_grasps import _only_on_level

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import (
    JOGS,
    grab_poses,
    hand_clear,
    jogged,
    over_top,
    sideways,
    sweep_clear,
    tilted_grasps,
    world_grasps,
)
from symplan.world import HouseholdWorld, load_scene


@pytest.fixture(scope="module")
def world3() -> HouseholdWorld:
    return HouseholdWorld(load_scene(3))


def _corner_with_a_pancake(ex, state):
    """Open the fridge, clear its third level and stand cupcake_1 in the hinge-side corner,
    0.28 m in, with pancake_1 beside it toward the middle (as benchmark task 14 has them)."""
    for action in (f"(walk kitchen {state.agent_place()})", "(walk fridge_1 kitchen)",
                   "(open fridge_1)"):
        step, state = ex.step(state, action)
        assert step.ok, step.reasons
    geo = ex.geo
    model = geo.models["fridge_1"]
    level = sorted(model.regions_for("inside"), key=lambda r: r.center[2])[2]
    hinge = 1.0 if model.leaves[0].hinge[1] > 0 else -1.0  # the stile's side (furniture y)
    front = geo.piece("fridge_1").size[0] / 2
    _only_on_level(geo, "fridge_1", level, "cupcake_1", (front - 0.282, hinge * 0.318))
    z = level.center[2] + geo.shapes["pancake_1"].half_height + 0.001
    geo.lift_item("pancake_1")
    geo.drop_item("pancake_1", geo.frame("fridge_1") @ tf.translation(front - 0.229,
                                                                       hinge * 0.207, z))
    return state


def test_a_cupcake_behind_the_stile_beside_a_pancake_is_taken_pitched_from_the_side(world3):
    state = world3.initial_state(seed=0)
    assert state.holder_of("cupcake_1") == state.holder_of("pancake_1") == "fridge_1"
    with GroundedExecutor(world3, state, seed=0) as ex:
        state = _corner_with_a_pancake(ex, state)
        geo, robot = ex.geo, ex.robot
        mine = frozenset({"cupcake_1"})
        # The straight grasps: from the front and level from the side the open hand meets
        # the stile, the wall or the pancake; from above it fits, but not on its way in.
        straight = world_grasps(geo, "cupcake_1", "fridge_1", "inside", side_too=True)
        fits = [w for _g, w in straight if hand_clear(geo, robot, w, mine)]
        assert fits and all(w[2, 2] < -0.85 for w in fits)
        start = geo.item_poses["cupcake_1"].copy()
        ways = [grab_poses(geo, "fridge_1", w, "inside", 0.0, over=over_top(
            start, geo.shapes["cupcake_1"], w)) for w in fits]
        assert not any(sweep_clear(geo, robot, poses[:3], ignore=mine) for poses in ways)
        # Beside the straight way the hand from above gets past the stile.
        lateral = geo.frame("fridge_1")[:3, 1]
        assert any(sweep_clear(geo, robot, jogged(poses, s * JOGS[0] * lateral)[:4],
                               ignore=mine) for poses in ways for s in (1.0, -1.0))
        # (those grasps are tried on an action's retry, after the straight ones failed)
        step, after = ex.step(state, "(grab cupcake_1 fridge_1 left)", retry=True)
        assert step.ok, step.reasons
        held = robot.arms["left"].held
        assert held.item == "cupcake_1"
        taken = start @ held.grasp.item_T_grasp
        assert sideways(geo, "fridge_1", taken, "inside")
        assert -0.7 < taken[2, 2] < -0.3  # pitched down, not level
        # (the items this test moved on the level are elsewhere symbolically: only they
        # may disagree)
        assert not any(name in d for d in step.disagreements
                       for name in ("cupcake_1", "fridge_1")), step.disagreements


def test_a_jogged_way_comes_in_beside_and_moves_sideways_onto_the_grasp():
    poses = [tf.translation(0.1 * k, 0.0, 0.0) for k in range(6)]
    offset = np.array([0.0, 0.05, 0.0])
    way = jogged(poses, offset)
    assert len(way) == 8 and way[3] is poses[2]  # the grasp, fourth
    moved = [float(p[1, 3]) for p in way]
    assert moved == [0.05, 0.05, 0.0, 0.0, 0.0, 0.0, 0.05, 0.05]
    assert [float(p[0, 3]) for p in way] == pytest.approx([0, 0.1, 0.1, 0.2, 0.3, 0.4, 0.4, 0.5])


def test_a_fork_flat_on_a_low_cabinet_level_is_taken_from_above_tilted(world3):
    """A fork lying front to back on a 0.3 m kitchen-cabinet level, 0.15 m in, behind a
    stile (benchmark task 10): straight from above the forearm meets the shelf over it, and
    its other grasps have the palm in the level's floor, the stile or the side wall. Tilted
    from above (the wrist out toward the front), the fingers clear the floor by the hand's
    exact hull (its boxes do not), and the hand comes in beside the stile."""
    import math

    from test_geometry_cabinet_grabs import _at_open_cabinet

    state = world3.initial_state(seed=2)
    assert state.holder_of("cutleryfork_4") == "cabinet_1"
    with GroundedExecutor(world3, state, seed=0) as ex:
        state, level = _at_open_cabinet(ex, state)
        geo, robot = ex.geo, ex.robot
        assert level.clearance <= 0.31
        front = geo.piece("cabinet_1").size[0] / 2
        _only_on_level(geo, "cabinet_1", level, "cutleryfork_4", (front - 0.153, 0.365))
        z = level.center[2] + geo.shapes["cutleryfork_4"].half_height + 0.001
        geo.set_item_pose("cutleryfork_4", geo.frame("cabinet_1") @ tf.make(
            tf.rot_z(math.pi), (front - 0.153, 0.365, z)))  # the handle toward the front
        mine = frozenset({"cutleryfork_4"})
        start = geo.item_poses["cutleryfork_4"].copy()
        straight = world_grasps(geo, "cutleryfork_4", "cabinet_1", "inside", side_too=True)
        fits = [w for _g, w in straight if hand_clear(geo, robot, w, mine)]
        assert all(w[2, 2] < -0.99 for w in fits)  # straight from above only
        tilted = [start @ g.item_T_grasp for g in tilted_grasps(geo.shapes["cutleryfork_4"])]
        # (the boxes leave fewer of them than the hull: the finger box reaches below the
        # fingertips)
        assert sum(hand_clear(geo, robot, w, mine) for w in tilted) < \
            sum(hand_clear(geo, robot, w, mine, exact=True) for w in tilted)
        # (those grasps are tried on an action's retry, after the straight ones failed)
        step, after = ex.step(state, "(grab cutleryfork_4 cabinet_1 right)", retry=True)
        assert step.ok, step.reasons
        held = robot.arms["right"].held
        assert held.item == "cutleryfork_4"
        taken = start @ held.grasp.item_T_grasp
        assert -0.95 < taken[2, 2] < -0.7  # from above, tilted
        assert not any("cutleryfork_4" in d or "cabinet_1" in d
                       for d in step.disagreements), step.disagreements
