"""Manipulation primitives: where to stand, how to hold, where to put, how to open and press.

Each primitive *plans* a motion and returns it without moving anything: a ``Motion`` is a list of
segments (base path, torso lift, arm joint path, and the events between them: attach an item,
release it, swing a door, press a switch). ``Motion.apply`` then carries it out on the scene and
the robot. Planning first means a primitive that fails leaves the world exactly as it was, and
the failure carries a reason an agent can act on ("no free spot inside fridge_1", "the door of
cabinet_2 would hit the robot").

Everything random draws from the caller's ``numpy.random.Generator``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from symplan.geometry import collision as col
from symplan.geometry import transforms as tf
from symplan.geometry.furniture import DOOR, INSET, FurnitureModel, Leaf, Region, door_span
from symplan.geometry.motion import (
    ArmChecker,
    BaseChecker,
    ExactBaseChecker,
    MotionFailure,
    MotionPath,
    MotionPlanner,
    hull_geometry,
    room_at,
)
from symplan.geometry.robot import (
    CHASSIS,
    CHASSIS_Z,
    GRASP_LINK,
    HAND_LINK,
    LIFT_RANGE,
    MOUNT_X,
    MOUNT_Y,
    PLATE,
    READY,
    TRAVEL_LIFT,
    TUCK,
    MobileManipulator,
)
from symplan.geometry.scene import (
    PASS_OVER,
    GeometricScene,
    find_edge_spot,
    find_spot,
    half_footprint,
    leaf_jambs,
    leaf_owner,
    per_leaf,
    shape_objects,
)
from symplan.geometry.shapes import STANDS_ON_EDGE, Grasp, ItemShape, grasp_frame

PRE_GRASP = 0.10  # metres the gripper stops short of a grasp along its approach
STAGE = 0.30  # metres back along the approach at most: outside the holder, where planning aims
STAGE_ABOVE = 0.20  # metres above a surface grasp where the straight move down starts
STAGE_CLEAR = 0.07  # metres the grasp point stays in front of a container at staging
REACH_IN = (0.55, 0.62, 0.47, 0.70)  # shoulder-to-target distances for a reach into a shelf
REACH_LOW = (0.66, 0.58, 0.74)  # ... into a shelf well below the lowest shoulder
REACH_DOWN = (0.48, 0.58, 0.40, 0.66)  # ... for a reach down onto a surface
PUT_BACK = 0.15  # metres a put into a shelf leaves in front of the item where it can
OPENING_SAMPLES = 3  # times the spots a put samples per level where it keeps to the opening
LIFT_ITEM = 0.025  # metres an item is raised off its support before it is pulled out
LIFT_OVER = (0.045, 0.065)  # ... higher, where a lower item in front is in its way out
LIFT_SLIDE = 0.008  # ... barely, slid out: a carton nearly as tall as its level (cereal)
SHOULDER = 0.333  # Panda joint 2 above the arm's base
STABLE_DRIFT = (0.01, 0.08)  # metres, radians an item may move when let go
SWING_STEP = math.radians(5)


class PrimitiveFailure(Exception):
    """A primitive found no motion; ``kind`` sorts the reason for an expert that replans."""

    def __init__(self, kind: str, reason: str, details: tuple[str, ...] | list[str] = ()
                 ) -> None:
        self.kind = kind
        self.reason = reason
        # Every distinct reason met on the way (stances, torso heights, grasps), the
        # summarised ``reason`` first: what a benchmark or a person debugging wants to see.
        self.details = tuple(dict.fromkeys([reason, *details]))
        super().__init__(reason)


# ------------------------------------------------------------------------------ motions

@dataclass
class Segment:
    """One piece of a motion. ``kind``: "base" (path of (x, y, yaw)), "lift" (torso values),
    "arm" (joint path of ``side``), or an event: "attach", "release", "door", "switch"."""

    kind: str
    path: np.ndarray | None = None
    side: str | None = None
    item: str | None = None
    grasp: Grasp | None = None
    pose: np.ndarray | None = None  # release: where the item is let go
    furniture: str | None = None
    value: float | tuple[float, ...] | bool | None = None  # door: leaf angles after; switch


@dataclass
class Motion:
    segments: list[Segment] = field(default_factory=list)
    planning_time: float = 0.0
    checks: int = 0

    def add_path(self, kind: str, result, side: str | None = None) -> None:
        if isinstance(result, MotionFailure):
            raise PrimitiveFailure("motion", result.reason)
        self.planning_time += result.planning_time
        self.checks += result.checks
        if len(result.waypoints) > 1:
            self.segments.append(Segment(kind, np.asarray(result.waypoints), side))

    def base_path(self) -> np.ndarray:
        paths = [s.path for s in self.segments if s.kind == "base"]
        return np.concatenate(paths) if paths else np.zeros((0, 3))

    def arm_paths(self) -> list[tuple[str, np.ndarray]]:
        return [(s.side, s.path) for s in self.segments if s.kind == "arm"]

    def apply(self, geo: GeometricScene, robot: MobileManipulator,
              on_state: Callable[[str], None] | None = None) -> None:
        """Carry the motion out; ``on_state(kind)`` is called after each waypoint (frames)."""
        for seg in self.segments:
            if seg.kind == "base":
                for p in seg.path:
                    robot.set_base(*p)
                    _carry_items(geo, robot)
                    if on_state:
                        on_state("base")
            elif seg.kind == "lift":
                for v in seg.path:
                    robot.set_lift(float(v))
                    _carry_items(geo, robot)
            elif seg.kind == "arm":
                for q in seg.path:
                    robot.set_arm(seg.side, q)
                    _carry_items(geo, robot)
                    if on_state:
                        on_state("arm")
            elif seg.kind == "attach":
                geo.lift_item(seg.item)
                robot.attach(seg.side, seg.item, geo.shapes[seg.item], seg.grasp)
                _carry_items(geo, robot)
            elif seg.kind == "release":
                robot.detach(seg.side)
                geo.drop_item(seg.item, seg.pose)
            elif seg.kind == "settle":
                settle(geo, seg.item)
            elif seg.kind == "door":
                geo.set_door(seg.furniture, seg.value)
                if on_state:
                    on_state("door")
            elif seg.kind == "switch":
                geo.switched_on[seg.furniture] = bool(seg.value)


def _grasp_taken(motion: Motion, item: str) -> Grasp:
    """The grasp by which ``motion`` last takes ``item`` (a grab that first moved a blocker
    aside attaches that too)."""
    return [seg.grasp for seg in motion.segments if seg.kind == "attach" and seg.item == item][-1]


def _carry_items(geo: GeometricScene, robot: MobileManipulator) -> None:
    for arm in robot.arms.values():
        if arm.held is not None:
            pose = arm.held_item_pose()
            geo.item_poses[arm.held.item] = pose
            pos, quat = tf.to_pos_quat(pose)
            geo.client.resetBasePositionAndOrientation(geo.bodies[arm.held.item], pos, quat)


def settle(geo: GeometricScene, item: str, seconds: float = 0.25) -> None:
    """Let physics run on a released item and take its resting pose into FCL."""
    body = geo.bodies[item]
    geo.client.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
    for _ in range(int(seconds * 240)):
        geo.client.stepSimulation()
    for other in geo.in_world:
        geo.sync_item_from_physics(other)


# ------------------------------------------------------------------------- robot state

@dataclass
class Pose:
    """The robot's whole configuration, saved and restored around tentative planning."""

    base: np.ndarray
    lift: float
    arms: dict[str, np.ndarray]

    @classmethod
    def of(cls, robot: MobileManipulator) -> Pose:
        return cls(robot.base.copy(), robot.lift, {s: a.q.copy() for s, a in robot.arms.items()})

    def restore(self, robot: MobileManipulator) -> None:
        robot.base = self.base.copy()
        robot.lift = self.lift
        for side, q in self.arms.items():
            robot.arms[side].q = q.copy()
        robot.set_base(*self.base)


# ----------------------------------------------------------------------- where to stand

def travel_extent(robot: MobileManipulator) -> tuple[float, float]:
    """How far the robot reaches forward of its base centre, and its half width."""
    ext, center = robot.travel_box()
    return float(center[0] + ext[0] / 2), float(max(abs(center[1] - ext[1] / 2),
                                                    abs(center[1] + ext[1] / 2)))


def approach_poses(geo: GeometricScene, robot: MobileManipulator, furniture: str,
                   rng: np.random.Generator, checker: BaseChecker | None = None,
                   count: int = 8, gaps: tuple[float, float] = (0.05, 0.6)
                   ) -> list[tuple[float, float, float]]:
    """Collision-free base poses facing ``furniture``'s front, the robot's front ``gaps``
    metres from the piece's front face: the symbolic standing point first (0.45 m), then
    samples along the front."""
    checker = checker or BaseChecker(geo, robot)
    frame = geo.frame(furniture)
    piece = geo.piece(furniture)
    forward, _half_w = travel_extent(robot)
    facing = tf.yaw_of(frame) + math.pi
    width = piece.size[1]
    candidates = [(g, 0.0) for g in (0.45, 0.30, 0.2) if gaps[0] <= g <= gaps[1]]
    if not candidates:
        candidates = [(gaps[0], 0.0)]
    for _ in range(40):
        candidates.append((float(rng.uniform(*gaps)),
                           float(rng.uniform(-0.5, 0.5) * max(width, 0.6))))
    out = []
    for gap, lateral in candidates:
        local = np.array([piece.size[0] / 2 + gap + forward, lateral, 0.0, 1.0])
        x, y = (frame @ local)[:2]
        yaw = facing if lateral == 0.0 else facing + float(rng.uniform(-0.2, 0.2))
        # (beyond an exterior wall is free space too, but no drive gets there)
        if room_at(geo, float(x), float(y)) is not None and checker.valid(float(x), float(y),
                                                                          yaw):
            out.append((float(x), float(y), float(yaw)))
            if len(out) >= count:
                break
    return out


def room_pose(geo: GeometricScene, robot: MobileManipulator, room: str,
              rng: np.random.Generator, checker: BaseChecker | None = None
              ) -> tuple[float, float, float] | None:
    """A free base pose as near the room's centre as possible (rings of growing radius)."""
    checker = checker or BaseChecker(geo, robot)
    r = geo.scene.room(room)
    cx, cy = r.center
    for radius in np.arange(0.0, 3.0, 0.15):
        n = 1 if radius == 0 else max(6, int(2 * math.pi * radius / 0.15))
        start = float(rng.uniform(0, 2 * math.pi))
        for k in range(n):
            a = start + 2 * math.pi * k / n
            x, y = cx + radius * math.cos(a), cy + radius * math.sin(a)
            if not (r.min[0] + 0.3 < x < r.max[0] - 0.3 and r.min[1] + 0.3 < y < r.max[1] - 0.3):
                continue
            for yaw in (a + math.pi, a, a + math.pi / 2):
                yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
                if checker.valid(x, y, yaw):
                    return (x, y, yaw)
    return None


DOOR_REACH = 0.55  # metres from a shoulder to a handle's pre-grasp point a stance aims at
HANDLE_OUT = 0.05  # metres a handle stands off a leaf's face


def leaf_sweep(geo: GeometricScene, furniture: str, margin: float = 0.03) -> np.ndarray:
    """Points (n, 2, furniture frame) covering the area the leaves (handles included) pass
    through between closed and open, ``margin`` outward."""
    pts = []
    for leaf in geo.models[furniture].leaves:
        far = max(float(np.hypot(abs(p.matrix[0, 3]) + p.dims[0] / 2,
                                 abs(p.matrix[1, 3]) + p.dims[1] / 2)) for p in leaf.parts)
        sign = 1.0 if leaf.hinge[1] < 0 else -1.0  # the free edge's side of the hinge
        for angle in np.linspace(0.0, leaf.open_angle, 19):
            for r in np.linspace(0.0, far + margin, 9):
                for off in (-DOOR - margin, margin + HANDLE_OUT):
                    local = leaf.hinge_pose(angle) @ np.array([off, sign * r, 0.0, 1.0])
                    pts.append(local[:2])
    return np.array(pts).reshape(-1, 2)


def leaf_objects(geo: GeometricScene, furniture: str, k: int, leaf: Leaf, angle: float
                 ) -> list:
    """Fresh FCL objects of leaf ``k`` of ``furniture`` opened by ``angle``."""
    return col.part_objects(leaf.parts, geo.leaf_pose(furniture, k, angle))


def door_stances(geo: GeometricScene, robot: MobileManipulator, furniture: str,
                 checker: BaseChecker | None = None, count: int = 4
                 ) -> list[tuple[float, float, float]]:
    """Collision-free base poses facing ``furniture`` (turned toward it up to 0.6 rad) whose
    travel box stays out of the leaves' sweep, so the doors swing past the robot where it
    stands, from which a free arm's shoulder is nearest ``DOOR_REACH`` from every handle:
    the stance beside a double door when a table behind the robot leaves no room to back
    out of the leaves' way."""
    model = geo.models[furniture]
    if not model.leaves:
        return []
    checker = checker or BaseChecker(geo, robot)
    frame = geo.frame(furniture)
    piece = geo.piece(furniture)
    ext, center = robot.travel_box()
    forward = float(center[0] + ext[0] / 2)
    sweep = leaf_sweep(geo, furniture)
    handles = []
    for k in range(len(model.leaves)):  # where the hand goes: the handles as they are now
        h = tf.invert(frame) @ geo.handle_pose(furniture, k)[:, 3]
        handles.append(np.array([h[0] + PRE_GRASP, h[1]]))
    free = [s for s, arm in robot.arms.items() if arm.held is None] or list(robot.arms)
    width = piece.size[1]
    here = (tf.invert(frame) @ np.array([robot.base[0], robot.base[1], 0.0, 1.0]))[:2]
    scored = []
    for gap in (0.05, 0.15, 0.3, 0.45):
        bx = piece.size[0] / 2 + gap + forward
        for lateral in np.arange(-(width / 2 + 0.8), width / 2 + 0.8 + 1e-9, 0.08):
            for dyaw in (0.0, 0.3, -0.3, 0.6, -0.6):
                psi = math.pi + dyaw
                c, s_ = math.cos(psi), math.sin(psi)
                rel = sweep - np.array([bx, lateral])
                bxy = np.stack([c * rel[:, 0] + s_ * rel[:, 1],
                                -s_ * rel[:, 0] + c * rel[:, 1]], axis=1)
                if np.any((np.abs(bxy[:, 0] - center[0]) < ext[0] / 2)
                          & (np.abs(bxy[:, 1] - center[1]) < ext[1] / 2)):
                    continue  # a leaf would sweep through the robot
                cost = 0.1 * abs(dyaw) + 0.05 * float(np.hypot(bx - here[0], lateral - here[1]))
                for h in handles:
                    best = float("inf")
                    for side in free:
                        my = -MOUNT_Y if side == "right" else MOUNT_Y
                        sh = np.array([bx + c * MOUNT_X - s_ * my, lateral + s_ * MOUNT_X + c * my])
                        best = min(best, abs(float(np.linalg.norm(h - sh)) - DOOR_REACH))
                    cost += best
                scored.append((cost, bx, float(lateral), psi))
    scored.sort()
    out: list[tuple[float, float, float]] = []
    for _cost, bx, lateral, psi in scored:
        x, y = (frame @ np.array([bx, lateral, 0.0, 1.0]))[:2]
        yaw = (tf.yaw_of(frame) + psi + math.pi) % (2 * math.pi) - math.pi
        pose = (float(x), float(y), float(yaw))
        if any(abs(pose[0] - o[0]) + abs(pose[1] - o[1]) < 0.1 for o in out):
            continue
        if room_at(geo, pose[0], pose[1]) is not None and checker.valid(*pose):
            out.append(pose)
            if len(out) >= count:
                break
    return out


# Radians a stance turns from facing the piece at most: still "at" it (``stands_at`` wants
# the robot within acos(0.7) = 0.795 rad of facing it).
MAX_TURN = 0.75
BACK_OFF = 0.4  # metres a stance whose travel box is not free may be backed off straight
BACKED_STANCES = 2  # ... at most this many of those per call


