"""Scene building: solid furniture with interiors and doors, walls with doorways, items placed
where the symbolic state says, all without interpenetration, and stable."""

from __future__ import annotations

import numpy as np
import pytest

from symplan.geometry import transforms as tf
from symplan.geometry.scene import (
    add_item,
    build_scene,
    find_spot,
    leaf_owner,
    shape_objects,
    wall_rectangles,
)
from symplan.geometry.shapes import item_shape
from symplan.world import HouseholdWorld, load_scene, scene_indices


@pytest.mark.parametrize("index", scene_indices())
def test_every_layout_builds_without_interpenetration(index):
    scene = load_scene(index)
    state = HouseholdWorld(scene).initial_state(seed=index, mode="normal")
    with build_scene(scene, state, rng=np.random.default_rng(index)) as geo:
        assert geo.interpenetrations() == []
        # Every item stands on/in the holder the symbolic state names, judged by geometry.
        for item, _ in state.items:
            assert geo.support_of(item) == (state.holder_of(item), state.relation_of(item)), item
        # All doors open at once still touch nothing.
        for fid in geo.doors:
            geo.set_door(fid, geo.models[fid].leaves[0].open_angle)
        assert geo.interpenetrations() == []


def test_doorways_are_gaps_in_the_walls():
    scene = load_scene(1)
    walls = wall_rectangles(scene)
    for door in scene.doors:
        x, y = door.center
        assert not any(x0 <= x <= x1 and y0 <= y <= y1 for x0, y0, x1, y1 in walls)
    # Away from the doors, a room edge is covered by a wall.
    r = scene.rooms[0]
    probe = (r.min[0] + 0.2, r.min[1])
    assert any(x0 - 1e-9 <= probe[0] <= x1 + 1e-9 and y0 - 1e-9 <= probe[1] <= y1 + 1e-9
               for x0, y0, x1, y1 in walls)


def test_door_joint_and_fcl_leaf_agree(world1):
    with build_scene(world1.scene, None) as geo:
        fid = "fridge_1"
        geo.set_door(fid, 1.0)
        joint = geo.doors[fid].joints[0]
        st = geo.client.getLinkState(geo.bodies[fid], joint, computeForwardKinematics=True)
        pybullet_pose = tf.from_pos_quat(st[4], st[5])
        assert np.allclose(pybullet_pose, geo.leaf_pose(fid, 0), atol=1e-5)
        # The opened leaf really moved in the collision world.
        obj = geo.objects.objects(leaf_owner(fid, 0))[0]
        assert np.allclose(obj.getTranslation(),
                           (geo.leaf_pose(fid, 0) @ geo.models[fid].leaves[0].parts[0].matrix)
                           [:3, 3])


def test_containers_are_hollow_and_surfaces_have_tops(world1):
    with build_scene(world1.scene, None) as geo:
        fridge = geo.models["fridge_1"]
        assert len(fridge.regions_for("inside")) == world1.scene.piece("fridge_1").cls.shelves
        assert fridge.leaves, "the fridge has a door"
        # The interior is empty space: a small box in the middle of a level touches nothing.
        region = fridge.regions_for("inside")[1]
        shape = item_shape("cupcake", (0.07, 0.07, 0.07))
        pose = geo.region_pose("fridge_1", region) @ tf.translation(0, 0, 0.04)
        assert not geo.collides(shape_objects(shape, pose))
        table = geo.models["kitchentable_1"]
        assert [r.relation for r in table.regions] == ["on"]


