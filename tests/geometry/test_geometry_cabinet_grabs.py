"""Grabs from a kitchen cabinet: a glass in a front corner behind a door's stile is taken
sideways (from the front the palm, 21 cm across, meets the stile or the side wall at every
level or pitched grasp, and from above a 0.3 m level has no room for the wrist); a cereal
box nearly as tall as its level is slid out barely lifted (2.5 cm would put its top into
the shelf above); what stands in the way of every grasp of an item is moved aside."""

from __future__ import annotations

import pytest
from test_geometry_grasps import _only_on_level

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import LIFT_ITEM, hand_clear, sideways, world_grasps
from symplan.world import HouseholdWorld, load_scene


@pytest.fixture(scope="module")
def world3() -> HouseholdWorld:
    return HouseholdWorld(load_scene(3))


def _at_open_cabinet(ex, state):
    for action in (f"(walk kitchen {state.agent_place()})", "(walk cabinet_1 kitchen)",
                   "(open cabinet_1)"):
        step, state = ex.step(state, action)
        assert step.ok, step.reasons
    level = min(ex.geo.models["cabinet_1"].regions_for("inside"), key=lambda r: r.center[2])
    return state, level


def test_a_glass_in_a_front_corner_behind_the_stile_is_taken_sideways(world3):
    state = world3.initial_state(seed=1)
    assert state.holder_of("waterglass_1") == "cabinet_1"
    with GroundedExecutor(world3, state, seed=0) as ex:
        state, level = _at_open_cabinet(ex, state)
        geo = ex.geo
        # Its side 1 cm from the side wall, behind the stile, near the front.
        corner = (level.center[0] + level.half[0] - 0.09, level.center[1] + level.half[1] - 0.05)
        _only_on_level(geo, "cabinet_1", level, "waterglass_1", corner)
        mine = frozenset({"waterglass_1"})
        fits = [w for _g, w in world_grasps(geo, "waterglass_1", "cabinet_1", "inside")
                if hand_clear(geo, ex.robot, w, mine)]
        assert all(w[2, 2] < -0.85 for w in fits)  # from the front, level or pitched: none
        start = geo.item_poses["waterglass_1"].copy()
        step, after = ex.step(state, "(grab waterglass_1 cabinet_1 right)")
        assert step.ok, step.reasons
        held = ex.robot.arms["right"].held
        assert held.item == "waterglass_1"
        assert sideways(geo, "cabinet_1", start @ held.grasp.item_T_grasp, "inside")
        # (the items this test took off the level are nowhere now: only they may disagree)
        assert not any("waterglass_1" in d for d in step.disagreements), step.disagreements


def test_a_cereal_box_as_tall_as_its_level_is_slid_out(world3):
    state = world3.initial_state(seed=1)
    assert state.holder_of("cereal_1") == "cabinet_1"
    with GroundedExecutor(world3, state, seed=0) as ex:
        state, level = _at_open_cabinet(ex, state)
        geo = ex.geo
        _only_on_level(geo, "cabinet_1", level, "cereal_1",
                       (level.center[0] + level.half[0] - 0.12, 0.0))
        room = level.clearance - geo.shapes["cereal_1"].size[2]
        assert 0.0 < room < LIFT_ITEM  # lifted as other items are, it would hit the shelf
        step, after = ex.step(state, "(grab cereal_1 cabinet_1 right)")
        assert step.ok, step.reasons
        assert ex.robot.holding() == {"right": "cereal_1"}
        inv = tf.invert(geo.frame("cabinet_1"))
        assert (inv @ geo.item_poses["cereal_1"])[0, 3] > level.half[0]  # out of the cabinet


def test_a_box_in_the_way_of_every_grasp_is_moved_aside(world3, monkeypatch):
    """A fork lies right beside a cereal box: with the box there the open hand fits at no
    grasp of the fork, without it one does, so the grab moves the box aside first (it used
    to give up: no grasp fits at all, as for a pancake flat on a shelf)."""
    import math

    from symplan.geometry.primitives import Manipulator, PrimitiveFailure, in_the_way

    state = world3.initial_state(seed=2)
    assert state.holder_of("cereal_1") == state.holder_of("cutleryfork_4") == "cabinet_1"
    with GroundedExecutor(world3, state, seed=0) as ex:
        state, level = _at_open_cabinet(ex, state)
        geo = ex.geo
        x = level.center[0] + level.half[0] - 0.12
        _only_on_level(geo, "cabinet_1", level, "cereal_1", (x, 0.0))
        z = level.center[2] + geo.shapes["cutleryfork_4"].half_height + 0.001
        geo.lift_item("cutleryfork_4")
        geo.drop_item("cutleryfork_4",
                      geo.frame("cabinet_1") @ tf.make(tf.rot_z(math.pi), (x, 0.065, z)))
        assert in_the_way(geo, "cutleryfork_4", "cabinet_1") == ["cereal_1"]
        grasps = world_grasps(geo, "cutleryfork_4", "cabinet_1", "inside", side_too=True)
        fork = frozenset({"cutleryfork_4"})
        assert not any(hand_clear(geo, ex.robot, w, fork) for _g, w in grasps)
        assert any(hand_clear(geo, ex.robot, w, fork | {"cereal_1"}) for _g, w in grasps)
        moved = []

        def grab_past(self, item, furniture, side, then, suited_only, blockers):
            moved.append(blockers)
            raise PrimitiveFailure("blocked", "recorded")

        monkeypatch.setattr(Manipulator, "_grab_past", grab_past)
        step, _ = ex.step(state, "(grab cutleryfork_4 cabinet_1 right)")
        assert moved and moved[0] == ["cereal_1"]