def reach_stances(geo: GeometricScene, robot: MobileManipulator, furniture: str,
                  point: np.ndarray, side: str, reaches: tuple[float, ...],
                  checker: BaseChecker | None = None, count: int = 4,
                  min_gap: float = 0.03,
                  backed: list[tuple[float, float, float]] | None = None
                  ) -> list[tuple[float, float, float]]:
    """Collision-free base poses facing ``furniture`` from which arm ``side`` has ``point``
    ahead of its shoulder at one of ``reaches`` (metres, horizontally): the stance a person
    takes to reach into a shelf. Candidates shift the target sideways in the arm's view and
    turn the base a little (an open door leaf stands at one side of the opening and the arm
    sits off the base's centre), cheapest first: the first reach, straight ahead. The
    robot's front stays ``min_gap`` from the piece's front face. ``backed`` (a put) gets
    the straight stances backed off until the box is free (below), to try after the rest."""
    checker = checker or BaseChecker(geo, robot)
    frame = geo.frame(furniture)
    piece = geo.piece(furniture)
    forward, _ = travel_extent(robot)
    t = (tf.invert(frame) @ np.array([*point[:3], 1.0]))[:2]
    mount_y = -MOUNT_Y if side == "right" else MOUNT_Y
    nearest = piece.size[0] / 2 + min_gap + forward  # base x (furniture frame) at the gap
    steps = [(lateral, dyaw) for lateral in (0.0, 0.08, -0.08, 0.16, -0.16, 0.25, -0.25,
                                             0.34, -0.34)
             for dyaw in (0.0, 0.2, -0.2, 0.4, -0.4, 0.6, -0.6, MAX_TURN, -MAX_TURN)]
    steps.sort(key=lambda c: abs(c[0]) + 0.5 * abs(c[1]))
    out: list[tuple[float, float, float]] = []
    # Where the box is not free that close, the same stance backed straight off until it
    # is: the travel box, which a carried item widens to about 0.9 m, keeps a robot from
    # a raised microwave on its counter, and the stances it allows are far to the side,
    # where the arm meets the door's jamb; straight in front, a little further back, the
    # arm reaches in (tried after the others).
    for reach in reaches:  # one stance per reach: the cheapest free one
        for lateral, dyaw in steps:
            psi = math.pi + dyaw  # the robot's heading in the furniture frame
            f = np.array([math.cos(psi), math.sin(psi)])
            left = np.array([-f[1], f[0]])
            b = t - (reach + MOUNT_X) * f - (mount_y + lateral) * left
            b[0] = max(b[0], nearest)
            x, y = (frame @ np.array([b[0], b[1], 0.0, 1.0]))[:2]
            yaw = (tf.yaw_of(frame) + psi + math.pi) % (2 * math.pi) - math.pi
            pose = (float(x), float(y), float(yaw))
            if any(abs(pose[0] - o[0]) + abs(pose[1] - o[1]) < 0.04 for o in out):
                break  # the nearest-stance clamp made this reach the same as one before
            if room_at(geo, pose[0], pose[1]) is not None and checker.valid(*pose):
                out.append(pose)
                break
            if backed is not None and lateral == 0.0 and dyaw == 0.0 \
                    and len(backed) < BACKED_STANCES:
                for k in range(1, int(BACK_OFF / 0.05) + 1):
                    bx = b[0] + 0.05 * k
                    x, y = (frame @ np.array([bx, b[1], 0.0, 1.0]))[:2]
                    if room_at(geo, float(x), float(y)) is None:
                        break
                    if checker.valid(float(x), float(y), yaw):
                        if not any(abs(x - o[0]) + abs(y - o[1]) < 0.04 for o in backed):
                            backed.append((float(x), float(y), yaw))
                        break
        if len(out) >= count:
            break
    if backed is not None:
        backed[:] = [p for p in backed
                     if not any(abs(p[0] - o[0]) + abs(p[1] - o[1]) < 0.04 for o in out)]
    return out


def reaches_for(robot: MobileManipulator, z: float, relation: str) -> tuple[float, ...]:
    """Shoulder-to-target distances worth standing at: a low shelf is reached with the arm
    stretched forward and down (closer in, the forearm folds against the robot's front)."""
    if relation != "inside":
        return REACH_DOWN
    lowest = CHASSIS_Z + CHASSIS[2] + LIFT_RANGE[0] + PLATE[2] + SHOULDER
    return REACH_LOW if lowest - z > 0.25 else REACH_IN


TOP_IN_SHELF = 0.04  # metres over an item that a hand reaching down inside a shelf starts
FINGERS_OVER = 0.02  # ... at least this much over the item's top once the fingers rise off it


def _out_front(geo: GeometricScene, furniture: str, pose: np.ndarray, extra: float = 0.0
               ) -> np.ndarray:
    """``pose`` slid horizontally out of the piece's front until it is ``STAGE_CLEAR`` in
    front of it (plus ``extra``)."""
    frame = geo.frame(furniture)
    piece = geo.piece(furniture)
    local = tf.invert(frame) @ np.append(pose[:3, 3], 1.0)
    out = max(piece.size[0] / 2 - float(local[0]), 0.0) + STAGE_CLEAR + extra
    moved = pose.copy()
    moved[:3, 3] = pose[:3, 3] + frame[:3, 0] * out
    return moved


SIDEWAYS = 0.3  # |cosine| between a level approach and the front below which it is sideways
SIDE_CLEAR = 0.05  # metres a sideways hand stays further out at staging (its palm lies along x)
# World z of a sideways approach pitched down at most (sin 44 degrees: the side grasps'
# 40-degree pitch): its wrist stands above the item, clear of a flat item beside it (a
# cupcake with a pancake between it and the hand), where a level hand's palm meets that.
SIDE_PITCHED_Z = -0.7


def sideways(geo: GeometricScene, furniture: str | None, grasp_world: np.ndarray,
             relation: str | None, pitched: bool = True) -> bool:
    """Whether a grasp inside a shelf comes in across the front, toward a side wall, level
    or (``pitched``) pitched down: the hand enters from the front beside the item, its palm
    front to back, and then moves sideways onto it. By a side wall (a glass in a corner
    behind a door's stile) it is the only grasp whose open hand fits: from the front the
    palm is 21 cm across."""
    if relation != "inside" or furniture is None:
        return False
    a = grasp_world[:3, 2]
    low = SIDE_PITCHED_Z if pitched else -0.3
    return low < float(a[2]) < 0.3 and \
        abs(float(np.dot(a[:2], geo.front(furniture)[:2]))) < SIDEWAYS


def grab_poses(geo: GeometricScene, furniture: str, world: np.ndarray, relation: str,
               lift: float, level: bool = False, over: float = 0.0) -> list[np.ndarray]:
    """Gripper poses of a grab: staging, pre-grasp, grasp, lifted, backing out, out. A
    hand that takes an item from above inside a shelf comes in level, over the item, goes
    down, and leaves level (there is no room to come from high above). ``level``: a
    pitched grasp inside a shelf moves in and out horizontally too (``level_moves``).
    ``over``: how far the grasp point is below the item's top (from above, the fingers
    then come in that much higher, clear of it). A ``sideways`` grasp comes in from the
    front beside the item, moves sideways onto it, and leaves the same way."""
    up = shifted(world, 0.0, lift)
    if sideways(geo, furniture, world, relation):
        pre, back = shifted(world, -PRE_GRASP), shifted(up, -PRE_GRASP)
        return [_out_front(geo, furniture, pre, SIDE_CLEAR), pre, world, up, back,
                _out_front(geo, furniture, back, SIDE_CLEAR)]
    if relation == "inside" and world[2, 2] < -0.85:
        top = max(TOP_IN_SHELF, over + FINGERS_OVER)
        pre = shifted(world, -top)
        out = _out_front(geo, furniture, shifted(up, -top))
        return [_out_front(geo, furniture, pre), pre, world, up, shifted(up, -top), out]
    stage = stage_distance(geo, furniture, world, relation, level)
    back = backed_level if level else shifted
    return [back(world, -stage), back(world, -PRE_GRASP), world, up,
            back(up, -PRE_GRASP), back(up, -stage)]


def place_poses(geo: GeometricScene, furniture: str, world: np.ndarray, relation: str,
                raise_by: float, level: bool = False, over: float = 0.0) -> list[np.ndarray]:
    """Gripper poses of a placement: staging, pre-place, above the spot, at it (let go),
    backing off, out; from above inside a shelf, and pitched (``level``), as ``grab_poses``
    has it (the open fingers rise clear of the item's top, ``over``, before leaving)."""
    above = shifted(world, 0.0, raise_by)
    if relation == "inside" and world[2, 2] < -0.85:
        pre = shifted(above, -TOP_IN_SHELF)
        back = shifted(world, -max(TOP_IN_SHELF, over + FINGERS_OVER))
        return [_out_front(geo, furniture, pre), pre, above, world, back,
                _out_front(geo, furniture, back)]
    stage = stage_distance(geo, furniture, above, relation, level)
    back = backed_level if level else shifted
    return [back(above, -stage), back(above, -PRE_GRASP), above, world,
            back(world, -PRE_GRASP), back(world, -stage)]


# Metres a hand may come into a shelf beside its grasp's straight way in, then move sideways
# onto it: a door's stile (5.5 cm) or an open leaf stands in front of a corner, and a hand
# whose palm (21 cm along the fingers' closing axis) fits over the item behind it does not
# fit past it straight in.
JOGS = (0.05, 0.1)
BESIDE_TRIED = 8  # grasps IK is tried for among those of ``_grab_beside``


def jogged(poses: list[np.ndarray], offset: np.ndarray) -> list[np.ndarray]:
    """A grab's poses (``grab_poses``: staging, pre-grasp, grasp, lifted, backing out, out)
    with the way in and out moved by ``offset`` (world, horizontal): staging and pre-grasp
    beside the straight way, then sideways onto the pre-grasp; lifted and backed out, then
    sideways back and out. The grasp is the fourth pose."""
    def moved(pose: np.ndarray) -> np.ndarray:
        out = pose.copy()
        out[:3, 3] = pose[:3, 3] + offset
        return out

    stage, pre, at, lifted, back, out = poses
    return [moved(stage), moved(pre), pre, at, lifted, back, moved(back), moved(out)]


def level_moves(shape: ItemShape, grasp_world: np.ndarray, relation: str) -> bool:
    """Whether a grasp moves in and out of a shelf horizontally although it is pitched:
    backing out along a pitched approach raises the hand (6 cm per 10 cm at 40 degrees)
    into the level above, or at the staging pose into the carcass over the opening of a
    microwave. The fingers close horizontally across the item, so sliding them in level
    keeps one either side of it. Not a dish's rim pinch: pitched along the curved rim, it
    would slide a finger through the wall."""
    a_z = float(grasp_world[2, 2])
    return relation == "inside" and -0.85 <= a_z < -0.1 and shape.family != "dish"


def over_top(item_pose: np.ndarray, shape: ItemShape, grasp_world: np.ndarray) -> float:
    """How far the grasp point is below the top of the upright item at ``item_pose``."""
    return max(float(item_pose[2, 3]) + shape.half_height - float(grasp_world[2, 3]), 0.0)


def backed_level(pose: np.ndarray, along_approach: float) -> np.ndarray:
    """``pose`` moved along the horizontal part of its approach (negative = back), at the
    same height."""
    h = np.array([pose[0, 2], pose[1, 2], 0.0])
    out = pose.copy()
    out[:3, 3] = pose[:3, 3] + h / max(float(np.linalg.norm(h)), 1e-9) * along_approach
    return out


def stage_distance(geo: GeometricScene, furniture: str, grasp_world: np.ndarray,
                   relation: str, level: bool = False) -> float:
    """How far back along the approach (horizontally for ``level``) the gripper starts its
    straight move in: just outside the piece's front for a reach into a container (the
    hand and fingers clear of it), ``STAGE`` above for a surface. A fixed distance would put
    the staging pose of a shallow reach inside the robot's own body."""
    if relation != "inside":
        return STAGE_ABOVE
    frame = geo.frame(furniture)
    piece = geo.piece(furniture)
    a = grasp_world[:3, 2]
    if level:
        a = np.array([a[0], a[1], 0.0]) / max(float(np.linalg.norm(a[:2])), 1e-9)
    local = tf.invert(frame) @ np.append(grasp_world[:3, 3], 1.0)
    depth = piece.size[0] / 2 - float(local[0])  # behind the front face
    into = max(float(np.dot(a, -frame[:3, 0])), 0.3)
    return float(np.clip(depth / into + STAGE_CLEAR, PRE_GRASP + 0.04, STAGE))


def lift_for(robot: MobileManipulator, target_z: float, above: float = 0.15) -> float:
    """The torso lift that puts the shoulder ``above`` metres over ``target_z``."""
    plate_to_shoulder = PLATE[2] + SHOULDER
    lift = target_z + above - plate_to_shoulder - (CHASSIS_Z + CHASSIS[2])
    return float(np.clip(lift, *LIFT_RANGE))


def lift_motion(geo: GeometricScene, robot: MobileManipulator, lift: float, step: float = 0.02
                ) -> np.ndarray:
    """Torso values from the current lift to ``lift``, each checked: the body boxes against
    the scene, and both arms (with what they hold) exactly, as the arm planner checks them."""
    values = np.linspace(robot.lift, lift, max(2, int(abs(lift - robot.lift) / step) + 2))
    saved = robot.lift
    try:
        for v in values:
            robot.set_lift(float(v))
            for name, obj in robot.body_objects.items():
                if col.any_collision(geo.manager, obj):
                    hit = ", ".join(sorted(geo.colliding_owners([obj]))) or "something"
                    raise PrimitiveFailure("blocked", f"moving the torso to {v:.2f} m: the "
                                                      f"robot's {name} hits {hit}")
            for side, arm in robot.arms.items():
                checker = ArmChecker(geo, robot, side)
                if not checker.valid(arm.q):
                    raise PrimitiveFailure("blocked", f"moving the torso to {v:.2f} m: the "
                                                      f"{side} arm hits {checker.explain(arm.q)}")
    finally:
        robot.set_lift(saved)
    return values


# ------------------------------------------------------------------------------ grasps

def world_grasps(geo: GeometricScene, item: str, furniture: str | None,
                 relation: str | None, side_too: bool = False, pitched_side: bool = False,
                 extra: tuple[Grasp, ...] = ()) -> list[tuple[Grasp, np.ndarray]]:
    """The item's grasps (and ``extra`` ones) in the world, those whose approach a robot at
    the front can use; ``side_too``: inside a shelf also the level ``sideways`` ones, last
    (``pitched_side``: the pitched ones too)."""
    pose = geo.item_poses[item]
    front = np.zeros(3)
    if furniture is not None:
        front[:2] = geo.front(furniture)
    out = []
    for g in (*geo.shapes[item].grasps, *extra):
        world = pose @ g.item_T_grasp
        a = world[:3, 2]
        into = float(np.dot(a, -front))
        if relation == "inside":
            # Straight in from the front (level or pitched down), or from above where the
            # shelf leaves room for the hand over the item (the checker decides).
            ok = (into > 0.6 and -0.8 < a[2] < 0.3) or a[2] < -0.85 \
                or (side_too and sideways(geo, furniture, world, relation, pitched_side))
        else:
            ok = a[2] < -0.85 or (into > 0.6 and -0.8 < a[2] < 0.3)
        if ok:
            out.append((g, world))
    # Into a container: straight in first, then pitched, then top-down. On a surface:
    # top-down first, then pitched (a hand coming in level with a low item has its wrist in
    # the surface). Among equals (a dish's rim pinches from above), the grasp point nearest
    # the front.
    down = 0.5 if relation == "inside" else 2.0
    tilt = 0.4 if relation == "inside" else 0.0
    center = pose[:3, 3]

    def rank(gw: tuple[Grasp, np.ndarray]) -> float:
        a, p = gw[1][:3, 2], gw[1][:3, 3]
        score = float(np.dot(a, -front)) + down * float(-a[2])
        if a[2] > -0.85:
            score -= tilt * abs(float(a[2]))
        if sideways(geo, furniture, gw[1], relation):
            score -= 2.0
        return -score - 2.0 * float(np.dot(p - center, front))

    out.sort(key=rank)
    return out


# Radians a grasp from above is tilted about its closing axis (the wrist toward one end of
# the item): a fork flat on a 0.3 m cabinet level taken straight from above has the forearm
# in the shelf over it; tilted 20-40 degrees the wrist is lower and out toward the front, and
# the fingers (by the hand's exact hull) still clear the level's floor.
TILTS = (math.radians(30), math.radians(20), math.radians(40))