def test_placement_is_collision_free_and_stable(world1):
    state = world1.initial_state(seed=2)
    rng = np.random.default_rng(5)
    with build_scene(world1.scene, state, rng=rng) as geo:
        for holder, relation, cls in (("kitchentable_1", "on", "plate"),
                                      ("fridge_1", "inside", "milk"),
                                      ("counter_1", "on", "wineglass"),
                                      ("cabinet_1", "inside", "waterglass")):
            shape = item_shape(cls, world1.catalogue[cls].size)
            pose = find_spot(geo, holder, relation, shape, rng)
            assert pose is not None, (holder, cls)
            assert not geo.collides(shape_objects(shape, pose))
            # The spot is stable: add the item there and let physics run.
            name = f"probe_{cls}"
            add_item(geo, name, cls, pose)
            moved, turned = geo.settle_drift(name, pose)
            assert moved < 0.01 and turned < 0.1, (holder, cls, moved, turned)
            assert geo.support_of(name) == (holder, relation)


def test_a_full_holder_has_no_spot(world1):
    with build_scene(world1.scene, None) as geo:
        shape = item_shape("pillow", world1.catalogue["pillow"].size)
        rng = np.random.default_rng(0)
        assert find_spot(geo, "microwave_1", "inside", shape, rng) is None


def test_dish_rim_can_be_pinched_on_a_shelf(world1):
    """A plate is a dish (floor inside a rim wall); a rim pinch from above keeps the open
    hand clear of the shelf it stands on, and the plate stands stable there."""
    from symplan.geometry.primitives import hand_clear
    from symplan.geometry.robot import MobileManipulator

    state = world1.initial_state(seed=2)
    rng = np.random.default_rng(5)
    with build_scene(world1.scene, state, rng=rng) as geo:
        robot = MobileManipulator(geo.client)
        shape = item_shape("plate", world1.catalogue["plate"].size)
        assert shape.family == "dish" and len(shape.parts) > 2
        pose = find_spot(geo, "cabinet_1", "inside", shape, rng)
        assert pose is not None
        add_item(geo, "probe_plate", "plate", pose)
        moved, turned = geo.settle_drift("probe_plate", pose)
        assert moved < 0.01 and turned < 0.1
        clear = [g for g in shape.grasps
                 if hand_clear(geo, robot, pose @ g.item_T_grasp, frozenset({"probe_plate"}))]
        assert clear, "some rim pinch fits"
        # Not if the fingers close through the shelf: the same grasps 3 cm lower collide.
        low = tf.translation(0, 0, -0.03) @ pose
        assert not any(hand_clear(geo, robot, low @ g.item_T_grasp,
                                  frozenset({"probe_plate"})) for g in shape.grasps)


def test_sink_basin_is_reached_from_above(world1):
    """The basin is open at the top only and at most BASIN_DEPTH deep; shelves are not."""
    from symplan.geometry.furniture import BASIN_DEPTH

    with build_scene(world1.scene, None) as geo:
        sinks = [f for f in geo.models if f.startswith("sink")]
        assert sinks
        for fid in sinks:
            model = geo.models[fid]
            assert model.open_top("inside")
            (basin,) = model.regions_for("inside")
            assert model.piece.size[2] / 2 - basin.center[2] <= BASIN_DEPTH + 0.01
        for fid in ("cabinet_1", "fridge_1", "bookshelf_1"):
            assert not geo.models[fid].open_top("inside")


def test_clients_connect_without_writing_to_stdout(capfd):
    from symplan.geometry.client import connect

    client = connect()
    client.disconnect()
    assert "argv" not in capfd.readouterr().out


def test_item_shapes_are_made_once_per_class_and_size():
    """A build asks for every item's shape and a crowded shelf for its candidates' lanes:
    a class's shape is made once per size, and its lane floors come from it once."""
    from symplan.geometry.scene import PASS_OVER, UNDER_LEVEL_HAND, hand_lanes

    glass = item_shape("wineglass", (0.08, 0.08, 0.2))
    assert item_shape("wineglass", [0.08, 0.08, 0.2]) is glass
    assert item_shape("wineglass", (0.08, 0.08, 0.21)) is not glass
    level, _upright = glass.front_grasp_tops
    # Taken level by its bowl, well above a plate: its lane passes over what is that low.
    assert level is not None and level - UNDER_LEVEL_HAND >= PASS_OVER
    assert hand_lanes(glass, 0.0, 0.04)[-1][2] == PASS_OVER
