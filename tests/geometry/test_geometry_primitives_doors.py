"""Doors, switches and hands in the scene: opening with both hands full (an item set down for a
moment and taken again, within the one action), stances beside a double door's sweep when a
table leaves no room in front, grasps chosen for where the item goes next, and stances only
where the base can drive."""

from __future__ import annotations

import math

import numpy as np
from normal_plans import carry_out, normal_task

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor, check_agreement, next_put
from symplan.geometry.primitives import (
    approach_poses,
    door_stances,
    leaf_sweep,
    reach_stances,
    set_down_places,
    suits,
)
from symplan.world.state import WorldState


def _both_hands_full_at(world, base: WorldState, items: tuple[str, str], place: str
                        ) -> WorldState:
    """``base`` with ``items`` in the right and left hands and the agent at ``place``."""
    facts = set(base.facts)
    for item in items:
        facts -= {f for f in facts if f[0] in ("in", "on", "inside") and f[1] == item}
    facts -= {("free", "right"), ("free", "left"), ("agent-at", base.agent_place())}
    facts |= {("holding", "right", items[0]), ("holding", "left", items[1]),
              ("agent-at", place)}
    slots = {k: v for k, v in base.slots.items() if k not in items}
    return WorldState(frozenset(facts), base.items, slots)


def test_open_with_both_hands_full_sets_an_item_down_and_takes_it_again(world1):
    state = _both_hands_full_at(world1, world1.initial_state(seed=3),
                                ("mug_1", "cupcake_1"), "microwave_1")
    with GroundedExecutor(world1, state, seed=0) as ex:
        assert check_agreement(ex.geo, ex.robot, world1, state) == []
        places = set_down_places(ex.geo, ex.robot, "microwave_1")
        assert places and places[0][0] == "microwave_1"  # its own top first
        step, after = ex.step(state, "(open microwave_1)")
        assert step.ok, step.reason
        assert step.disagreements == []
        assert ex.geo.is_open("microwave_1") and ("closed", "microwave_1") not in after.facts
        assert ex.robot.holding() == {"right": "mug_1", "left": "cupcake_1"}
        assert check_agreement(ex.geo, ex.robot, world1, after) == []
        # Within the step the hand put the item down, took the handle and the item again.
        assert len(step.arm_paths) >= 4


def test_nowhere_to_set_down_fails_with_kind_hands_and_moves_nothing(world1, monkeypatch):
    """With no surface to set an item on, the failure says so (kind ``hands``, which the
    expert turns into "put something down first") and nothing moves."""
    import symplan.geometry.primitives as primitives

    monkeypatch.setattr(primitives, "set_down_places", lambda geo, robot, furniture, most=3: [])
    state = _both_hands_full_at(world1, world1.initial_state(seed=3),
                                ("mug_1", "cupcake_1"), "microwave_1")
    with GroundedExecutor(world1, state, seed=0) as ex:
        before, base = ex.object_poses(), ex.robot.base.copy()
        step, after = ex.step(state, "(open microwave_1)")
        assert not step.ok and step.kind == "hands" and after is state
        assert "both hands are full" in step.reason and "microwave_1" in step.reason
        assert ex.object_poses() == before and np.array_equal(ex.robot.base, base)
        assert ex.robot.holding() == {"right": "mug_1", "left": "cupcake_1"}
        assert check_agreement(ex.geo, ex.robot, world1, state) == []


def test_double_door_opens_from_beside_its_sweep_when_a_table_is_behind():
    """Scene 1: the kitchen table stands 0.95 m in front of cabinet_1, so the robot cannot
    back out of its two leaves' sweep; it opens them standing beside the sweep."""
    world, state, plan = normal_task(1, 1026978)
    assert plan[2] == "(open cabinet_1)"
    with GroundedExecutor(world, state, seed=3) as ex:
        state = carry_out(ex, state, plan[:3])
        assert ex.geo.is_open("cabinet_1")
        stances = door_stances(ex.geo, ex.robot, "cabinet_1")
        # Every stance keeps the robot's travel box out of the leaves' sweep.
        ext, center = ex.robot.travel_box()
        sweep = leaf_sweep(ex.geo, "cabinet_1", margin=0.0)
        world_sweep = (ex.geo.frame("cabinet_1")
                       @ np.c_[sweep, np.zeros(len(sweep)), np.ones(len(sweep))].T).T
        for x, y, yaw in stances:
            local = (tf.invert(ex.robot.base_pose((x, y, yaw))) @ world_sweep.T).T
            inside = (np.abs(local[:, 0] - center[0]) < ext[0] / 2) & \
                (np.abs(local[:, 1] - center[1]) < ext[1] / 2)
            assert not inside.any()


