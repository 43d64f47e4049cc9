"""Leaves that swing past square: after the square opening a leaf swings on as far as its
hinge and the things beside the piece let it (``Manipulator._swing_wider``), and a neighbour
whose leaf was folded back into another piece's sweep has it pushed back to square first
(``Manipulator._make_room``)."""

from __future__ import annotations

import math

import numpy as np
from normal_plans import carry_out, normal_task

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor, check_agreement
from symplan.geometry.furniture import OPEN_ANGLE
from symplan.geometry.motion import BaseChecker
from symplan.geometry.primitives import travel_extent


def _reaches_front(ex: GroundedExecutor, furniture: str, step: float = 0.05) -> bool:
    """Whether the robot, turned to face ``furniture`` and sliding on a grid of free base
    poses (a flood fill: a conservative stand-in for the base planner), gets from where it
    stands to a stance in front of the middle of the piece's opening."""
    geo, robot = ex.geo, ex.robot
    frame = geo.frame(furniture)
    piece = geo.piece(furniture)
    forward, _ = travel_extent(robot)
    checker = BaseChecker(geo, robot)
    yaw = tf.yaw_of(frame) + math.pi
    x0 = piece.size[0] / 2 + 0.03 + forward  # the robot's front 3 cm from the piece's front
    xs = np.arange(x0, x0 + 1.5, step)
    ys = np.arange(-piece.size[1] / 2 - 1.2, piece.size[1] / 2 + 1.2, step)

    def free(i: int, j: int) -> bool:
        x, y = (frame @ np.array([xs[i], ys[j], 0.0, 1.0]))[:2]
        return checker.valid(float(x), float(y), float(yaw))

    here = (tf.invert(frame) @ np.array([robot.base[0], robot.base[1], 0.0, 1.0]))[:2]
    cells = sorted(((i, j) for i in range(len(xs)) for j in range(len(ys))),
                   key=lambda c: float(np.hypot(xs[c[0]] - here[0], ys[c[1]] - here[1])))
    start = next(c for c in cells[:40] if free(*c))
    seen, todo = {start}, [start]
    while todo:
        i, j = todo.pop()
        if xs[i] < x0 + 0.25 and abs(ys[j]) < 0.15:
            return True
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            c = (i + di, j + dj)
            if c not in seen and 0 <= c[0] < len(xs) and 0 <= c[1] < len(ys) and free(*c):
                seen.add(c)
                todo.append(c)
    return False


def test_leaves_fold_back_so_the_robot_gets_in_front_past_a_table():
    """Scene 1: the kitchen table stands 0.9 m in front of cabinet_1, so its leaves are
    opened from beside their sweep. Square, a leaf's tip leaves 0.43 m to the table, less
    than the robot's 0.56 m chassis, and the robot cannot get in front of the opening;
    folded back past square, beside the piece, the leaves leave it the way in."""
    world, state, plan = normal_task(1, 1026978)
    assert plan[2] == "(open cabinet_1)"
    with GroundedExecutor(world, state, seed=3) as ex:
        state = carry_out(ex, state, plan[:3])
        geo = ex.geo
        leaves = geo.models["cabinet_1"].leaves
        angles = geo.doors["cabinet_1"].angles
        assert all(OPEN_ANGLE - 1e-9 <= a <= leaf.widest_angle + 1e-9
                   for a, leaf in zip(angles, leaves, strict=True))
        assert max(angles) > OPEN_ANGLE + math.radians(20), np.degrees(angles)
        assert not [p for p in geo.interpenetrations() if "cabinet_1" in p]
        assert check_agreement(geo, ex.robot, world, state) == []
        assert _reaches_front(ex, "cabinet_1")
        geo.set_door("cabinet_1", OPEN_ANGLE)  # both leaves square, as before
        assert not _reaches_front(ex, "cabinet_1")


def test_a_neighbours_folded_leaf_is_pushed_back_to_square_before_a_door_opens():
    """Folded back, cabinet_1's leaf lies in the sweep of cabinet_2's leaf beside it: opening
    cabinet_2 pushes it back to square first; cabinet_1 stays open."""
    world, state, plan = normal_task(1, 1026978)
    with GroundedExecutor(world, state, seed=3) as ex:
        geo = ex.geo
        state = carry_out(ex, state, plan[:3], agree=False)
        folded = [k for k, (a, leaf) in enumerate(zip(geo.doors["cabinet_1"].angles,
                                                      geo.models["cabinet_1"].leaves,
                                                      strict=True))
                  if a > leaf.open_angle + 1e-6]
        assert folded
        state = carry_out(ex, state, ("(walk cabinet_2 cabinet_1)", "(open cabinet_2)"))
        assert geo.is_open("cabinet_1") and geo.is_open("cabinet_2")
        assert min(geo.doors["cabinet_1"].angles) >= OPEN_ANGLE - 1e-9
        assert not [p for p in geo.interpenetrations() if "cabinet_1" in p or "cabinet_2" in p]
        assert check_agreement(geo, ex.robot, world, state) == []
