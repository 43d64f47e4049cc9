"""Puts that slide an item sideways behind a door's jamb once it is through the opening.

A microwave's cavity is 0.47 m wide behind an opening of 0.335 m (the open leaf on one side,
the control strip on the other): two chickens (0.18 m wide, 0.24 m long) fit side by side
inside but not through the opening side by side, so the first is pushed behind the leaf's
jamb, out of the second's way (benchmark task 15 failed with "no free, stable spot for
chicken_2 inside microwave_1")."""

from __future__ import annotations

import math

import numpy as np
from first_spot import empty_open_microwave, first_spot

from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.furniture import DOOR, door_span
from symplan.geometry.primitives import (
    PUT_BACK,
    into_span,
    place_poses,
    slide_poses,
    wide_for,
)
from symplan.geometry.scene import build_scene, find_spot, half_footprint, leaf_jambs
from symplan.geometry.shapes import item_shape


def test_a_microwave_door_span_runs_from_the_open_leaf_to_the_control_strip(world1):
    with build_scene(world1.scene, None) as geo:
        model = geo.models["microwave_1"]
        lo, hi = door_span(model)
        (leaf,) = model.leaves
        assert abs(lo - (leaf.hinge[1] + DOOR)) < 1e-9
        assert abs((hi - lo) - 0.3345) < 1e-3
        # ``leaf_jambs`` (the lanes' margin) keeps 3.8 cm more from the hinge side.
        (region,) = model.regions_for("inside")
        jamb_lo, _ = leaf_jambs(model)
        assert abs((region.center[1] - region.half[1] + jamb_lo) - lo - 0.038) < 1e-3
        chicken = item_shape("chicken", world1.catalogue["chicken"].size)
        cupcake = item_shape("cupcake", world1.catalogue["cupcake"].size)
        cake = item_shape("poundcake", world1.catalogue["poundcake"].size)
        assert wide_for(chicken, 0.0, (lo, hi))  # lengthwise: 0.18 m wide
        assert not wide_for(cupcake, 0.0, (lo, hi)) and not wide_for(cake, 0.0, (lo, hi))
        # two chickens pass an oven's 0.37 m side by side: none goes behind its jamb
        assert not wide_for(chicken, 0.0, door_span(geo.models["stove_1"]))


def test_slide_poses_pass_the_opening_then_move_sideways(world1):
    with build_scene(world1.scene, None) as geo:
        model = geo.models["microwave_1"]
        frame = geo.frame("microwave_1")
        door = door_span(model)
        (region,) = model.regions_for("inside")
        shape = item_shape("chicken", world1.catalogue["chicken"].size)
        y = region.center[1] - region.half[1] + half_footprint(shape, 0.0)[1]  # by the wall
        local = tf.make(np.eye(3), (0.0, y, region.center[2] + shape.half_height))
        shift = into_span(local, shape, door)
        assert shift > 0.03  # the spot is partly behind the leaf's jamb
        assert into_span(tf.make(np.eye(3), (0.0, 0.0, 0.0)), shape, door) == 0.0
        # a level hand pointing into the cavity
        grasp = frame @ tf.make(tf.rot_y(-math.pi / 2), (0.1, y, region.center[2] + 0.06))
        plain = place_poses(geo, "microwave_1", grasp, "inside", 0.025, level=True)
        moves = slide_poses(geo, "microwave_1", plain, shift, 0.05, level=True)
        inv = tf.invert(frame)
        ys = [float((inv @ p)[1, 3]) for p in moves]
        # staging, pre-place and above at the opening; above, at and let go at the spot;
        # backed off at the opening again, out
        assert np.allclose(ys[:3], y + shift) and np.allclose(ys[3:6], y)
        assert np.allclose(ys[6:], y + shift)
        assert np.allclose(moves[3][:3, 3], plain[2][:3, 3])
        assert np.allclose(moves[4][:3, 3], plain[3][:3, 3])


def test_a_chicken_put_into_an_empty_microwave_goes_behind_the_leaf_jamb(world1, monkeypatch):
    """The first chicken is slid behind the jamb, as far to the side as the hand lets it:
    in the middle of the opening it left the next one no way in beside it."""
    state = world1.initial_state(seed=2)
    with GroundedExecutor(world1, state, seed=0) as ex:
        geo = ex.geo
        empty_open_microwave(ex)
        model = geo.models["microwave_1"]
        chicken = next(i for i, c in state.items if c == "chicken")
        shape = geo.shapes[chicken]
        grasp = next(g for g in shape.grasps if g.label == "edge0+")  # short end, level
        point = first_spot(ex, chicken, grasp, monkeypatch)
        inv = tf.invert(geo.frame("microwave_1"))
        local = inv @ tf.make(tf.rot_z(0.0), point)
        door = door_span(model)
        hy = half_footprint(shape, 0.0)[1]
        (region,) = model.regions_for("inside")
        # partly behind a jamb (the leaf's or the strip's), by more than 2 cm
        assert local[1, 3] - hy < door[0] - 0.02 or local[1, 3] + hy > door[1] + 0.02
        # and the rest of the cavity beside it takes a second chicken through the opening
        free = (region.center[1] + region.half[1] - (local[1, 3] + hy)
                if local[1, 3] < 0 else (local[1, 3] - hy) - (region.center[1] - region.half[1]))
        assert free >= 2 * hy
        beside = (door[1] - (local[1, 3] + hy)) if local[1, 3] < 0 \
            else ((local[1, 3] - hy) - door[0])
        assert beside >= 2 * hy


def test_a_microwave_fills_from_the_back_an_oven_does_not(world1):
    """A one-level cavity whose back is within reach ranks the back-most spots first: the
    first cupcake stood just ``PUT_BACK`` behind the front edge, the space behind it unused,
    and the third found no spot (benchmark task 5). An oven's back is out of reach."""
    shape = item_shape("cupcake", world1.catalogue["cupcake"].size)
    with build_scene(world1.scene, None) as geo:
        for item in list(geo.in_world):
            geo.lift_item(item)
        for holder, back_first in (("microwave_1", True), ("stove_1", False)):
            (region,) = geo.models[holder].regions_for("inside")
            back = region.center[0] - region.half[0]
            inv = tf.invert(geo.frame(holder))
            depths = {}
            for from_back in (False, True):
                pose = find_spot(geo, holder, "inside", shape, np.random.default_rng(0),
                                 tries=240, yaws=[0.0], keep_front=PUT_BACK,
                                 straight_first=True, from_back=from_back)
                depths[from_back] = (inv @ pose)[0, 3] - shape.size[0] / 2 - back
            if back_first:
                assert depths[True] < 0.05 < depths[False], depths
            else:
                assert abs(depths[True] - depths[False]) < 1e-9, depths
