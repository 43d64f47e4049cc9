"""The spot a put into the microwave chooses first, without planning the put: shared by the
tests of where puts into an empty microwave land."""

from __future__ import annotations

import numpy as np
import pytest

from symplan.geometry import primitives
from symplan.geometry.executor import GroundedExecutor
from symplan.geometry.primitives import approach_poses, carry_config
from symplan.geometry.shapes import Grasp


class _Chosen(Exception):
    """Stops a put once its spots are chosen (raised where its stances are looked for)."""


def empty_open_microwave(ex: GroundedExecutor) -> None:
    """Take every item out of the scene's microwave and open its door."""
    geo = ex.geo
    for item in list(geo.in_world):
        if geo.support_of(item) == ("microwave_1", "inside"):
            geo.lift_item(item)
    geo.set_door("microwave_1", geo.models["microwave_1"].leaves[0].open_angle)


def first_spot(ex: GroundedExecutor, item: str, grasp: Grasp, monkeypatch) -> np.ndarray:
    """``item`` held by ``grasp`` in the right hand before the microwave: the world point of
    the first spot its put chooses (the put is stopped where it looks for stances)."""
    geo, robot = ex.geo, ex.robot
    shape = geo.shapes[item]
    geo.lift_item(item)
    robot.attach("right", item, shape, grasp)
    robot.set_arm("right", carry_config(geo, robot, "right", grasp, item, ex.rng))
    robot.set_base(*approach_poses(geo, robot, "microwave_1", ex.rng, count=1)[0])
    chosen = []

    def stop(geo_, robot_, furniture, point, *args, **kwargs):
        chosen.append(np.asarray(point, float).copy())
        raise _Chosen

    monkeypatch.setattr(primitives, "reach_stances", stop)
    with pytest.raises(_Chosen):
        ex.manipulator.place(item, "microwave_1", "inside", "right")
    return chosen[0]