def tilted_grasps(shape: ItemShape) -> tuple[Grasp, ...]:
    """The item's grasps from straight above tilted by ``TILTS`` either way about their
    closing axis: the fingers close on the same two points."""
    out = []
    for g in shape.grasps:
        if float(g.approach[2]) > -0.99:
            continue
        for tilt in TILTS:
            for sign in (1.0, -1.0):
                out.append(Grasp(g.item_T_grasp @ tf.make(tf.rot_y(sign * tilt), (0, 0, 0)),
                                 g.width, f"{g.label}t{round(math.degrees(sign * tilt))}"))
    return tuple(out)


def shifted(pose: np.ndarray, along_approach: float = 0.0, up: float = 0.0) -> np.ndarray:
    """``pose`` moved back along its approach axis (negative = back) and up in the world."""
    out = pose.copy()
    out[:3, 3] = pose[:3, 3] + pose[:3, 2] * along_approach + np.array([0, 0, up])
    return out


@dataclass
class Chain:
    """An arm move through poses: IK for each, straight joint-space segments between them."""

    configs: list[np.ndarray]


def ik_chain(robot: MobileManipulator, side: str, poses: list[np.ndarray],
             rng: np.random.Generator, restarts: int = 14,
             valid: Callable[[int, np.ndarray], bool] | None = None
             ) -> list[np.ndarray] | None:
    """IK along a list of gripper poses, each solution seeding the next, so that consecutive
    configurations are close and the straight joint-space moves between them stay near the
    straight Cartesian line. The first pose's solutions are tried in turn (a reach into a
    shelf often has one good branch among many), and ``valid(k, q)`` may reject the
    configuration for pose k (a collision) so that another branch is tried. None when no
    branch works."""
    arm = robot.arms[side]
    firsts = arm.ik_solutions(poses[0], rng, seeds=max(24, 4 * restarts), want=16)
    for q0 in firsts:
        if valid is not None and not valid(0, q0):
            continue
        out = [q0]
        for k, pose in enumerate(poses[1:], start=1):
            q = _follow(arm, poses[k - 1], pose, out[-1], rng)
            if q is None:
                break  # no solution, or it jumped to another branch: not a straight move
            if valid is not None and not valid(k, q):
                break
            out.append(q)
        if len(out) == len(poses):
            return out
    return None


CHAIN_STEP = 0.05  # metres between the poses IK follows along a straight move of the hand


