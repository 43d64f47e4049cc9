"""The mobile manipulator: numpy kinematics equal PyBullet's, IK, self-collision filtering,
held-object attachment."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest
from pybullet_utils.bullet_client import BulletClient

from symplan.geometry import transforms as tf
from symplan.geometry.motion import ArmChecker
from symplan.geometry.robot import GRASP_LINK, HAND_LINK, TUCK, MobileManipulator
from symplan.geometry.scene import build_scene
from symplan.geometry.shapes import item_shape


@pytest.fixture(scope="module")
def robot():
    client = BulletClient(pb.DIRECT)
    yield MobileManipulator(client)
    client.disconnect()


def test_numpy_chain_matches_pybullet(robot):
    rng = np.random.default_rng(0)
    robot.set_base(1.0, -2.0, 0.7)
    robot.set_lift(0.4)
    for side in ("right", "left"):
        arm = robot.arms[side]
        for _ in range(10):
            robot.set_arm(side, rng.uniform(arm.chain.lower, arm.chain.upper))
            frames = arm.frames()
            for link in [*range(7), HAND_LINK, GRASP_LINK]:
                st = robot.client.getLinkState(arm.body, link, computeForwardKinematics=True)
                assert np.allclose(tf.from_pos_quat(st[4], st[5]), frames[link], atol=1e-5)


def test_batch_kinematics_equal_single(robot):
    chain = robot.chain
    qs = np.random.default_rng(1).uniform(chain.lower, chain.upper, size=(5, 7))
    batch = chain.link_frames_batch(qs)
    for i, q in enumerate(qs):
        single = chain.link_frames(q)
        for link, frame in single.items():
            assert np.allclose(batch[link][i], frame)


def test_ik_reaches_and_refuses(robot):
    rng = np.random.default_rng(2)
    robot.set_base(0.0, 0.0, 0.3)
    robot.set_lift(0.3)
    arm = robot.arms["right"]
    target = robot.base_pose() @ tf.make(tf.rot_y(np.pi / 2), (0.75, -0.17, 0.75))
    q = arm.ik(target, rng, restarts=20)
    assert q is not None and arm.within_limits(q)
    reached = arm.grasp_pose(q)
    assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 0.005
    far = robot.base_pose() @ tf.translation(3.0, 0.0, 1.0)
    assert arm.ik(far, rng, restarts=3) is None


def test_self_collision_filter(robot):
    pairs = robot.chain.self_pairs
    assert pairs, "some link pairs can collide"
    index = {k: i for i, k in enumerate([-1, *range(7), HAND_LINK])}
    assert all(index[b] - index[a] > 2 for a, b in pairs)  # neighbours are never checked
    with build_scene(_empty_scene(), None) as geo:
        r = MobileManipulator(geo.client)
        r.set_base(8.0, 2.5, 0.0)
        checker = ArmChecker(geo, r, "right")
        assert checker.valid(TUCK)
        # Folded onto itself: the hand inside the base link.
        rng = np.random.default_rng(3)
        flagged = sum(not checker.valid(q) for q in
                      rng.uniform(r.chain.lower, r.chain.upper, size=(200, 7)))
        assert flagged > 0


def test_attached_item_follows_the_gripper(robot):
    shape = item_shape("waterglass", (0.08, 0.08, 0.12))
    grasp = shape.grasps[0]
    robot.set_arm("left", TUCK)
    robot.attach("left", "waterglass_9", shape, grasp)
    arm = robot.arms["left"]
    item = arm.held_item_pose()
    assert np.allclose(item @ grasp.item_T_grasp, arm.grasp_pose())
    held = robot.detach("left")
    assert held.item == "waterglass_9" and robot.holding() == {}


def _empty_scene():
    from symplan.world import load_scene
    return load_scene(1)


def test_self_pairs_are_sampled_once_per_model(robot):
    """Building a robot reuses the pairs sampled for its URDF; they equal a fresh sampling
    with the same seed, and a robot given its own generator samples afresh."""
    from symplan.geometry.robot import (
        PANDA_URDF,
        _model_key,
        cached_self_pairs,
        compute_self_pairs,
    )

    key = _model_key(PANDA_URDF)
    hits = cached_self_pairs.cache_info().hits
    client = BulletClient(pb.DIRECT)
    try:
        again = MobileManipulator(client)
        assert cached_self_pairs.cache_info().hits > hits
        assert again.chain.self_pairs == robot.chain.self_pairs
        assert tuple(again.chain.self_pairs) == cached_self_pairs(*key)
        fresh = compute_self_pairs(again.chain, np.random.default_rng(0))
        assert fresh == list(cached_self_pairs(*key))
    finally:
        client.disconnect()


def test_hand_is_a_palm_and_a_narrower_finger_box(robot):
    """The open fingers are boxed apart from the palm: near the fingertips the hand is as
    wide as the open fingers, not as the palm (what lets a hand pinch a plate's rim)."""
    palm, fingers = robot.chain.shapes[HAND_LINK]
    assert palm.kind == fingers.kind == "box"
    assert fingers.dims[1] < 0.75 * palm.dims[1]
    # Both boxes contain the hand's collision hull points that belong to them: every hull
    # vertex is inside one of the two boxes.
    hull = robot.chain.hulls[HAND_LINK]
    inside = np.zeros(len(hull), bool)
    for shape in (palm, fingers):
        local = (np.linalg.inv(shape.local) @ np.c_[hull, np.ones(len(hull))].T).T[:, :3]
        inside |= np.all(np.abs(local) <= np.array(shape.dims) / 2 + 1e-6, axis=1)
    assert inside.all()
