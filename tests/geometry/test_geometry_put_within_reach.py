"""A put into a crowded fridge: the only free lanes are deep behind the items at the front,
out of the arm's reach; the put then takes a spot within reach in front of another item
(``find_spot(within_reach=True)``; a later grab moves such a blocker aside)."""

from __future__ import annotations

import pytest

from symplan.geometry import scene as scene_mod
from symplan.geometry import transforms as tf
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import PrimitiveFailure
from symplan.world import TaskSampler
from symplan.world.expert import oracle_plan


@pytest.fixture(scope="module")
def fridge_put():
    """Benchmark task 17 (normal split, scene 3) carried out up to its first put: a fridge
    holding twelve items, most at the front of their levels, its door open, and the robot
    before it with a cupcake in each hand."""
    sampler = TaskSampler()
    world, state, goal = sampler.initial_state(sampler.task_for("normal", 3, 1054362))
    plan = oracle_plan(world, state, goal).plan
    assert plan[5] == "(putin cupcake_1 fridge_1 right)"
    ex = GroundedExecutor(world, state, seed=17)
    for k, action in enumerate(plan[:5]):
        step, state = ex.step(state, action, upcoming=plan[k + 1:])
        assert step.ok, (action, step.reason)
    yield ex, "cupcake_1"
    ex.close()


def _depth(geo, pose, region_edge: float) -> float:
    """How far behind the level's front edge ``pose`` stands (metres)."""
    return region_edge - float((tf.invert(geo.frame("fridge_1")) @ pose)[0, 3])


def test_free_lanes_are_deep_and_within_reach_finds_a_front_spot(fridge_put):
    ex, cup = fridge_put
    geo = ex.geo
    region = geo.models["fridge_1"].regions_for("inside")[0]
    edge = region.center[0] + region.half[0]
    rng = ex.rng
    shape = geo.shapes[cup]
    deep = scene_mod.find_spot(geo, "fridge_1", "inside", shape, rng, tries=200)
    near = scene_mod.find_spot(geo, "fridge_1", "inside", shape, rng, tries=200,
                               within_reach=True)
    assert deep is not None and near is not None
    assert _depth(geo, deep, edge) > scene_mod.DEEP_REACH[False]
    assert _depth(geo, near, edge) <= scene_mod.DEEP_REACH[False]


def test_the_put_falls_back_to_a_spot_within_reach(fridge_put):
    ex, cup = fridge_put
    m = ex.manipulator
    with pytest.raises(PrimitiveFailure) as err:
        m._place(cup, "fridge_1", "inside", "right")  # the deep spots only
    assert err.value.kind == "unreachable"
    motion = m.place(cup, "fridge_1", "inside", "right")
    release = next(seg for seg in motion.segments if seg.kind == "release")
    region = ex.geo.models["fridge_1"].regions_for("inside")[0]
    edge = region.center[0] + region.half[0]
    assert _depth(ex.geo, release.pose, edge) <= scene_mod.DEEP_REACH[False]