def _follow(arm, start: np.ndarray, goal: np.ndarray, q: np.ndarray,
            rng: np.random.Generator) -> np.ndarray | None:
    """IK at ``goal`` reached from ``q`` (at ``start``) through intermediate poses
    ``CHAIN_STEP`` apart, each seeding the next: solved in one jump, a long move in (0.2 m
    from staging to pre-grasp, arm stretched low) lands on another branch of the arm more
    often than not. None when a step has no solution or jumps (over 1 rad in a joint). The
    one jump is tried first: it mostly works, and each step is an IK solve."""
    direct = arm.ik(goal, rng, restarts=3, seed_q=q)
    if direct is not None and float(np.max(np.abs(direct - q))) <= 1.0:
        return direct
    n = int(math.ceil(float(np.linalg.norm(goal[:3, 3] - start[:3, 3])) / CHAIN_STEP))
    if n <= 1:
        return None
    for j in range(1, n + 1):
        pose = goal.copy()
        pose[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * (j / n)
        nxt = arm.ik(pose, rng, restarts=3, seed_q=q)
        if nxt is None or float(np.max(np.abs(nxt - q))) > 1.0:
            return None
        q = nxt
    return q


def hand_clear(geo: GeometricScene, robot: MobileManipulator, grasp_world: np.ndarray,
               ignore: frozenset[str] = frozenset(), exact: bool = False) -> bool:
    """Whether the open hand with its gripper at ``grasp_world`` touches nothing in the
    scene (``ignore`` excepted): a test without inverse kinematics that sorts out spots and
    grasps no arm configuration can use. By the hand's two boxes, or (``exact``) where
    those touch something, by its exact hull, as the arm's checks decide: the finger box
    reaches a centimetre below fingertips that close on a fork's handle tilted from above,
    the hull does not."""
    if not geo.collides(open_hand_objects(robot, grasp_world), ignore):
        return True
    if not exact:
        return False
    chain = robot.chain
    hull = col.fcl.CollisionObject(hull_geometry(chain, HAND_LINK), col.fcl.Transform())
    col.set_pose(hull, grasp_world @ tf.invert(chain.after7[GRASP_LINK])
                 @ chain.after7[HAND_LINK])
    return not geo.collides([hull], ignore)


def open_hand_objects(robot: MobileManipulator, grasp_world: np.ndarray) -> list:
    """Fresh FCL objects of the open hand with its gripper at ``grasp_world``."""
    chain = robot.chain
    hand = grasp_world @ tf.invert(chain.after7[GRASP_LINK]) @ chain.after7[HAND_LINK]
    objs = []
    for shape in chain.shapes[HAND_LINK]:
        obj = col.fcl.CollisionObject(shape.geometry(), col.fcl.Transform())
        col.set_pose(obj, hand @ shape.local)
        objs.append(obj)
    return objs


def sweep_clear(geo: GeometricScene, robot: MobileManipulator, poses: list[np.ndarray],
                shape: ItemShape | None = None, grasp: Grasp | None = None,
                ignore: frozenset[str] = frozenset(), step: float = 0.04,
                exact: bool = False) -> bool:
    """Whether the open hand, and the item of ``shape`` held with ``grasp`` if given, touch
    nothing along the straight lines through gripper ``poses`` (every ``step`` metres):
    ``hand_clear`` (``exact`` as there) along the way in, no IK needed, so that spots and
    grasps whose way is blocked by a neighbour do not take the IK budget."""
    for a, b in zip(poses, poses[1:], strict=False):
        n = max(1, int(math.ceil(float(np.linalg.norm(b[:3, 3] - a[:3, 3])) / step)))
        for j in range(n + 1):
            pose = b.copy()
            pose[:3, 3] = a[:3, 3] + (b[:3, 3] - a[:3, 3]) * (j / n)
            if not hand_clear(geo, robot, pose, ignore, exact):
                return False
            if shape is not None and grasp is not None and geo.collides(
                    shape_objects(shape, pose @ tf.invert(grasp.item_T_grasp)), ignore):
                return False
    return True


def straight(planner: MotionPlanner, checker: ArmChecker, a: np.ndarray, b: np.ndarray,
             what: str) -> MotionPath:
    line = planner.arm_segment(a, b)
    if not checker.valid_batch(line):
        bad = next(q for q in line if not checker.valid(q))
        raise PrimitiveFailure("blocked", f"{what} collides with {checker.explain(bad)}")
    return MotionPath(np.vstack([a, line]), 0.0, 0, "straight")


FOLLOW_END = 0.2  # radians (any joint) the followed line's last solution may miss the goal's


def followed_line(arm, start: np.ndarray, goal: np.ndarray, qa: np.ndarray, qb: np.ndarray,
                  rng: np.random.Generator) -> list[np.ndarray] | None:
    """Configurations along the hand's straight line from ``start`` (at ``qa``) to ``goal``
    (at ``qb``), ``CHAIN_STEP`` apart, each solved from the last and ending at ``qb``: the
    joint-space line between the ends of a long move (a hand carried 0.4 m into a shelf and
    sideways) bows away from the hand's line, into the carcass, where the followed one keeps
    to it. None when a step has no solution, jumps, or ends on another branch than ``qb``."""
    n = int(math.ceil(float(np.linalg.norm(goal[:3, 3] - start[:3, 3])) / CHAIN_STEP))
    out, q = [qa], qa
    for j in range(1, n):
        pose = goal.copy()
        pose[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * (j / n)
        nxt = arm.ik(pose, rng, restarts=3, seed_q=q)
        if nxt is None or float(np.max(np.abs(nxt - q))) > 1.0:
            return None
        out.append(nxt)
        q = nxt
    if float(np.max(np.abs(qb - q))) > max(FOLLOW_END, float(np.max(np.abs(qb - qa))) / n * 2):
        return None
    return [*out, qb]


def straight_through(planner: MotionPlanner, checker: ArmChecker, configs: list[np.ndarray],
                     what: str) -> MotionPath:
    """``straight`` through consecutive configurations."""
    rows = [configs[0]]
    for a, b in zip(configs, configs[1:], strict=False):
        rows.append(straight(planner, checker, a, b, what).waypoints[1:])
    return MotionPath(np.vstack(rows), 0.0, 0, "straight")


# ------------------------------------------------------------------- carry configuration

def carry_config(geo: GeometricScene, robot: MobileManipulator, side: str, grasp: Grasp,
                 item: str, rng: np.random.Generator) -> np.ndarray:
    """Joint values that hold ``item`` upright above the shoulder plate, inside the robot's
    footprint, free of the scene and the other arm (checked with the item attached)."""
    for q in carry_configs(geo, robot, side, grasp, item, rng):
        return q
    raise PrimitiveFailure("carry", f"no way to carry {item} upright in the {side} hand")


def carry_configs(geo: GeometricScene, robot: MobileManipulator, side: str, grasp: Grasp,
                  item: str, rng: np.random.Generator):
    """The free carry configurations of ``carry_config``, best first (a generator)."""
    arm = robot.arms[side]
    a_item = grasp.item_T_grasp[:3, 2]
    y = -0.21 if side == "right" else 0.21
    plate = robot.plate_z() + PLATE[2]
    base = robot.base_pose()
    headings = []
    if abs(a_item[2]) < 0.5:  # side grasp: point the gripper forward
        headings.append(-math.atan2(a_item[1], a_item[0]))
    headings += [0.0, math.pi / 2, -math.pi / 2, math.pi]
    shape = geo.shapes[item]
    for heading in headings:
        for dz in (0.42, 0.5, 0.35, 0.6):
            for dx in (0.02, 0.1, -0.06):
                z = plate + dz + shape.half_height
                item_pose = base @ tf.make(tf.rot_z(heading), (dx, y, z))
                target = item_pose @ grasp.item_T_grasp
                q = arm.ik(target, rng, restarts=3, seed_q=np.array(TUCK))
                if q is None:
                    continue
                checker = ArmChecker(geo, robot, side)
                if checker.valid(q) and _free_at_travel_lift(geo, robot, side, q):
                    yield q


def _free_at_travel_lift(geo: GeometricScene, robot: MobileManipulator, side: str,
                         q: np.ndarray) -> bool:
    """Whether arm ``side`` at ``q`` is also free with the torso at travel height: a carried
    item is driven around at that height next, and a hold that fits where the robot took
    the item (high, over a counter) may put the item into the stove beside it lower down."""
    saved = robot.lift
    if abs(saved - TRAVEL_LIFT) < 1e-6:
        return True
    try:
        robot.set_lift(TRAVEL_LIFT)
        return ArmChecker(geo, robot, side).valid(q)
    finally:
        robot.set_lift(saved)


# Joint-1 turns (outward) and joint-2 changes of the tuck where the tuck itself is taken: the
# other hand carries a plate 24 cm across over the shoulder plate, into this arm's tuck.
REST_VARIANTS = ((0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (0.5, 0.4), (1.4, 0.0), (0.0, 0.4))
READY_VARIANTS = ((0.8, 0.0), (1.4, 0.0), (0.8, -0.5), (1.4, -0.5))


def rest_config(geo: GeometricScene, robot: MobileManipulator, side: str) -> np.ndarray:
    """Where an empty arm waits: the tuck, or where what the other hand carries is in the
    tuck's way, the tuck turned outward, or last the arm raised (``READY``, turned outward:
    a tray carried over the middle of the shoulder plate leaves no tuck free), checked here
    and at travel height; the tuck when none is free (the planner then says what it hits)."""
    return next(rest_configs(geo, robot, side), np.array(TUCK))


def rest_configs(geo: GeometricScene, robot: MobileManipulator, side: str
                 ) -> Iterator[np.ndarray]:
    """The free waiting poses of ``rest_config``, in its order."""
    checker = ArmChecker(geo, robot, side)
    out = -1.0 if side == "right" else 1.0
    for base, variants in ((TUCK, REST_VARIANTS), (READY, READY_VARIANTS)):
        for turn, raise_ in variants:
            q = np.array(base)
            q[0] += out * turn
            q[1] += raise_
            if checker.valid(q) and _free_at_travel_lift(geo, robot, side, q):
                yield q


def tuck_or_carry(geo: GeometricScene, robot: MobileManipulator, side: str,
                  rng: np.random.Generator) -> np.ndarray:
    arm = robot.arms[side]
    if arm.held is None:
        return rest_config(geo, robot, side)
    return carry_config(geo, robot, side, arm.held.grasp, arm.held.item, rng)


# ------------------------------------------------------------------- the sequences

class Manipulator:
    """Plans whole manipulation sequences for the executor (one per action kind)."""

    def __init__(self, geo: GeometricScene, robot: MobileManipulator, planner: MotionPlanner,
                 rng: np.random.Generator, approach_tries: int = 4) -> None:
        self.geo = geo
        self.robot = robot
        self.planner = planner
        self.rng = rng
        self.approach_tries = approach_tries
        self.checks = 0

    # --------------------------------------------------------------- navigation
    def go_to(self, motion: Motion, goal) -> None:
        result = self.planner.plan_base(self.geo, self.robot, goal, self.rng)
        motion.add_path("base", result)
        self.robot.set_base(*goal)

    def walk_to_room(self, room: str) -> Motion:
        motion = Motion()
        self._travel_posture(motion)
        goal = room_pose(self.geo, self.robot, room, self.rng)
        if goal is None:
            raise PrimitiveFailure("blocked", f"no free spot for the robot in {room}")
        self._go(motion, goal)
        return motion

    def walk_to_furniture(self, furniture: str) -> Motion:
        motion = Motion()
        self._travel_posture(motion)
        goals = approach_poses(self.geo, self.robot, furniture, self.rng, count=4)
        if not goals and self.planner.config.exact_base:
            # The travel box fits nowhere in front: the robot itself may.
            goals = approach_poses(self.geo, self.robot, furniture, self.rng, count=4,
                                   checker=ExactBaseChecker(self.geo, self.robot))
        if not goals:
            raise PrimitiveFailure("blocked", f"there is no room to stand in front of "
                                              f"{furniture}")
        last = None
        for goal in goals:
            try:
                self._go(motion, goal)
                return motion
            except PrimitiveFailure as err:
                last = err
        raise PrimitiveFailure("unreachable", f"cannot drive to {furniture}: {last.reason}")

    def _go(self, motion: Motion, goal) -> None:
        saved = Pose.of(self.robot)
        mark = len(motion.segments)
        try:
            self._back_out(motion)
        except PrimitiveFailure:
            saved.restore(self.robot)
            raise
        result = self.planner.plan_base(self.geo, self.robot, goal, self.rng)
        if isinstance(result, MotionFailure):
            del motion.segments[mark:]
            saved.restore(self.robot)
            raise PrimitiveFailure("unreachable", result.reason)
        motion.add_path("base", result)
        self.robot.set_base(*goal)

    def _lift_free(self, lift: float) -> bool:
        try:
            lift_motion(self.geo, self.robot, lift)
            return True
        except PrimitiveFailure:
            return False

    def _back_out(self, motion: Motion, step: float = 0.02, most: float = 0.6,
                  until: Callable[[], bool] | None = None) -> None:
        """Where the robot stands close in front of a piece, the box the base planner moves
        (around the whole robot) may touch the piece though the robot itself does not:
        back straight out, every step checked exactly (body, both arms and what they hold),
        until that box is free (``until``: until that holds). When no step back gets there,
        the robot stays where it is."""
        geo, robot = self.geo, self.robot
        checker = BaseChecker(geo, robot)
        done = until or (lambda: checker.valid(*robot.base))
        if done():
            return
        x, y, yaw = (float(v) for v in robot.base)
        c, s = math.cos(yaw), math.sin(yaw)
        # Straight back first; then back and aside, and aside (a piece beside the robot,
        # a stove next to the counter it took something from, is not left by backing up).
        for back, aside in ((1.0, 0.0), (0.7, 0.7), (0.7, -0.7), (0.0, 1.0), (0.0, -1.0)):
            dx, dy = -back * c - aside * s, -back * s + aside * c
            path = [robot.base.copy()]
            for k in range(1, int(most / step) + 1):
                d = k * step
                pose = (x + d * dx, y + d * dy, yaw)
                robot.set_base(*pose)
                if any(col.any_collision(geo.manager, obj)
                       for obj in robot.body_objects.values()) \
                        or not all(ArmChecker(geo, robot, side).valid(arm.q)
                                   for side, arm in robot.arms.items()):
                    break  # blocked this way: try the next
                path.append(np.array(pose))
                if done():
                    motion.segments.append(Segment("base", np.array(path)))
                    return
            robot.set_base(x, y, yaw)
        # Nothing gained: stay, and let the caller's check speak.

    def _travel_posture(self, motion: Motion) -> None:
        """Both arms in their tuck/carry configuration and the torso at travel height."""
        for side in ("right", "left"):
            arm = self.robot.arms[side]
            free = ArmChecker(self.geo, self.robot, side).valid(arm.q)
            if arm.held is not None and free \
                    and _free_at_travel_lift(self.geo, self.robot, side, arm.q):
                # Already holding it in a carry pose (the grab ended in one) that is still
                # free: a fresh one may not be, with the other hand's load beside it now.
                continue
            if not free:
                # The two arms' checks do not always agree (docs/geometry.md, *Limits*): the
                # other arm may hold its load where this arm's check has them touch, though
                # that arm's check passed. Moved to another carry pose, it frees this one.
                self._other_arm_aside(motion, side, freeing=True)
            goal = tuck_or_carry(self.geo, self.robot, side, self.rng)
            if float(np.max(np.abs(goal - arm.q))) > 1e-6:
                motion.add_path("arm", self.planner.plan_arm(self.geo, self.robot, side, goal,
                                                             self.rng), side)
                self.robot.set_arm(side, goal)
        if abs(self.robot.lift - TRAVEL_LIFT) > 1e-6:
            try:
                values = lift_motion(self.geo, self.robot, TRAVEL_LIFT)
            except PrimitiveFailure:
                # Standing close under a counter's edge: back away, then move the torso.
                self._back_out(motion, until=lambda: self._lift_free(TRAVEL_LIFT))
                values = lift_motion(self.geo, self.robot, TRAVEL_LIFT)
            motion.segments.append(Segment("lift", values))
            self.robot.set_lift(TRAVEL_LIFT)

    # ---------------------------------------------------------------- at a piece
    def at_furniture(self, furniture: str, target_z: float,
                     attempt: Callable[[Motion], None],
                     aboves: tuple[float, ...] = (0.15, 0.3, -0.05),
                     gaps: tuple[float, float] = (0.03, 0.3),
                     stances: list[tuple[float, float, float]] | None = None,
                     with_here: bool = True, side: str | None = None,
                     later: list[tuple[float, float, float]] | None = None) -> Motion:
        """Try ``attempt`` (which appends arm segments) from a few base poses and torso
        heights in front of ``furniture``; the first that works is the motion. ``stances``
        (from ``reach_stances``: where the arm has the target in front of it) come first,
        then where the robot stands (unless ``with_here`` is false); without them, sampled
        approach poses follow. The robot ends where the motion leaves it; on failure it is
        restored. When arm ``side`` finds no path (kind "motion") and the other arm holds
        something, that arm is moved to another carry pose once and ``attempt`` retried: two
        carried items can hem an arm in. ``later``: stances to try after all of those."""
        start = Pose.of(self.robot)
        reasons: list[str] = []
        details: list[str] = []
        aside_tried = False
        here = tuple(float(v) for v in self.robot.base)
        if stances:
            poses = list(stances)
            if with_here and all(float(np.max(np.abs(np.array(here) - np.array(p)))) > 1e-6
                                 for p in poses):
                poses.append(here)
        else:
            poses = [here]
            poses += approach_poses(self.geo, self.robot, furniture, self.rng,
                                    count=self.approach_tries, gaps=gaps)
        poses += later or []
        stuck = False  # the robot cannot leave where it stands: only ``here`` is worth trying
        leave_known: bool | None = None
        for base in poses:
            moves = float(np.max(np.abs(np.array(base) - np.array(here)))) > 1e-6
            if stuck and moves:
                continue
            for lift in dict.fromkeys(lift_for(self.robot, target_z, a) for a in aboves):
                start.restore(self.robot)
                motion = Motion()
                try:
                    if moves:
                        try:
                            self._go(motion, base)
                        except PrimitiveFailure as err:
                            # No drive there: no torso height changes that.
                            start.restore(self.robot)
                            if leave_known is None:
                                leave_known = self._can_leave()
                            stuck = not leave_known
                            reasons.append(err.reason)
                            details.extend(err.details)
                            break
                    if abs(lift - self.robot.lift) > 1e-6:
                        motion.segments.append(Segment("lift", lift_motion(self.geo,
                                                                           self.robot, lift)))
                        self.robot.set_lift(lift)
                    attempt(motion)
                    return motion
                except PrimitiveFailure as err:
                    reasons.append(err.reason)
                    details.extend(err.details)
                    # No path, or no IK (the other arm's load in the way at staging): move
                    # the other arm to another carry pose once and try again.
                    if err.kind not in ("motion", "grasp", "place") or side is None \
                            or aside_tried or (err.kind != "motion" and self._other_empty(side)):
                        continue
                    aside_tried = True
                    try:
                        if self._other_arm_aside(motion, side):
                            attempt(motion)
                            return motion
                    except PrimitiveFailure as again:
                        reasons.append(again.reason)
                        details.extend(again.details)
        start.restore(self.robot)
        raise PrimitiveFailure("unreachable", _summarize(reasons), details)

    def _other_empty(self, side: str) -> bool:
        return self.robot.arms["left" if side == "right" else "right"].held is None

    def _can_leave(self) -> bool:
        """Whether the base can drive off from where it stands (after backing out, as
        ``_go`` does); the robot is left where it was."""
        saved = Pose.of(self.robot)
        try:
            self._back_out(Motion())
            return BaseChecker(self.geo, self.robot).valid(*self.robot.base)
        finally:
            saved.restore(self.robot)

    def _other_arm_aside(self, motion: Motion, side: str, freeing: bool = False) -> bool:
        """Move the arm that is not ``side`` out of its way: an empty arm to its tuck, a
        holding one to the carry pose most unlike its present one (of the first few that
        are free). ``freeing``: an empty arm to a waiting pose from which the check of arm
        ``side`` finds that arm free, first (the two arms' checks do not always agree:
        docs/geometry.md, *Limits*). False when none can be reached."""
        geo, robot = self.geo, self.robot
        other = "left" if side == "right" else "right"
        arm = robot.arms[other]
        if arm.held is None and not freeing:
            goals = [rest_config(geo, robot, other)]
        elif arm.held is None:
            here = arm.q.copy()

            def frees(q: np.ndarray) -> bool:
                robot.set_arm(other, q)
                ok = ArmChecker(geo, robot, side).valid(robot.arms[side].q)
                robot.set_arm(other, here)
                return ok

            goals = [q for q in rest_configs(geo, robot, other) if frees(q)][:2] \
                or [rest_config(geo, robot, other)]
        else:
            found = []
            for q in carry_configs(geo, robot, other, arm.held.grasp, arm.held.item, self.rng):
                found.append(q)
                if len(found) >= 6:
                    break
            goals = sorted(found, key=lambda q: -float(np.max(np.abs(q - arm.q))))[:2]
        for q in goals:
            if float(np.max(np.abs(q - arm.q))) < 0.3:
                continue
            result = self.planner.plan_arm(geo, robot, other, q, self.rng)
            if isinstance(result, MotionPath):
                motion.add_path("arm", result, other)
                robot.set_arm(other, q)
                return True
        return False

    # -------------------------------------------------------------------- grab
    def grab(self, item: str, furniture: str, side: str,
             then: tuple[str, str] | None = None, suited_only: bool = False) -> Motion:
        """Take ``item`` from ``furniture`` with hand ``side``. ``then`` (holder, relation):
        where the plan puts the item next, so that the grasp suits it (see ``for_next``;
        ``suited_only``: only grasps that suit it). When that fails inside a shelf and an
        item in front is in the way, that item is first moved aside, to another spot
        inside the same piece, within the one action (``_grab_past``). Before that, on an
        action's retry (the base checked exactly, ``MotionConfig.exact_base``), the grasps
        that come in beside their straight way or pitched sideways are tried
        (``_grab_beside``): on a first try they would take the place of grasps that the
        retry finds (a grab that succeeded on its retry then took another grasp, and the
        plan failed at the next grab, benchmark task 0)."""
        try:
            return self._grab(item, furniture, side, then, suited_only)
        except PrimitiveFailure as err:
            first = err
        details = list(first.details)
        if first.kind in ("grasp", "unreachable") and self.planner.config.exact_base:
            try:
                return self._grab_beside(item, furniture, side, then, suited_only)
            except PrimitiveFailure as again:
                details += again.details
        blockers = in_the_way(self.geo, item, furniture) \
            if first.kind in ("grasp", "unreachable") else []
        # (no use where the open hand fits at no grasp at all, the blockers gone: a
        # pancake flat on a shelf; a fork beside a cereal box fits once the box is moved)
        if not blockers or not any(
                hand_clear(self.geo, self.robot, world, frozenset({item, *blockers}))
                for _g, world in world_grasps(self.geo, item, furniture, "inside",
                                              side_too=True)):
            raise PrimitiveFailure(first.kind, first.reason, details)
        try:
            return self._grab_past(item, furniture, side, then, suited_only, blockers)
        except PrimitiveFailure as again:
            raise PrimitiveFailure(first.kind, first.reason,
                                   [*details, *again.details]) from None

    def _grab_beside(self, item: str, furniture: str, side: str,
                     then: tuple[str, str] | None, suited_only: bool) -> Motion:
        """The grab by the grasps the straight search leaves out (``_grab(beside=True)``):
        pitched sideways (over a flat item beside: a cupcake in a fridge's corner with a
        pancake beside it, benchmark task 14), from above tilted (a fork flat on a 0.3 m
        cabinet level, task 10), or coming in beside their straight way (a hand past a
        door's stile in front of a corner, ``jogged``); tried only after the others failed.
        A failure leaves the generator as it was: what is drawn next (the blockers' move,
        the next action) stays as it was without these grasps."""
        drawn = self.rng.bit_generator.state
        try:
            return self._grab(item, furniture, side, then, suited_only, beside=True)
        except PrimitiveFailure:
            self.rng.bit_generator.state = drawn
            raise

    def _grab_past(self, item: str, furniture: str, side: str,
                   then: tuple[str, str] | None, suited_only: bool, blockers: list[str]
                   ) -> Motion:
        """Take a blocker out with hand ``side``, put it back inside ``furniture`` out of
        ``item``'s way, then take ``item``. The blocker stays inside the piece, so the
        symbolic state is the one the plain grab has. Planned in the scene as it will be,
        which is restored afterwards: nothing moves before ``Motion.apply``."""
        geo, robot = self.geo, self.robot
        start = Pose.of(robot)
        reasons: list[str] = []
        for blocker in blockers[:2]:
            avoid = _keep_clear_of(geo, item, furniture, blocker)
            saved = geo.item_poses[blocker].copy()
            start.restore(robot)
            try:
                take = self._grab(blocker, furniture, side)
                grasp = next(seg.grasp for seg in take.segments if seg.kind == "attach")
                geo.lift_item(blocker)
                robot.attach(side, blocker, geo.shapes[blocker], grasp)
                # (out of the way leaves few spots: look harder than a plain put does)
                put = self._place(blocker, furniture, "inside", side, avoid=avoid, tries=150)
                spot = next(seg.pose for seg in put.segments if seg.kind == "release")
                robot.detach(side)
                geo.drop_item(blocker, spot)
                final = self._grab(item, furniture, side, then, suited_only)
                parts = (take, put, final)
                return Motion([seg for m in parts for seg in m.segments],
                              sum(m.planning_time for m in parts), sum(m.checks for m in parts))
            except PrimitiveFailure as err:
                reasons.append(f"moving {blocker} aside: {err.reason}")
            finally:
                if robot.arms[side].held is not None:
                    robot.detach(side)
                geo.drop_item(blocker, saved)
        start.restore(robot)
        raise PrimitiveFailure("blocked", _summarize(reasons), reasons)

    def _grab(self, item: str, furniture: str, side: str,
              then: tuple[str, str] | None = None, suited_only: bool = False,
              beside: bool = False) -> Motion:
        """The grab, by the grasps that come straight in and out, and the level sideways
        ones, judged by the hand's boxes; ``beside``: by the others only, judged by its
        exact hull where the boxes touch: the pitched sideways grasps, those from above
        tilted (``tilted_grasps``), and those that come in beside their straight way
        (``jogged``), with moves that follow the hand's line where the joint-space line
        collides (``_line``)."""
        geo = self.geo
        relation = "inside" if geo.support_of(item) and geo.support_of(item)[1] == "inside" \
            else "on"
        relation = reach_relation(geo, furniture, relation)
        # Grasps whose open hand would already be in a shelf, a wall or a neighbour are no
        # use: leaving them out here lets the IK budget go to those that can work.
        shape = geo.shapes[item]
        mine = frozenset({item})
        # id of a grasp's world pose -> how high it lifts, and the sideways offset of its way
        # in and out (None: straight)
        routes: dict[int, tuple[float, np.ndarray | None]] = {}
        lateral = geo.frame(furniture)[:3, 1] if relation == "inside" else None

        def lifted_clear(world: np.ndarray, offset: np.ndarray | None, exact: bool
                         ) -> float | None:
            # The item in the hand on its way out touches nothing; a wine glass pulled out
            # over the plate in front of it is lifted over it first.
            level = level_moves(shape, world, relation)
            over = over_top(geo.item_poses[item], shape, world)
            held = Grasp(tf.invert(geo.item_poses[item]) @ world, 0.0, "")
            for lift in (LIFT_ITEM, *LIFT_OVER, LIFT_SLIDE) if relation == "inside" \
                    else (0.05,):
                poses = grab_poses(geo, furniture, world, relation, lift, level, over)
                poses = poses[3:] if offset is None else jogged(poses, offset)[4:]
                # (from the lifted pose: settled by physics, the item may touch its support)
                if sweep_clear(geo, self.robot, poses, shape, held, ignore=mine, exact=exact):
                    return lift
            return None

        def route(world: np.ndarray, offset: np.ndarray | None, exact: bool) -> float | None:
            # The open hand on its way in, and the item in it on its way out, touch nothing;
            # how high the item is lifted, or None.
            poses = grab_poses(geo, furniture, world, relation, 0.0,
                               level_moves(shape, world, relation),
                               over_top(geo.item_poses[item], shape, world))
            way_in = poses[:3] if offset is None else jogged(poses, offset)[:4]
            if not sweep_clear(geo, self.robot, way_in, ignore=mine, exact=exact):
                return None
            return lifted_clear(world, offset, exact)

        def clear(grasp: Grasp, world: np.ndarray) -> bool:
            # Straight in and out, by the hand's boxes; ``beside``: the routes those left out,
            # by the hand's exact hull, straight or beside the straight way and sideways onto
            # the grasp, past a stile in front of a corner (``jogged``).
            if not hand_clear(geo, self.robot, world, mine, exact=beside):
                return False
            lift = None
            if not beside or id(grasp) not in before or not (
                    hand_clear(geo, self.robot, world, mine)
                    and route(world, None, False) is not None):
                lift = route(world, None, beside)
            if lift is not None:
                routes[id(world)] = (lift, None)
                return True
            if not beside or lateral is None or sideways(geo, furniture, world, relation):
                return False
            for size in JOGS:
                for sign in (1.0, -1.0):
                    lift = route(world, sign * size * lateral, True)
                    if lift is not None:
                        routes[id(world)] = (lift, sign * size * lateral)
                        return True
            return False

        # ``beside``: also the pitched sideways grasps and those from above tilted; those
        # the straight search had (``before``) come in by routes it did not take only.
        before = {id(g) for g, _w in world_grasps(geo, item, furniture, relation,
                                                   side_too=True)} if beside else set()
        extra = tilted_grasps(shape) if beside else ()
        found = world_grasps(geo, item, furniture, relation, side_too=True,
                             pitched_side=beside, extra=extra)
        grasps = [gw for gw in found if clear(*gw)]
        if beside:  # pitched sideways first, then tilted from above, then those jogged
            tilted = {id(g) for g in extra}
            grasps.sort(key=lambda gw: 2 if routes[id(gw[1])][1] is not None
                        else 1 if id(gw[0]) in tilted else 0)
        tried = BESIDE_TRIED if beside else 8  # grasps IK is tried for
        if then is not None:
            fit = [gw for gw in grasps if suits(geo, float(gw[1][2, 2]), *then)]
            # Those that suit the next place first, but not only them: a plate's upright
            # pinches suit a basin and reach into no 0.3 m cabinet level, where a pitched
            # one does (the put then regrasps).
            rest = [gw for gw in grasps if not any(gw is f for f in fit)]
            grasps = fit[:tried] + ([] if suited_only else rest[:tried // 2])
            tried = len(grasps)
        if not grasps:
            raise PrimitiveFailure("grasp", f"no grasp of {item} can be reached from the front "
                                            f"of {furniture}")
        point = geo.item_poses[item][:3, 3]
        target_z = float(point[2])
        stances = reach_stances(geo, self.robot, furniture, point, side,
                                reaches_for(self.robot, target_z, relation),
                                count=self.approach_tries)

        def attempt(motion: Motion) -> None:
            last = "no grasp was reachable"
            free = ArmChecker(geo, self.robot, side)
            touching = ArmChecker(geo, self.robot, side, ignore=frozenset({item}))

            deeper, kind = None, "grasp"  # a failure past IK says more than one at IK
            seen: list[str] = []
            for grasp, world in grasps[:tried]:
                lift, offset = routes[id(world)]
                poses = grab_poses(geo, furniture, world, relation, lift,
                                   level_moves(shape, world, relation),
                                   over_top(geo.item_poses[item], shape, world))
                at = 2 if offset is None else 3  # the grasp's place among the poses
                if offset is not None:
                    poses = jogged(poses, offset)

                def valid(k: int, q: np.ndarray, at: int = at) -> bool:
                    # The way in must be free; from the grasp on the arm may touch the item.
                    # Checking the lifted and backing-out poses here too (the arm only: the
                    # item is not attached yet) lets IK try another elbow posture for a
                    # branch that fits at the grasp but meets the shelf above once lifted.
                    return (free if k < at else touching).valid(q)

                qs = ik_chain(self.robot, side, poses, self.rng, valid=valid)
                if qs is None:
                    last = f"no inverse kinematics for a {grasp.label} grasp of {item}" + \
                        ("" if offset is None else " coming in beside it")
                    seen.append(last)
                    continue
                try:
                    self._grab_with(motion, item, side, grasp, qs, at,
                                    poses if beside else None)
                    return
                except PrimitiveFailure as err:
                    deeper = deeper or err.reason
                    seen.extend(err.details)
                    kind = "motion" if err.kind == "motion" else kind
            raise PrimitiveFailure(kind, deeper or last, seen)

        return self.at_furniture(furniture, target_z, attempt, _aboves(relation),
                                 stances=stances, side=side)

    def _line(self, checker: ArmChecker, qs: list[np.ndarray], poses: list[np.ndarray] | None,
              j: int, side: str, what: str) -> MotionPath:
        """The straight move from ``qs[j]`` to ``qs[j + 1]``: the joint-space line, else
        (given the hand's ``poses``) the hand's straight line followed (``followed_line``)."""
        try:
            return straight(self.planner, checker, qs[j], qs[j + 1], what)
        except PrimitiveFailure:
            if poses is None:
                raise
            configs = followed_line(self.robot.arms[side], poses[j], poses[j + 1], qs[j],
                                    qs[j + 1], self.rng)
            if configs is None:
                raise
            return straight_through(self.planner, checker, configs, what)

    def _grab_with(self, motion: Motion, item: str, side: str, grasp: Grasp, qs,
                   at: int = 2, poses: list[np.ndarray] | None = None) -> None:
        """Plan to a staging pose outside the holder (``qs[0]``), go straight in through
        the configurations up to the grasp (``qs[at]``), close, lift, come straight out
        through the rest, plan to the carry configuration. ``poses``: the hand's poses at
        ``qs``, for moves whose joint-space line collides (``_line``)."""
        geo, robot, planner = self.geo, self.robot, self.planner
        mark = len(motion.segments)
        arm = robot.arms[side]
        start_q = arm.q.copy()
        try:
            free = ArmChecker(geo, robot, side)
            motion.add_path("arm", planner.plan_arm(geo, robot, side, qs[0], self.rng,
                                                    checker=free), side)
            for j in range(at - 1):
                motion.add_path("arm", self._line(free, qs, poses, j, side, "reaching in"),
                                side)
            robot.set_arm(side, qs[at - 1])
            touching = ArmChecker(geo, robot, side, ignore=frozenset({item}))
            motion.add_path("arm", straight(planner, touching, qs[at - 1], qs[at],
                                            "closing in"), side)
            robot.set_arm(side, qs[at])
            motion.segments.append(Segment("attach", side=side, item=item, grasp=grasp))
            saved_pose = geo.item_poses[item]
            robot.attach(side, item, geo.shapes[item], grasp)
            geo.lift_item(item)
            try:
                holding = ArmChecker(geo, robot, side)
                motion.add_path("arm", straight(planner, holding, qs[at], qs[at + 1],
                                                "lifting"), side)
                for j in range(at + 1, len(qs) - 1):
                    motion.add_path("arm", self._line(holding, qs, poses, j, side,
                                                      "pulling out"), side)
                robot.set_arm(side, qs[-1])
                carry = carry_config(geo, robot, side, grasp, item, self.rng)
                motion.add_path("arm", planner.plan_arm(geo, robot, side, carry, self.rng),
                                side)
                robot.set_arm(side, carry)
            finally:
                robot.detach(side)
                geo.drop_item(item, saved_pose)
        except PrimitiveFailure:
            del motion.segments[mark:]
            robot.set_arm(side, start_q)
            raise

    # ------------------------------------------------------------------- place
    def place(self, item: str, furniture: str, relation: str, side: str) -> Motion:
        """Put the held ``item`` down ``relation`` ``furniture``. When that fails and the
        hand holds the item in a way that does not suit the place (``suits``: from above
        into a shelf, level into a basin), the item is set down nearby, taken again with a
        grasp that suits, and put there: a regrasp, within the one action. A plate that
        finds no way in lying flat is stood on edge (``_stand_and_place``)."""
        start = Pose.of(self.robot)
        try:
            return self._place_flat(item, furniture, relation, side)
        except PrimitiveFailure as err:
            shape = self.geo.shapes[item]
            if err.kind == "state" or shape.cls not in STANDS_ON_EDGE \
                    or shape.family != "dish" \
                    or reach_relation(self.geo, furniture, relation) != "inside":
                raise
            start.restore(self.robot)
            try:
                return self._stand_and_place(item, furniture, relation, side)
            except PrimitiveFailure as again:
                raise PrimitiveFailure(err.kind, err.reason,
                                       [*err.details, *again.details]) from None

    def _stand_and_place(self, item: str, furniture: str, relation: str, side: str
                         ) -> Motion:
        """Put a plate into a shelf standing on edge, its well to the front, held by a rim
        pinch from above at the side of its rim: the hand then comes in level from the
        front. Flat, a 0.24 m plate takes a level's whole reachable depth (the arm reaches
        about 0.3 m into it), and a dishwasher's 0.37 m opening has room for one across:
        on edge it stands 3 cm deep, behind a flat one or another on edge. A plate held
        otherwise (the pitched pinch it is taken off a shelf with) is set down nearby and
        taken again by such a pinch first."""
        held = self.robot.arms[side].held
        shape = self.geo.shapes[item]
        from_above = tuple(g for g in shape.grasps if g.item_T_grasp[2, 2] < -0.99)
        if any(g is held.grasp for g in from_above):
            return self._place(item, furniture, relation, side, on_edge=True)
        return self._set_down_then_place(item, furniture, relation, side, 2, "on edge",
                                         grasps=from_above, on_edge=True)

    def _place_flat(self, item: str, furniture: str, relation: str, side: str) -> Motion:
        """``place`` without standing a plate on edge."""
        try:
            return self._place_within_reach(item, furniture, relation, side)
        except PrimitiveFailure as err:
            held = self.robot.arms[side].held
            turns = turned_grasps(self.geo, held.shape, held.grasp, furniture, relation) \
                if err.kind == "no_space" and held is not None \
                and reach_relation(self.geo, furniture, relation) == "inside" else []
            if turns:
                try:
                    return self._turn_and_place(item, furniture, relation, side, turns)
                except PrimitiveFailure as again:
                    raise PrimitiveFailure(err.kind, err.reason,
                                           [*err.details, *again.details]) from None
            # (a spot is free for the hand that puts the item there: where the held grasp
            # does not suit, "no space" is about that hand, and another grasp may find one)
            if err.kind == "state" or held is None or \
                    suits(self.geo, float(held.grasp.item_T_grasp[2, 2]), furniture, relation):
                raise
            try:
                return self._regrasp_and_place(item, furniture, relation, side)
            except PrimitiveFailure as again:
                raise PrimitiveFailure(err.kind, err.reason,
                                       [*err.details, *again.details]) from None

    def _place_within_reach(self, item: str, furniture: str, relation: str, side: str
                            ) -> Motion:
        """``_place``; where the arm reached none of its spots and a shelf has spots within
        reach that stand in front of another item, ``_place`` again with those before the
        free lanes deeper in. A free lane 0.4 m deep in a fridge is out of reach, and the
        item it would block can be moved aside by the grab that needs it."""
        try:
            return self._place(item, furniture, relation, side)
        except PrimitiveFailure as err:
            if err.kind != "unreachable" or \
                    reach_relation(self.geo, furniture, relation) != "inside":
                raise
            details = list(err.details)
            try:
                return self._place(item, furniture, relation, side, within_reach=True)
            except PrimitiveFailure as again:
                details += again.details
                if again.kind != "unreachable":
                    raise PrimitiveFailure(err.kind, err.reason, details) from None
            # One level at a time: the searches above take their three spots from the levels
            # with free lanes first, and where the arm reaches none of those (a dishwasher's
            # lowest level, 0.12 m up, for a glass held pitched) the level beside another
            # item (the upper one, one lane wide) was never tried.
            levels = by_comfort(self.geo, furniture,
                                self.geo.models[furniture].regions_for(relation))
            for region in levels if len(levels) > 1 else ():
                try:
                    return self._place(item, furniture, relation, side, within_reach=True,
                                       level=region.level)
                except PrimitiveFailure as again:
                    details += again.details
            raise PrimitiveFailure(err.kind, err.reason, details) from None

    def _regrasp_and_place(self, item: str, furniture: str, relation: str, side: str
                           ) -> Motion:
        return self._set_down_then_place(item, furniture, relation, side, 1, "regrasp")

    def _set_down_then_place(self, item: str, furniture: str, relation: str, side: str,
                             places: int, label: str, **take) -> Motion:
        """Set the held item down on one of ``places`` surfaces near ``furniture``, take it
        again (``take``: the grasps to take it by, the put's options) and put it there: a
        hand that holds the item the wrong way for the put changes its grasp."""
        geo, robot = self.geo, self.robot
        start = Pose.of(robot)
        reasons: list[str] = []
        for holder, regions in set_down_places(geo, robot, furniture, most=places):
            start.restore(robot)
            try:
                down = self._place(item, holder, "on", side, regions=regions, light=True)
            except PrimitiveFailure as err:
                reasons.append(err.reason)
                continue
            try:
                return self._take_again_and_place(item, furniture, relation, side, holder,
                                                  down, **take)
            except PrimitiveFailure as err:
                reasons.append(err.reason)
        start.restore(robot)
        raise PrimitiveFailure("place", f"{label}: no way of {item} into {furniture} worked: "
                                        f"{_summarize(reasons)}",
                               [f"{label}: {r}" for r in reasons])

    def _take_again_and_place(self, item: str, furniture: str, relation: str, side: str,
                              holder: str, down: Motion,
                              grasps: tuple[Grasp, ...] | None = None,
                              on_edge: bool = False) -> Motion:
        """After ``down`` (a planned set-down of the held ``item`` on ``holder``): the grab
        that takes it again, by a grasp that suits ``furniture`` (among ``grasps`` only, if
        given), and the put there, as one motion. The scene and the hand are left as they
        were (the motion is applied later). ``on_edge``: the put stands it on edge (the
        grasps then suit as the item will stand, not as it lies now)."""
        geo, robot = self.geo, self.robot
        held = robot.arms[side].held
        shape = geo.shapes[item]
        held_pose = geo.item_poses[item].copy()
        segments = [seg for seg in down.segments if seg.kind != "settle"]
        spot = next(seg.pose for seg in segments if seg.kind == "release")
        robot.detach(side)
        geo.drop_item(item, spot)
        try:
            if grasps is not None:
                geo.shapes[item] = replace(shape, grasps=grasps)
            try:
                again = self.grab(item, holder, side,
                                  then=None if on_edge else (furniture, relation),
                                  suited_only=not on_edge)
            finally:
                geo.shapes[item] = shape
            geo.lift_item(item)
            robot.attach(side, item, shape, _grasp_taken(again, item))
            final = self._place(item, furniture, relation, side, on_edge=on_edge)
            return Motion(segments + again.segments + final.segments,
                          down.planning_time + again.planning_time + final.planning_time,
                          down.checks + again.checks + final.checks)
        finally:
            robot.detach(side)
            geo.lift_item(item)
            geo.set_item_pose(item, held_pose)
            robot.attach(side, item, shape, held.grasp)

    def _turn_and_place(self, item: str, furniture: str, relation: str, side: str,
                        turns: list[tuple[float, list[Grasp]]]) -> Motion:
        """Where no spot fits the held item's heading, which its grasp fixes (a hand comes
        straight in), turn it: set it down on a top nearby turned halfway between its grasp
        and one a quarter turn round it, take it again by that one and put it in. A chicken
        held by its long side goes 0.24 m wide into a lane that fits its 0.18 m side. Only
        for an oblong footprint, and only after a spot search (no motion) found a spot for
        the turned heading. ``turns``: the held item's ``turned_grasps``."""
        geo, robot = self.geo, self.robot
        held = robot.arms[side].held
        shape = geo.shapes[item]
        held_pose = geo.item_poses[item].copy()
        start = Pose.of(robot)
        reasons: list[str] = []
        for delta, grasps in turns:
            robot.attach(side, item, shape, grasps[0])
            try:
                self._place(item, furniture, relation, side, probe=True)
            except PrimitiveFailure as err:
                reasons.append(f"turned {math.degrees(delta):.0f} degrees: {err.reason}")
                continue
            finally:
                robot.attach(side, item, shape, held.grasp)
                geo.set_item_pose(item, held_pose)
            for holder, regions in set_down_places(geo, robot, furniture, most=3):
                start.restore(robot)
                try:
                    down = self._place(item, holder, "on", side, regions=regions, light=True,
                                       turn=-delta / 2)
                except PrimitiveFailure as err:
                    reasons.append(f"setting {item} down turned: {err.reason}")
                    continue
                try:
                    # (only the turned grasps: the others would take it as it was)
                    return self._take_again_and_place(item, furniture, relation, side, holder,
                                                      down, grasps=tuple(grasps))
                except PrimitiveFailure as err:
                    reasons.append(f"turned: {err.reason}")
        start.restore(robot)
        raise PrimitiveFailure("no_space", f"no turn of {item} fits {furniture}: "
                                           f"{_summarize(reasons)}",
                               [f"turning: {r}" for r in reasons])

    def _place(self, item: str, furniture: str, relation: str, side: str,
               regions: tuple[Region, ...] | None = None, light: bool = False,
               avoid: Callable[[np.ndarray], bool] | None = None, tries: int = 40,
               turn: float = 0.0, probe: bool = False, within_reach: bool = False,
               on_edge: bool = False, level: int | None = None) -> Motion:
        """``place`` without the regrasp (``regions``: on those support regions instead of
        the piece's own, e.g. the bare top of a cabinet where an item is set down for a
        moment; ``light``: fewer spots, stances and torso heights, for such a set-down,
        which has other places to try; ``avoid(pose)``: spots not to use; ``tries``: spots
        sampled per region and search; ``turn``: radians the heading turns off a straight
        approach, for a set-down before a regrasp by another side; ``probe``: only whether
        a spot is found, an empty motion, no arm motion planned; ``within_reach``: see
        ``find_spot``; ``on_edge``: a dish stands on edge, ``find_edge_spot``; ``level``:
        on that level of a shelf only)."""
        geo, robot = self.geo, self.robot
        arm = robot.arms[side]
        if arm.held is None or arm.held.item != item:
            raise PrimitiveFailure("state", f"the {side} hand does not hold {item}")
        grasp = arm.held.grasp
        shape = geo.shapes[item]
        a_item = grasp.item_T_grasp[:3, 2]
        front = geo.front(furniture)
        side_grasp = abs(a_item[2]) < 0.85  # level or pitched: the approach has a heading
        reach = reach_relation(geo, furniture, relation)
        raise_by = LIFT_ITEM if reach == "inside" else 0.05
        raises: dict[bytes, float] = {}  # a spot -> how high above it the item comes in
        # Each spot search: (its regions, whether the item must stand behind the opening).
        searches = [(regions, False)] * 6
        spans: list[Region] = []
        if regions is None and reach == "inside":
            regions = by_comfort(geo, furniture, geo.models[furniture].regions_for(relation))
            if level is not None:
                regions = tuple(r for r in regions if r.level == level)
            # Right behind the door's opening first, then anywhere on the levels. The first
            # searches sample the whole level and keep the spots within the opening: a level
            # narrowed to its opening would have the jambs taken off its lanes a second time
            # (in a microwave 0.12 of its 0.47 m would be left, too narrow for a hand lane).
            spans = [opening(geo.models[furniture], r) for r in regions]
            searches = [(regions, True)] * 3 + [(regions, False)] * 3
        behind_opening = [False]  # whether the current search keeps to the opening
        # A one-level cavity (a microwave): the next item has no other level to go to, and
        # a raised one is reached from further back (see below).
        one_level = len(spans) == 1 and \
            len(geo.models[furniture].regions_for(relation)) == 1
        holder_T_world = tf.invert(geo.frame(furniture))
        # Through a door's opening and then sideways behind a jamb (``slide_poses``): only
        # into a one-level cavity, by a hand that comes in from the front.
        door = door_span(geo.models[furniture]) if one_level and side_grasp else None
        slides: dict[bytes, tuple[float, float]] = {}  # a spot -> (lateral shift, let-go back)
        in_pocket = [False]  # whether the current search wants spots behind a jamb
        yaws = self._place_yaws(a_item, side_grasp, turn)
        if door is not None and wide_for(shape, yaws[0], door):
            # An item wider than half the opening (a chicken) goes behind a jamb first, as
            # far to the side as the hand lets it: in the middle it would leave the next one
            # of its size no way in beside it.
            searches = [(regions, False)] + searches
            in_pocket[0] = True
        if on_edge:
            # (no spot search within the opening: a slide behind a jamb is for an item
            # carried flat; the level's lanes do not see a dish on edge either)
            searches = [(regions, False)] * 3
            in_pocket[0] = False
        pocket_searches = 1 if in_pocket[0] else 0

        def accept(pose: np.ndarray) -> bool:
            if avoid is not None and avoid(pose):
                return False
            local = holder_T_world @ pose
            if behind_opening[0] and not within_opening(local, shape, spans):
                return False
            # (only the search for such a spot slides: elsewhere a spot behind a jamb fails
            # its sweeps, as before; sliding there too moved an oven's layout, and the plan
            # of benchmark task 8 failed earlier)
            slid = in_pocket[0] and abs(into_span(local, shape, door)) > 1e-9
            if in_pocket[0] and not slid:
                return False
            if side_grasp:
                a = pose[:3, :3] @ a_item
                if float(np.dot(a[:2], -front)) < min(0.8, math.cos(turn) - 0.05) * \
                        float(np.linalg.norm(a[:2])):
                    return False
            # The hand (open fingers included) must fit where it lets go from: a spot
            # near a basin's wall or a shelf's side can hold the item but not the hand.
            world = pose @ grasp.item_T_grasp
            if not hand_clear(geo, robot, world):
                return False
            # ... and on the way in, from the staging pose down to just above the spot,
            # with the item in hand: a glass held pitched, deep in a basin, has the hand in
            # the basin's front wall there; an item already in a microwave is in the way
            # of a hand that comes in beside its lane.
            level = level_moves(shape, world, reach)
            over = over_top(pose, shape, world)
            for height in (raise_by, *LIFT_OVER) if reach == "inside" else (raise_by,):
                poses = place_poses(geo, furniture, world, reach, height, level, over)
                if slid:
                    back = let_go_back(robot, shape, pose, world, level)
                    if back is None:
                        return False
                    # in through the opening and sideways with the item, out with the
                    # open hand alone (the item is not in the scene yet: the exact checks
                    # of the motion see it)
                    for margin in SLIDE_MARGINS:
                        shift = into_span(local, shape, door, margin)
                        moves = slide_poses(geo, furniture, poses, shift, back, level)
                        if sweep_clear(geo, robot, moves[:4], shape, grasp) \
                                and sweep_clear(geo, robot, moves[5:]):
                            slides[pose.tobytes()] = (shift, back)
                            break
                    else:
                        continue
                elif not sweep_clear(geo, robot, poses[:3], shape, grasp):
                    continue
                raises[pose.tobytes()] = height
                break
            else:
                return False
            moved, turned = geo.settle_drift(item, pose)
            return moved <= STABLE_DRIFT[0] and turned <= STABLE_DRIFT[1]

        spots = []
        # (in a one-level cavity the searches rank the back-most spots first but for the
        # second within the opening, which keeps the front-most behind ``PUT_BACK``, tried
        # last, from every stance: from a stance kept back by a raised microwave's counter
        # the back may be out of reach, and a pound cake found no arm posture at any back
        # spot)
        fronted: list[np.ndarray] = []
        for k_search, (search, behind_opening[0]) in enumerate(searches):
            in_pocket[0] = k_search < pocket_searches
            if on_edge:
                # (the front-most first: a plate goes on edge where flat it found no way
                # in, behind the flat ones at the front, and the nearer the arm's reach the
                # better; then the back-most, where a level is empty behind the opening)
                spot = find_edge_spot(geo, furniture, shape, self.rng, search,
                                      tries=tries * OPENING_SAMPLES, accept=accept,
                                      back_first=k_search == 1, grasp=grasp)
                if spot is not None:
                    spots.append(spot)
                if len(spots) >= 3:
                    break
                continue
            # (within the opening, a hand's lane leaves a narrow band: more samples there)
            spot = find_spot(geo, furniture, relation, shape, self.rng,
                             tries=tries * OPENING_SAMPLES
                             if (behind_opening[0] or in_pocket[0]) and one_level else tries,
                             straight_first=one_level, hug=in_pocket[0],
                             from_back=k_search != pocket_searches + 1,
                             accept=accept, yaws=yaws,
                             regions=search, keep_front=PUT_BACK if reach == "inside" else 0.0,
                             within_reach=within_reach, round_dish=True,
                             pack=reach == "on" and relation == "inside")
            if spot is not None and in_pocket[0]:
                spot = self._snug(furniture, spot, shape, accept)
            if spot is not None:
                spots.append(spot)
                if one_level and k_search == pocket_searches + 1:
                    fronted.append(spot)
            if len(spots) >= (2 if light else 3):
                break
        # In a one-level cavity, a spot nearer the front than ``PUT_BACK`` comes after those
        # behind it, whichever search found it: an item set down at the front of a small
        # cavity leaves the next one no way past it.
        ahead = [s for s in spots if one_level and in_front_of(holder_T_world @ s, shape, spans)]
        behind = [s for s in spots if not any(s is a for a in ahead)]
        spots = behind + ahead
        if not spots:
            where = "on" if relation == "on" else "inside"
            raise PrimitiveFailure("no_space", f"no free, stable spot for {item} {where} "
                                               f"{furniture}")
        if probe:
            return Motion()
        target_z = float(spots[0][2, 3])
        relation = reach  # from here on: how the hand reaches it
        backed: list[tuple[float, float, float]] = []  # (tried last, after where it stands)
        stances = reach_stances(geo, robot, furniture, spots[0][:3, 3], side,
                                reaches_for(robot, target_z, relation),
                                count=2 if light else self.approach_tries,
                                backed=backed if one_level else None)

        chosen = [spots]  # the spots the attempts below try

        def attempt(motion: Motion) -> None:
            last = "no placement was reachable"
            holding = ArmChecker(geo, robot, side)

            at = [3]  # the index of the pose where the item is let go

            def valid(k: int, q: np.ndarray) -> bool:
                return holding.valid(q) if k < at[0] else True  # down to just above the spot

            deeper, kind = None, "place"  # a failure past IK says more than one at IK
            seen: list[str] = []
            for spot in chosen[0]:
                world = spot @ grasp.item_T_grasp
                level = level_moves(shape, world, relation)
                poses = place_poses(geo, furniture, world, relation,
                                    raises.get(spot.tobytes(), raise_by), level,
                                    over_top(spot, shape, world))
                slide = slides.get(spot.tobytes())
                if slide is not None:
                    poses = slide_poses(geo, furniture, poses, *slide, level)
                at[0] = 4 if slide is not None else 3
                qs = ik_chain(robot, side, poses, self.rng, restarts=6 if light else 14,
                              valid=valid)
                if qs is None:
                    last = f"no inverse kinematics to put {item} down there"
                    seen.append(last)
                    continue
                try:
                    self._place_with(motion, item, side, spot, qs, at=at[0])
                    return
                except PrimitiveFailure as err:
                    deeper = deeper or err.reason
                    seen.extend(err.details)
                    kind = "motion" if err.kind == "motion" else kind
            raise PrimitiveFailure(kind, deeper or last, seen)

        aboves = _aboves(relation)[:2] if light else _aboves(relation)
        # The spots behind ``PUT_BACK`` from every stance first, then those in front: the
        # first stance that reaches a spot at the front would otherwise put the item there
        # and leave the next one no way past it.
        groups = [behind, ahead] if behind and ahead else [spots]
        # A spot behind a jamb (the item slid there out of the next one's way) from every
        # stance before the others: the first stance that reaches one in the middle of the
        # opening would otherwise put the item there.
        slid = [s for s in spots if s.tobytes() in slides]
        if slid and len(slid) < len(spots):
            groups = [slid] + [[s for s in g if s.tobytes() not in slides] for g in groups]
        if fronted and len(fronted) < len(spots):
            groups = [[s for s in g if s is not fronted[0]] for g in groups] + [fronted]
        groups = [g for g in groups if g]
        failures: list[PrimitiveFailure] = []
        for chosen[0] in groups:
            try:
                return self.at_furniture(furniture, target_z, attempt, aboves,
                                         stances=stances, side=side, later=backed)
            except PrimitiveFailure as err:
                failures.append(err)
        last = failures[-1]
        if len(failures) == 1:
            raise last
        raise PrimitiveFailure(last.kind, last.reason,
                               [d for err in failures for d in err.details]) from None

    def _snug(self, furniture: str, spot: np.ndarray, shape: ItemShape,
              accept: Callable[[np.ndarray], bool]) -> np.ndarray:
        """``spot`` (behind a door's jamb) moved further toward the side wall it is nearer,
        ``SNUG_STEP`` at a time, while the item fits there and ``accept`` passes: the
        sampled spots seldom fall within a centimetre of where the hand stops it, and each
        centimetre it leaves is taken from the next item's way in."""
        frame = self.geo.frame(furniture)
        local = tf.invert(frame) @ spot
        toward = -1.0 if local[1, 3] < 0 else 1.0
        region = _level_under(local, shape, list(self.geo.models[furniture].regions))
        hy = half_footprint(shape, math.atan2(local[1, 0], local[0, 0]))[1]
        best = spot
        for k in range(1, int(SNUG_MOST / SNUG_STEP) + 1):
            moved = local.copy()
            moved[1, 3] += toward * SNUG_STEP * k
            if region is None or abs(moved[1, 3] - region.center[1]) > region.half[1] - hy:
                break  # (the level's usable width, as the symbolic slot has it)
            pose = frame @ moved
            if self.geo.collides(shape_objects(shape, pose)) or not accept(pose):
                break
            best = pose
        return best

    @staticmethod
    def _place_yaws(a_item: np.ndarray, side_grasp: bool, turn: float = 0.0) -> list[float]:
        # (a pitched approach has the heading of its horizontal part)
        if not side_grasp:
            return []
        # Headings in the furniture frame that make the approach point into the piece (the
        # frame's -x): heading + angle of the approach in the item frame = pi.
        base = math.pi - math.atan2(a_item[1], a_item[0])
        if turn:
            return [base + turn]
        return [base, base + 0.25, base - 0.25]

    def _place_with(self, motion: Motion, item: str, side: str, spot: np.ndarray, qs,
                    at: int = 3) -> None:
        """Plan to a staging pose outside, go straight in above the spot (through the
        door's opening and sideways, where ``slide_poses`` made ``qs``), set the item down,
        open, come straight out (back off and sideways first), plan to the tuck. ``at``:
        the index in ``qs`` of the configuration that lets go."""
        geo, robot, planner = self.geo, self.robot, self.planner
        stage, ins, above, at_q, outs = qs[0], qs[1:at - 1], qs[at - 1], qs[at], qs[at + 1:]
        back, out = outs[0], outs[-1]
        mark = len(motion.segments)
        arm = robot.arms[side]
        start_q = arm.q.copy()
        held = arm.held
        try:
            holding = ArmChecker(geo, robot, side)
            motion.add_path("arm", planner.plan_arm(geo, robot, side, stage, self.rng,
                                                    checker=holding), side)
            for a, b in zip([stage, *ins], [*ins, above], strict=True):
                motion.add_path("arm", straight(planner, holding, a, b, "moving in"), side)
            robot.set_arm(side, above)
            # The last centimetres down end with the item on its support: let it touch.
            touching = ArmChecker(geo, robot, side, ignore=frozenset({spot_owner(geo, spot)}))
            motion.add_path("arm", straight(planner, touching, above, at_q, "setting down"),
                            side)
            robot.set_arm(side, at_q)
            motion.segments.append(Segment("release", side=side, item=item, pose=spot))
            robot.detach(side)
            geo.drop_item(item, spot)
            try:
                # The item set down must not touch the other arm or its load either (the
                # robot would stand hemmed in by it: no move of that arm starts free).
                other = "left" if side == "right" else "right"
                stay = ArmChecker(geo, robot, other)
                if not stay.valid(robot.arms[other].q):
                    raise PrimitiveFailure("blocked", f"with {item} set down there the {other} "
                                                      f"arm touches "
                                                      f"{stay.explain(robot.arms[other].q)}")
                away = ArmChecker(geo, robot, side, ignore=frozenset({item}))
                motion.add_path("arm", straight(planner, away, at_q, back, "letting go"), side)
                robot.set_arm(side, back)
                free = ArmChecker(geo, robot, side)
                for a, b in zip(outs, outs[1:], strict=False):
                    motion.add_path("arm", straight(planner, free, a, b, "pulling out"), side)
                robot.set_arm(side, out)
                motion.segments.append(Segment("settle", item=item))
                rest = rest_config(geo, robot, side)
                motion.add_path("arm", planner.plan_arm(geo, robot, side, rest, self.rng,
                                                        checker=free), side)
                robot.set_arm(side, rest)
            finally:
                geo.lift_item(item)
                robot.attach(side, held.item, held.shape, held.grasp)
        except PrimitiveFailure:
            del motion.segments[mark:]
            robot.set_arm(side, start_q)
            raise

    # -------------------------------------------------------------------- doors
    def set_door(self, furniture: str, open_: bool) -> Motion:
        """Open or close ``furniture``'s door; with both hands full, one held item is set
        down for a moment and taken again (``with_free_hand``)."""
        if furniture not in self.geo.doors:
            raise PrimitiveFailure("state", f"{furniture} has no door")
        point = self.geo.handle_pose(furniture, 0)[:3, 3]
        return self.with_free_hand(furniture, point, lambda: self._set_door(furniture, open_))

    def _set_door(self, furniture: str, open_: bool) -> Motion:
        geo = self.geo
        model = geo.models[furniture]
        target = model.leaves[0].open_angle if open_ else 0.0
        self._free_side()  # fails early, in words, when both hands are full
        handle_z = float(geo.handle_pose(furniture, 0)[2, 3])

        def attempt(motion: Motion) -> None:
            narrowed = self._make_room(motion, furniture) if open_ else {}
            try:
                for k in range(len(model.leaves)):
                    self._reach_leaf_either(motion, furniture, k, open_)
                try:
                    end = self._swing(motion, furniture, target)
                except PrimitiveFailure as err:
                    if err.kind != "robot_in_way":
                        raise
                    self._step_aside(motion, furniture)
                    end = self._swing(motion, furniture, target)
                if open_:
                    self._swing_wider(motion, furniture, end)
            except PrimitiveFailure:
                for fid, angles in narrowed.items():
                    geo.set_door(fid, angles)
                raise

        # A handle sticks out of the front: stand back so the arm is not folded against it.
        try:
            return self.at_furniture(furniture, handle_z, attempt, (0.1, -0.05, 0.25),
                                     gaps=(0.2, 0.6))
        except PrimitiveFailure as err:
            # In front there may be no room to back out of the leaves' way (a table behind
            # the robot): stand beside the sweep instead, reaching across to the handles.
            stances = door_stances(geo, self.robot, furniture, count=self.approach_tries)
            if not stances:
                raise
            try:
                return self.at_furniture(furniture, handle_z, attempt, (0.1, -0.05, 0.25),
                                         stances=stances, with_here=False)
            except PrimitiveFailure:
                raise err from None

    def _step_aside(self, motion: Motion, furniture: str) -> None:
        """Back the base out of the leaves' sweep (their width in front of the piece):
        straight back if that is free, else to a sampled pose out of the sweep."""
        geo, robot = self.geo, self.robot
        sweep = max(float(np.hypot(*leaf.parts[0].dims[:2])) for leaf in
                    geo.models[furniture].leaves)
        frame = geo.frame(furniture)
        piece = geo.piece(furniture)
        forward, _ = travel_extent(robot)
        local = tf.invert(frame) @ np.array([robot.base[0], robot.base[1], 0.0, 1.0])
        gap = local[0] - piece.size[0] / 2 - forward
        need = sweep + 0.08 - gap
        if need > 0:
            x, y, yaw = robot.base
            back = (x - need * math.cos(yaw), y - need * math.sin(yaw), yaw)
            line = self.planner.base_segment(robot.base, back)
            if BaseChecker(geo, robot).valid_batch(line):
                motion.segments.append(Segment("base", np.vstack([robot.base, line])))
                robot.set_base(*back)
                return
        poses = approach_poses(geo, robot, furniture, self.rng, count=3,
                               gaps=(sweep + 0.08, sweep + 0.5))
        last = "no pose out of the door's way is free"
        for pose in poses:
            try:
                self._go(motion, pose)
                return
            except PrimitiveFailure as err:
                last = err.reason
        raise PrimitiveFailure("blocked", f"the robot cannot get out of the way of the door "
                                          f"of {furniture}: {last}")

    def _sides_toward(self, point: np.ndarray, free_only: bool = True) -> list[str]:
        """The free arms (``free_only``; else both), the one on the point's side of the
        robot first."""
        local = tf.invert(self.robot.base_pose()) @ np.array([*point[:3], 1.0])
        order = ["left", "right"] if local[1] > 0 else ["right", "left"]
        if not free_only:
            return order
        free = [s for s in order if self.robot.arms[s].held is None]
        if not free:
            raise PrimitiveFailure("hands", "both hands are full: put something down first")
        return free

    def _free_side(self) -> str:
        for side in ("right", "left"):
            if self.robot.arms[side].held is None:
                return side
        raise PrimitiveFailure("hands", "both hands are full: put something down first")

    def _reach_leaf(self, motion: Motion, furniture: str, k: int, side: str, open_: bool
                    ) -> None:
        """Take the handle (to open) or touch the free edge (to close), then let go."""
        geo, robot, planner = self.geo, self.robot, self.planner
        leaf = geo.models[furniture].leaves[k]
        handle = geo.handle_pose(furniture, k)
        if open_:
            # Fingers across the vertical bar, approaching the door face.
            approach = -handle[:3, 0]
            target = grasp_frame(handle[:3, 3], approach, handle[:3, 1])
        else:
            # Open leaf: push its inner face near the free edge, from the front.
            hinge = geo.leaf_pose(furniture, k)
            # The inner face (x = -DOOR in the hinge frame) behind the handle, approached
            # along the hinge frame's +x: the push that swings the leaf shut.
            point = (hinge @ np.array([-DOOR - 0.012, leaf.handle[1], leaf.handle[2], 1.0]))[:3]
            target = grasp_frame(point, hinge[:3, 0], np.array([0.0, 0.0, 1.0]))
        poses = [shifted(target, -PRE_GRASP), target]
        free = ArmChecker(geo, robot, side)
        at_leaf = ArmChecker(geo, robot, side, ignore=frozenset({leaf_owner(furniture, k)}))
        # A branch whose elbow is in the other arm (or what it carries) is no use: try the
        # next one (the first IK solution is often that, with the other hand full).
        qs = ik_chain(robot, side, poses, self.rng,
                      valid=lambda i, q: (free if i == 0 else at_leaf).valid(q))
        if qs is None:
            raise PrimitiveFailure("unreachable", f"the {side} arm cannot reach the door of "
                                                  f"{furniture}")
        motion.add_path("arm", planner.plan_arm(geo, robot, side, qs[0], self.rng,
                                                checker=free), side)
        robot.set_arm(side, qs[0])
        touching = ArmChecker(geo, robot, side, ignore=frozenset({leaf_owner(furniture, k)}))
        motion.add_path("arm", straight(planner, touching, qs[0], qs[1], "reaching the door"),
                        side)
        motion.add_path("arm", straight(planner, touching, qs[1], qs[0], "letting go"), side)
        robot.set_arm(side, qs[0])
        free = ArmChecker(geo, robot, side)
        rest = rest_config(geo, robot, side)
        motion.add_path("arm", planner.plan_arm(geo, robot, side, rest, self.rng,
                                                checker=free), side)
        robot.set_arm(side, rest)

    def _reach_leaf_either(self, motion: Motion, furniture: str, k: int, open_: bool
                           ) -> None:
        """``_reach_leaf`` with the free arm on the handle's side, else the other one."""
        last: PrimitiveFailure | None = None
        for arm in self._sides_toward(self.geo.handle_pose(furniture, k)[:3, 3]):
            try:
                self._reach_leaf(motion, furniture, k, arm, open_)
                return
            except PrimitiveFailure as err:
                last = err
        raise last

    def _swing_managers(self, furniture: str) -> tuple[object, object]:
        """FCL managers of the robot as it stands and of the scene less ``furniture``."""
        geo, robot = self.geo, self.robot
        robot_objects = list(robot.body_objects.values())
        for arm in robot.arms.values():
            arm.place_objects(arm.q)
            robot_objects += arm.all_objects()
        others = geo.obstacle_owners(frozenset({furniture}))
        return col.new_manager(robot_objects), col.new_manager(
            [obj for owner in others for obj in geo.objects.objects(owner)])

    def _swing(self, motion: Motion, furniture: str, target: float | list[float],
               start: list[float] | None = None) -> list[float]:
        """Swing the leaves from ``start`` (per leaf; by default where they stand) to
        ``target`` (one angle for all, or one per leaf): every intermediate angle must be
        free of the robot and of the scene around the piece. Returns the leaves' angles."""
        geo = self.geo
        leaves = geo.models[furniture].leaves
        begin = list(geo.doors[furniture].angles) if start is None else list(start)
        end = per_leaf(target, len(leaves))
        n = max(1, math.ceil(max(abs(e - b) for b, e in zip(begin, end, strict=True))
                             / SWING_STEP))
        robot_manager, scene_manager = self._swing_managers(furniture)
        steps = [[b + (e - b) * (i / n) for b, e in zip(begin, end, strict=True)]
                 for i in range(1, n + 1)]
        for angles in steps:
            for k, leaf in enumerate(leaves):
                for obj in leaf_objects(geo, furniture, k, leaf, angles[k]):
                    if col.any_collision(robot_manager, obj):
                        raise PrimitiveFailure("robot_in_way", f"the door of {furniture} would "
                                                               "hit the robot")
                    if col.any_collision(scene_manager, obj):
                        hit = geo.colliding_owners([obj], frozenset({furniture}))
                        what = ", ".join(sorted(hit)) or "something"
                        raise PrimitiveFailure("blocked", f"the door of {furniture} would hit "
                                                          f"{what}")
        for angles in steps:
            motion.segments.append(Segment("door", furniture=furniture, value=tuple(angles)))
        return end

    def _swing_wider(self, motion: Motion, furniture: str, start: list[float]) -> None:
        """Past the square opening, each leaf swings on as far as its hinge lets it
        (``Leaf.widest_angle``) until it would meet the robot or something beside the piece:
        a leaf folded back beside a cabinet leaves the space in front of the opening to a
        robot that opened it from beside the swing (a table behind leaves no room in front
        while a leaf stands square), as a person pushes a door wide."""
        geo = self.geo
        leaves = geo.models[furniture].leaves
        robot_manager, scene_manager = self._swing_managers(furniture)
        wide = list(start)
        for k, leaf in enumerate(leaves):
            while wide[k] + SWING_STEP <= leaf.widest_angle + 1e-9:
                objs = leaf_objects(geo, furniture, k, leaf, wide[k] + SWING_STEP)
                if any(col.any_collision(robot_manager, o) or col.any_collision(scene_manager, o)
                       for o in objs):
                    break
                wide[k] += SWING_STEP
        if wide != list(start):
            self._swing(motion, furniture, wide, start)

    def _make_room(self, motion: Motion, furniture: str) -> dict[str, list[float]]:
        """Push back to square (``Leaf.open_angle``) each leaf of a neighbour that
        ``_swing_wider`` folded into the sweep of ``furniture``'s leaves, so that they can
        open: the neighbour stays open. The scene is left as the pushes leave it (planning
        goes on from there); returns the neighbours' angles before, to restore on failure."""
        geo = self.geo
        leaves = geo.models[furniture].leaves
        sweep = col.new_manager([obj for k, leaf in enumerate(leaves)
                                 for angle in np.arange(0.0, leaf.open_angle + 1e-9, SWING_STEP)
                                 for obj in leaf_objects(geo, furniture, k, leaf, float(angle))])
        before: dict[str, list[float]] = {}
        try:
            for other, state in geo.doors.items():
                if other == furniture:
                    continue
                others = geo.models[other].leaves
                back = list(state.angles)
                for j, leaf in enumerate(others):
                    if state.angles[j] > leaf.open_angle + 1e-6 and any(
                            col.any_collision(sweep, o)
                            for o in geo.objects.objects(leaf_owner(other, j))):
                        back[j] = leaf.open_angle
                if back == state.angles:
                    continue
                for j in range(len(others)):
                    if back[j] != state.angles[j]:
                        self._reach_leaf_either(motion, other, j, False)
                self._swing(motion, other, back)
                before[other] = list(state.angles)
                geo.set_door(other, back)
        except PrimitiveFailure:
            for other, angles in before.items():
                geo.set_door(other, angles)
            raise
        return before

    # ------------------------------------------------------------------ switches
    def switch(self, furniture: str, on: bool) -> Motion:
        """Press ``furniture``'s button; with both hands full, as ``set_door``."""
        button = self.geo.models[furniture].button
        if button is None:
            raise PrimitiveFailure("state", f"{furniture} has no switch")
        point = (self.geo.frame(furniture) @ np.array([*button, 1.0]))[:3]
        return self.with_free_hand(furniture, point, lambda: self._switch(furniture, on))

    def _switch(self, furniture: str, on: bool) -> Motion:
        geo, robot, planner = self.geo, self.robot, self.planner
        button = geo.models[furniture].button
        point = (geo.frame(furniture) @ np.array([*button, 1.0]))[:3]
        front = np.array([*geo.front(furniture), 0.0])
        side = self._sides_toward(point)[0]

        def attempt(motion: Motion) -> None:
            # Closed fingertips touch the button's face and push it 5 mm.
            press = grasp_frame(point + front * 0.012 - front * 0.005, -front,
                                np.array([0.0, 0.0, 1.0]))
            poses = [shifted(press, -PRE_GRASP), press]
            free = ArmChecker(geo, robot, side)
            at_button = ArmChecker(geo, robot, side, ignore=frozenset({furniture}))
            qs = ik_chain(robot, side, poses, self.rng,
                          valid=lambda i, q: (free if i == 0 else at_button).valid(q))
            if qs is None:
                raise PrimitiveFailure("unreachable", f"cannot reach the switch of {furniture}")
            free = ArmChecker(geo, robot, side)
            motion.add_path("arm", planner.plan_arm(geo, robot, side, qs[0], self.rng,
                                                    checker=free), side)
            robot.set_arm(side, qs[0])
            touching = ArmChecker(geo, robot, side, ignore=frozenset({furniture}))
            motion.add_path("arm", straight(planner, touching, qs[0], qs[1], "pressing"), side)
            motion.segments.append(Segment("switch", furniture=furniture, value=on))
            motion.add_path("arm", straight(planner, touching, qs[1], qs[0], "letting go"),
                            side)
            robot.set_arm(side, qs[0])
            rest = rest_config(geo, robot, side)
            motion.add_path("arm", planner.plan_arm(geo, robot, side, rest, self.rng,
                                                    checker=ArmChecker(geo, robot, side)), side)
            robot.set_arm(side, rest)

        return self.at_furniture(furniture, float(point[2]), attempt, (0.1, -0.05, 0.25),
                                 gaps=(0.2, 0.6))


    # --------------------------------------------------------- a hand for a moment
    def with_free_hand(self, furniture: str, point: np.ndarray,
                       plan: Callable[[], Motion]) -> Motion:
        """``plan()`` (a one-handed motion at ``furniture``, toward ``point``) with a hand
        free. The domain lets a robot with both hands full open a door or press a switch, as
        a person does by setting one thing down for a moment: so, within the one action, the
        item in the hand nearer ``point`` (else the other) goes onto a free, stable spot on a
        surface nearby (the piece's own top first), the hand does the job, and takes the
        item again; at the end both hands hold what they held. Nothing is left behind, so
        the symbolic state (both items held) agrees with the geometry."""
        robot = self.robot
        if any(arm.held is None for arm in robot.arms.values()):
            return plan()
        start = Pose.of(robot)
        reasons: list[str] = []
        places = set_down_places(self.geo, robot, furniture, most=2)
        for holder, regions in places:
            for side in self._sides_toward(point, free_only=False):
                start.restore(robot)
                try:
                    return self._around_set_down(furniture, side, holder, regions, plan)
                except PrimitiveFailure as err:
                    reasons.append(err.reason)
        start.restore(robot)
        where = "no surface is near" if not places else _summarize(reasons)
        raise PrimitiveFailure("hands", f"both hands are full and neither item can be set "
                                        f"down for a moment near {furniture}: {where}")

    def _around_set_down(self, furniture: str, side: str, holder: str,
                         regions: tuple[Region, ...], plan: Callable[[], Motion]) -> Motion:
        """Set the item in hand ``side`` down on ``regions`` of ``holder``, ``plan()``, take
        the item again with the same hand, and come back to ``furniture`` if the grab left
        the robot elsewhere. Planned in the scene as it will be (the item down, the door
        swung), which is restored afterwards: nothing moves before ``Motion.apply``."""
        geo, robot = self.geo, self.robot
        held = robot.arms[side].held
        item = held.item
        held_pose = geo.item_poses[item].copy()
        put = self._place(item, holder, "on", side, regions=regions, light=True)
        # Taken again at once: no physics settle, the item stays where the hand let it go.
        segments = [seg for seg in put.segments if seg.kind != "settle"]
        spot = next(seg.pose for seg in segments if seg.kind == "release")
        doors = {fid: list(leaves.angles) for fid, leaves in geo.doors.items()}
        robot.detach(side)
        geo.drop_item(item, spot)
        try:
            job = plan()
            for seg in job.segments:
                if seg.kind == "door":
                    geo.set_door(seg.furniture, seg.value)
            back = self.grab(item, holder, side)
            motion = Motion(segments + job.segments + back.segments,
                            put.planning_time + job.planning_time + back.planning_time,
                            put.checks + job.checks + back.checks)
            if not stands_at(geo, robot, furniture, beside=0.4):
                # Back to the piece holding the item again, by the grasp the grab took (a
                # grab's plan leaves the hand empty): planned without it, the travel
                # posture could fold the arm into the item, and the drive ignore it.
                grasp = _grasp_taken(back, item)
                geo.lift_item(item)
                robot.attach(side, item, held.shape, grasp)
                self._return_to(motion, furniture)
            return motion
        finally:
            for fid, angles in doors.items():  # (a neighbour's leaf pushed back too)
                if geo.doors[fid].angles != angles:
                    geo.set_door(fid, angles)
            geo.lift_item(item)
            geo.set_item_pose(item, held_pose)
            robot.attach(side, item, held.shape, held.grasp)

    def _return_to(self, motion: Motion, furniture: str) -> None:
        """Travel posture, then drive to a pose in front of ``furniture``."""
        self._travel_posture(motion)
        last = "there is no room to stand in front of it"
        for goal in approach_poses(self.geo, self.robot, furniture, self.rng, count=4):
            try:
                self._go(motion, goal)
                return
            except PrimitiveFailure as err:
                last = err.reason
        raise PrimitiveFailure("unreachable", f"cannot drive back to {furniture}: {last}")


SET_DOWN_RADIUS = 1.3  # metres from the robot to a piece's footprint: near enough to use
SET_DOWN_HEIGHTS = (0.3, 1.25)  # world heights of a top a hand reaches down onto
SET_DOWN_MARGIN = 0.05  # metres kept from the edges of a bare top


def _shelf_footprint(geo: GeometricScene, item: str, furniture: str
                     ) -> tuple[np.ndarray, float, float, float]:
    """An item's pose in ``furniture``'s frame, its bottom and its half extents in x, y."""
    local = tf.invert(geo.frame(furniture)) @ geo.item_poses[item]
    yaw = math.atan2(local[1, 0], local[0, 0])
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    sx, sy = geo.shapes[item].size[:2]
    return (local, float(local[2, 3]) - geo.shapes[item].half_height,
            (c * sx + s * sy) / 2, (s * sx + c * sy) / 2)


WAY_HALF = 0.125  # metres either side of an item's centre line a hand reaching it needs


def in_the_way(geo: GeometricScene, item: str, furniture: str) -> list[str]:
    """Items on ``item``'s level inside ``furniture`` that stand in front of it or beside
    it within a hand's width, taller than what an item is lifted over: those a hand would
    have to get past; nearest first. Empty for a surface or an open-topped basin."""
    if geo.support_of(item) != (furniture, "inside") or \
            reach_relation(geo, furniture, "inside") != "inside":
        return []
    local, bottom, hx, hy = _shelf_footprint(geo, item, furniture)
    x, y = float(local[0, 3]), float(local[1, 3])
    found = []
    for other in geo.in_world:
        if other == item or geo.support_of(other) != (furniture, "inside"):
            continue
        o_local, o_bottom, ohx, ohy = _shelf_footprint(geo, other, furniture)
        ox, oy = float(o_local[0, 3]), float(o_local[1, 3])
        if abs(o_bottom - bottom) > 0.05 or geo.shapes[other].size[2] <= PASS_OVER:
            continue
        if ox + ohx > x - hx and abs(oy - y) < ohy + max(hy, WAY_HALF):
            found.append((abs(oy - y) + max(x - ox, 0.0), other))
    return [other for _d, other in sorted(found)]


def _keep_clear_of(geo: GeometricScene, item: str, furniture: str, mover: str
                   ) -> Callable[[np.ndarray], bool]:
    """A test of spots (poses of ``mover``, world) inside ``furniture`` that would again be
    in ``item``'s way: on its level, in front of or beside it within a hand's width."""
    inv = tf.invert(geo.frame(furniture))
    local, bottom, hx, hy = _shelf_footprint(geo, item, furniture)
    x, y = float(local[0, 3]), float(local[1, 3])
    half = geo.shapes[mover].half_height
    reach = max(hy, WAY_HALF) + max(geo.shapes[mover].size[:2]) / 2

    def blocks(pose: np.ndarray) -> bool:
        p = inv @ pose
        return abs(float(p[2, 3]) - half - bottom) < 0.05 and float(p[0, 3]) > x - hx - 0.1 \
            and abs(float(p[1, 3]) - y) < reach

    return blocks


OBLONG = 0.03  # metres one side of a footprint is longer than the other: turning it matters


def turned_grasps(geo: GeometricScene, shape: ItemShape, grasp: Grasp, holder: str,
                  relation: str) -> list[tuple[float, list[Grasp]]]:
    """The side grasps of an oblong item whose horizontal approach is a quarter turn (60 to
    120 degrees) off ``grasp``'s and that suit ``relation`` ``holder``, grouped by that angle
    (radians, the item frame): a regrasp by one of them turns the item in the hand's view."""
    if abs(shape.size[0] - shape.size[1]) < OBLONG:
        return []
    a = grasp.approach
    here = math.atan2(a[1], a[0])
    groups: dict[int, tuple[float, list[Grasp]]] = {}
    for g in shape.grasps:
        b = g.approach
        if abs(b[2]) >= 0.85 or not suits(geo, float(g.item_T_grasp[2, 2]), holder, relation):
            continue
        delta = (math.atan2(b[1], b[0]) - here + math.pi) % (2 * math.pi) - math.pi
        if math.radians(60) <= abs(delta) <= math.radians(120):
            key = round(math.degrees(delta) / 15)
            groups.setdefault(key, (delta, []))[1].append(g)
    return [groups[k] for k in sorted(groups, key=abs)]


def set_down_places(geo: GeometricScene, robot: MobileManipulator, furniture: str,
                    most: int = 3) -> list[tuple[str, tuple[Region, ...]]]:
    """Where a full-handed robot at ``furniture`` may set an item down for a moment: the
    piece's own top, then the surfaces and tops of pieces near the robot, nearest first;
    each with the regions to use. A container has no ``on`` region (nothing is meant to
    stay on it), so its bare top serves, inside the carcass (not over the door)."""
    found = []
    xy = np.asarray(robot.base[:2], dtype=float)
    lo, hi = SET_DOWN_HEIGHTS
    for fid, model in geo.models.items():
        frame = geo.frame(fid)
        piece = geo.piece(fid)
        # How far the robot is from the piece's footprint (a long counter is near by its end).
        local = (tf.invert(frame) @ np.array([xy[0], xy[1], 0.0, 1.0]))[:2]
        outside = np.maximum(np.abs(local) - np.asarray(piece.size[:2]) / 2, 0.0)
        dist = float(np.linalg.norm(outside))
        if fid != furniture and dist > SET_DOWN_RADIUS:
            continue
        regions = tuple(r for r in model.regions_for("on")
                        if lo <= frame[2, 3] + r.center[2] <= hi)
        h = piece.size[2] - 2 * INSET
        if not model.regions_for("on") and model.regions and lo <= frame[2, 3] + h / 2 <= hi:
            door = DOOR + 0.004 if model.leaves else 0.0
            half = (piece.size[0] / 2 - door / 2 - SET_DOWN_MARGIN,
                    piece.size[1] / 2 - SET_DOWN_MARGIN)
            if min(half) > 0.05:
                regions = (Region("on", 0, (-door / 2, 0.0, h / 2), half, 1.0),)
        if regions:
            found.append((fid != furniture, dist, fid, regions))
    found.sort(key=lambda f: f[:3])
    return [(fid, regions) for _own, _d, fid, regions in found[:most]]


AT_FURNITURE = 1.6  # metres from a piece's front face that still count as "at" it


def stands_at(geo: GeometricScene, robot: MobileManipulator, furniture: str,
              beside: float | None = None) -> bool:
    """Whether the robot stands in front of ``furniture`` (within ``AT_FURNITURE`` of its
    front face) and faces it: what the symbolic "agent at" a piece means in the scene.
    ``beside`` (metres) also bounds how far past the piece's sides it may stand."""
    x, y, yaw = (float(v) for v in robot.base)
    piece = geo.piece(furniture)
    local = tf.invert(geo.frame(furniture)) @ np.array([x, y, 0.0, 1.0])
    facing = math.cos(yaw - (tf.yaw_of(geo.frame(furniture)) + math.pi))
    if beside is not None and abs(local[1]) > piece.size[1] / 2 + beside:
        return False
    return 0 < local[0] - piece.size[0] / 2 < AT_FURNITURE and facing > 0.7


def for_next(geo: GeometricScene, grasps: list[tuple[Grasp, np.ndarray]], holder: str,
             relation: str) -> list[tuple[Grasp, np.ndarray]]:
    """``grasps`` reordered (stably) for where the item goes next. The hand does not
    regrasp, so a grasp from above taken off a counter cannot put the item into a shelf
    (the wrist would be in the shelf above): into a shelf, grasps from the front first;
    into an open-topped basin, a level grasp leaves the forearm below the rim, so those
    last."""
    if holder not in geo.models:
        return grasps
    return sorted(grasps, key=lambda gw: not suits(geo, float(gw[1][2, 2]), holder, relation))


def suits(geo: GeometricScene, approach_z: float, holder: str, relation: str) -> bool:
    """Whether a grasp whose approach has world z component ``approach_z`` (the item
    upright) can put an item ``relation`` ``holder``: not from above into a shelf, not level
    into an open-topped basin."""
    if holder not in geo.models:
        return True
    if reach_relation(geo, holder, relation) == "inside":
        return approach_z >= -0.85
    if relation == "inside":
        # (a dish's pitched rim pinch, 20 degrees below horizontal, has its wrist beside
        # the dish at the dish's height: below a basin's rim; 40 degrees down, a glass's
        # side grasp has the wrist above it)
        return approach_z <= -0.5
    return True


def opening(model: FurnitureModel, region: Region) -> Region:
    """The part of an interior level right behind the door's opening (between the open
    leaves' jambs and a control strip, ``leaf_jambs``): spots there come first for a put,
    where a microwave's cavity goes on behind its strip but no hand follows."""
    lo, hi = leaf_jambs(model)
    y_lo = region.center[1] - region.half[1] + lo
    y_hi = region.center[1] + region.half[1] - hi
    return replace(region, center=(region.center[0], (y_lo + y_hi) / 2, region.center[2]),
                   half=(region.half[0], max((y_hi - y_lo) / 2, 0.0)))


def _level_under(local: np.ndarray, shape: ItemShape, spans: list[Region]) -> Region | None:
    """The level of ``spans`` that an item at ``local`` (in the holder's frame) stands on."""
    bottom = float(local[2, 3]) - shape.size[2] / 2
    return next((span for span in spans if abs(bottom - span.center[2]) < 0.05), None)


def within_opening(local: np.ndarray, shape: ItemShape, spans: list[Region]) -> bool:
    """Whether an item at ``local`` (in the holder's frame) stands, footprint and all, within
    the width of the door's opening (``opening``) of the level it stands on."""
    span = _level_under(local, shape, spans)
    if span is None:
        return False
    hy = half_footprint(shape, math.atan2(local[1, 0], local[0, 0]))[1]
    return abs(float(local[1, 3]) - span.center[1]) <= span.half[1] - hy + 1e-9


# Metres an item slid behind a jamb keeps from the jamb where it passes the opening: more
# where the opening leaves room (the exact checks of the motion find a graze the sweeps'
# 4 cm steps miss), less where an item already inside leaves the next one 1 cm in all.
SLIDE_MARGINS = (0.01, 0.005)


def into_span(local: np.ndarray, shape: ItemShape, door: tuple[float, float],
              margin: float = SLIDE_MARGINS[0]) -> float:
    """The lateral shift (holder frame y) that brings an item at ``local`` (in the holder's
    frame), footprint and all, within a door's opening (``door_span``) with ``margin`` to
    spare: 0 where it stands within it (straight in, as it is, the sweeps of the hand and
    the item decide)."""
    hy = half_footprint(shape, math.atan2(local[1, 0], local[0, 0]))[1]
    y = float(local[1, 3])
    if door[0] + hy - 1e-9 <= y <= door[1] - hy + 1e-9:
        return 0.0
    lo, hi = door[0] + hy + margin, door[1] - hy - margin
    if lo > hi + 1e-9:
        return 0.0  # wider than the opening: no shift brings it in (the sweeps say no)
    return float(np.clip(y, lo, hi)) - y


def wide_for(shape: ItemShape, yaw: float, door: tuple[float, float]) -> bool:
    """Whether two items of ``shape`` at heading ``yaw`` (holder frame) do not pass a door's
    opening side by side: the first must then stand behind a jamb (a chicken 0.18 m wide
    and a microwave's 0.335 m)."""
    return 4 * half_footprint(shape, yaw)[1] > door[1] - door[0]


SLIDE_CLEAR = 0.01  # metres the open hand keeps from an item let go before it slides out
SNUG_STEP = 0.005  # metres a spot behind a jamb is moved toward its wall at a time ...
SNUG_MOST = 0.05  # ... at most this far in all


def let_go_back(robot: MobileManipulator, shape: ItemShape, pose: np.ndarray,
                grasp_world: np.ndarray, level: bool) -> float | None:
    """How far the open hand backs off along its approach (horizontally for ``level``)
    from an item let go at ``pose`` until it touches it nowhere, plus ``SLIDE_CLEAR``: a
    hand that then slides sideways, out from behind a jamb, must not drag the item along.
    None if ``PRE_GRASP`` is not enough."""
    item = shape_objects(shape, pose)
    move = backed_level if level else shifted
    for k in range(int(round(PRE_GRASP / 0.01)) + 1):
        hand = open_hand_objects(robot, move(grasp_world, -0.01 * k))
        if not any(col.pair_depth(h, o) is not None for h in hand for o in item):
            return min(0.01 * k + SLIDE_CLEAR, PRE_GRASP)
    return None


def slide_poses(geo: GeometricScene, furniture: str, poses: list[np.ndarray], shift: float,
                back: float, level: bool) -> list[np.ndarray]:
    """A put's gripper poses (``place_poses``: staging, pre-place, above, at, backing off,
    out) for a spot behind a jamb, ``shift`` metres (holder frame y, ``into_span``) from
    where the item passes the door's opening: in through the opening to above the spot's
    depth, sideways to above the spot, down, let go, back off ``back`` (``let_go_back``),
    sideways to the opening, out. A hand only moves a wide item behind a jamb once
    inside: a microwave's cavity is 0.47 m wide behind a 0.335 m opening."""
    lateral = geo.frame(furniture)[:3, 1] * shift  # from the spot to where it passes

    def moved(pose: np.ndarray) -> np.ndarray:
        out = pose.copy()
        out[:3, 3] = pose[:3, 3] + lateral
        return out

    stage, pre, above, at, _back, out = poses
    loose = (backed_level if level else shifted)(at, -back)
    return [moved(stage), moved(pre), moved(above), above, at, loose, moved(loose),
            moved(out)]


def in_front_of(local: np.ndarray, shape: ItemShape, spans: list[Region],
                keep: float = PUT_BACK) -> bool:
    """Whether an item at ``local`` (in the holder's frame) stands with its front less than
    ``keep`` behind the front edge of the level it stands on (``spans``: the levels)."""
    span = _level_under(local, shape, spans)
    if span is None:
        return False
    hx = half_footprint(shape, math.atan2(local[1, 0], local[0, 0]))[0]
    edge = span.center[0] + span.half[0]
    return edge - float(local[0, 3]) - hx < keep - 1e-9


COMFORT_Z = 0.85  # world height of the shelf a hand reaches into most easily


def by_comfort(geo: GeometricScene, furniture: str, regions: tuple[Region, ...]
               ) -> tuple[Region, ...]:
    """Shelves in the order a hand reaches into them best: nearest ``COMFORT_Z`` first. The
    symbolic ``putin`` names no shelf; the lowest level of a fridge (a hand at ankle height,
    the arm stretched down past the robot's front) is where placements fail most."""
    z0 = float(geo.frame(furniture)[2, 3])
    return tuple(sorted(regions, key=lambda r: abs(z0 + r.center[2] - COMFORT_Z)))


def reach_relation(geo: GeometricScene, furniture: str, relation: str) -> str:
    """How a hand reaches a spot ``relation`` the piece: "inside" for a shelf entered from
    the front, "on" (from above) for a surface and for an open-topped inside (a basin)."""
    return "on" if geo.models[furniture].open_top(relation) else relation


def _aboves(relation: str) -> tuple[float, ...]:
    """Shoulder heights over the target to try: level with it to reach into a shelf (the
    elbow rises above the shoulder), higher to reach down onto a surface."""
    return (0.0, -0.12, 0.12, -0.24) if relation == "inside" else (0.25, 0.1, 0.4)


def spot_owner(geo: GeometricScene, pose: np.ndarray) -> str:
    """The furniture a placed item at ``pose`` touches: the piece whose box is nearest the
    item's centre (inside a shelf, that box holds it). By box, not by centre: a microwave
    and the cabinet it stands on share their centre's x and y."""
    best, dist = "", float("inf")
    for fid in geo.models:
        local = tf.invert(geo.frame(fid)) @ np.append(pose[:3, 3], 1.0)
        outside = np.maximum(np.abs(local[:3]) - np.asarray(geo.piece(fid).size) / 2, 0.0)
        d = float(np.linalg.norm(outside))
        if d < dist:
            best, dist = fid, d
    return best


def _summarize(reasons: list[str]) -> str:
    if not reasons:
        return "no approach worked"
    counts: dict[str, int] = {}
    for r in reasons:
        counts[r] = counts.get(r, 0) + 1
    top = sorted(counts.items(), key=lambda kv: -kv[1])[0][0]
    return top