def test_grasps_suit_where_the_item_goes_next(world1):
    state = world1.initial_state(seed=3)
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        # From above into a shelf: no (the wrist would be in the shelf above).
        assert not suits(geo, -1.0, "fridge_1", "inside")
        assert suits(geo, 0.0, "fridge_1", "inside")
        assert suits(geo, -0.64, "fridge_1", "inside")
        # Level into the sink's open-topped basin: no (the forearm is below the rim).
        assert not suits(geo, 0.0, "sink_1", "inside")
        assert suits(geo, -0.64, "sink_1", "inside") and suits(geo, -1.0, "sink_1", "inside")
        assert suits(geo, 0.0, "kitchentable_1", "on")
    plan = ["(walk fridge_1)", "(putback milk_1 kitchentable_1 left)",
            "(putin cupcake_1 fridge_1 right)"]
    assert next_put("cupcake_1", plan) == ("fridge_1", "inside")
    assert next_put("milk_1", plan) == ("kitchentable_1", "on")
    assert next_put("apple_1", plan) is None


def test_stances_only_where_the_base_can_drive():
    """Scene 3's fridge stands in a corner: a stance beyond the exterior wall is free space to
    the collision checker, but no drive reaches it."""
    from symplan.world import HouseholdWorld, load_scene

    world = HouseholdWorld(load_scene(3))
    state = world.initial_state(seed=1)
    with GroundedExecutor(world, state, seed=0) as ex:
        geo, robot = ex.geo, ex.robot
        rooms = geo.scene.rooms

        def in_a_room(x, y):
            return any(r.min[0] <= x <= r.max[0] and r.min[1] <= y <= r.max[1] for r in rooms)

        frame = geo.frame("fridge_1")
        corner = frame @ np.array([0.35, -0.4, 0.2, 1.0])  # the fridge's wall-side corner
        poses = reach_stances(geo, robot, "fridge_1", corner[:3], "right",
                              (0.66, 0.58, 0.74), count=8)
        poses += approach_poses(geo, robot, "fridge_1", np.random.default_rng(0), count=8)
        assert poses
        assert all(in_a_room(x, y) for x, y, _ in poses)
        # Stances turn at most as far as still counts as standing at the piece.
        facing = tf.yaw_of(frame) + math.pi
        assert all(math.cos(yaw - facing) > 0.7 for _, _, yaw in poses)


def test_the_drive_back_after_a_set_down_is_planned_holding_the_item(world1, monkeypatch):
    """When the hand took the set-down item again from elsewhere, the robot drives back to
    the door holding it: planned with the hand empty (a grab's plan leaves it so), the travel
    posture folded a carried chicken into its own arm (a later torso move then "hit the arm
    itself")."""
    import symplan.geometry.primitives as primitives
    from symplan.geometry.motion import ArmChecker

    held_on_return = []
    return_to = primitives.Manipulator._return_to

    def recording(self, motion, furniture):
        held_on_return.append({s: a.held and a.held.item for s, a in self.robot.arms.items()})
        return return_to(self, motion, furniture)

    monkeypatch.setattr(primitives, "stands_at", lambda *args, **kwargs: False)
    monkeypatch.setattr(primitives.Manipulator, "_return_to", recording)
    state = _both_hands_full_at(world1, world1.initial_state(seed=3),
                                ("mug_1", "cupcake_1"), "microwave_1")
    with GroundedExecutor(world1, state, seed=0) as ex:
        step, after = ex.step(state, "(open microwave_1)")
        assert step.ok, step.reason
        assert held_on_return and all(h == {"right": "mug_1", "left": "cupcake_1"}
                                      for h in held_on_return)
        assert ex.robot.holding() == {"right": "mug_1", "left": "cupcake_1"}
        for side, arm in ex.robot.arms.items():
            assert ArmChecker(ex.geo, ex.robot, side).valid(arm.q), side
        assert check_agreement(ex.geo, ex.robot, world1, after) == []
