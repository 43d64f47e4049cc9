"""Motion planning with OMPL: the base in SE(2), an arm in its 7-D joint space.

Each query builds a small OMPL problem (state space, space information, planner) around a
validity checker written in Python over FCL:
- ``BaseChecker``: the robot's convex travel hull (arms tucked, held items included) at
  (x, y, yaw) against the scene's broadphase; ``ExactBaseChecker`` decides the states where
  that box touches something by the robot's own solids (a base query that fails with the box
  is planned again with it);
- ``ArmChecker``: the arm's link hulls and its held item, placed by the numpy chain, against the
  scene, against the rest of the robot (body, other arm, what it holds) and against the arm's
  own non-adjacent links.

Resolution. OMPL checks a motion at states ``longest valid segment`` apart, where that length is
a *fraction of the space's maximum extent*. A fixed fraction would mean 13 cm steps in a large
apartment and 0.2 rad in joint space, enough to pass through a shelf. ``MotionConfig`` asks for
steps in metres and radians instead and ``resolution_fraction`` turns them into the fraction
for this space, so every state on an interpolated path at that step has been checked.

Determinism: OMPL's random seed is set from the caller's ``numpy.random.Generator`` before each
query (OMPL reports that as an error once sampling has started, which is silenced: the seed does
take effect for the planner and simplifier created afterwards), and a query stops on a budget
of checked states (``MotionConfig.max_checks``), not on the clock: the same seed gives the same
path on an idle or a loaded machine. The time limit stays as a safety net only.

Logs: OMPL's output is off unless ``MotionConfig.verbose``. The checker never holds a reference
to OMPL objects, so nothing forms a cycle through C++ and no nanobind leak report appears at
exit; ``OmplQuery`` objects are dropped when a query returns.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache

import fcl
import numpy as np

from symplan.geometry import collision as col
from symplan.geometry import transforms as tf
from symplan.geometry.robot import ARM_JOINTS, BODY_EXTENTS, HAND_LINK, MobileManipulator
from symplan.geometry.robot import GRASP_LINK as GRASP
from symplan.geometry.scene import GeometricScene, owner_base

# States are posed and prefiltered together in chunks that grow along a motion: a colliding
# motion is usually rejected in its first small chunk, a free one pays numpy's fixed cost per
# operation once per large chunk.
CHUNKS = (8, 24, 64)
FEW_PAIRS = 6  # box pairs left by the world-aligned test that go to FCL without the SAT test
LOCAL_MARGIN = 1.5  # metres around start and goal a base query samples in first
REACH = 1.05  # metres from the shoulder that a Panda with its hand can sweep
PLANNERS = ("RRTConnect", "RRT", "RRTstar", "PRM", "KPIECE1", "BKPIECE1", "LBKPIECE1",
            "BITstar", "FMT", "AORRTC")
DEFAULT_PLANNER = "RRTConnect"


def _ompl():
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou
    return ob, og, ou


@dataclass(frozen=True)
class MotionConfig:
    planner: str = DEFAULT_PLANNER
    # A query stops after ``max_checks`` checked states (a budget in work, not seconds, so a
    # seeded query gives the same path however loaded the machine is); ``time_limit`` seconds
    # of this process's CPU time is only the safety net (None for ``max_checks``: the time
    # limit alone decides). CPU rather than wall seconds, so that other jobs on the machine do
    # not make the net catch queries that the budget would finish.
    time_limit: float = 10.0
    max_checks: int | None = 10_000
    base_step: float = 0.02  # metres between checked base states
    base_yaw_step: float = 0.04  # radians between checked base headings
    arm_step: float = 0.02  # radians (joint-space distance) between checked arm states
    simplify: bool = True
    verbose: bool = False  # OMPL's own log
    planner_range: float | None = None  # OMPL "range" (max extension); None: OMPL's default
    # The range for base queries (SE(2) distance, about metres): OMPL's default, a fifth of the
    # apartment, makes extensions that almost always hit something in a furnished room.
    base_range: float | None = 0.5
    # The planner checks motions at ``coarse`` times the step; the path it returns is then
    # re-checked at the step itself (and planned again at the step if that fails).
    coarse: float = 2.5
    # A base query that fails with the travel box is planned again with the robot's own
    # solids (``ExactBaseChecker``).
    exact_base: bool = True


@dataclass
class MotionPath:
    """A solved query: waypoints (n, d) at the checking resolution, start and goal included."""

    waypoints: np.ndarray
    planning_time: float
    checks: int
    planner: str

    def __len__(self) -> int:
        return len(self.waypoints)


@dataclass
class MotionFailure:
    reason: str
    planning_time: float = 0.0
    checks: int = 0


MotionResult = MotionPath | MotionFailure


def resolution_fraction(step: float, extent: float) -> float:
    """The OMPL resolution (a fraction of the space's maximum extent) for a checking step."""
    return min(1.0, max(1e-6, step / extent))


def set_log(verbose: bool) -> None:
    _, _, ou = _ompl()
    ou.setLogLevel(ou.LOG_INFO if verbose else ou.LOG_NONE)


def _seed_ompl(rng: np.random.Generator, verbose: bool) -> None:
    _, _, ou = _ompl()
    ou.setLogLevel(ou.LOG_NONE)  # silence "random number generation already started"
    ou.RNG.setSeed(int(rng.integers(1, 2**31 - 1)))
    set_log(verbose)


# ============================================================================ checkers

@lru_cache(maxsize=4096)
def check_order(n: int) -> tuple[int, ...]:
    """Indices 0..n-1, the last first, then coarse to fine (bisection order): a colliding
    segment is usually rejected after a few checks."""
    if n <= 0:
        return ()
    order, seen = [n - 1], {n - 1}
    step = 1 << max(0, (n - 1).bit_length())
    while step >= 1:
        for k in range(step - 1, n, step):
            if k not in seen:
                seen.add(k)
                order.append(k)
        step //= 2
    return tuple(order)


@lru_cache(maxsize=4096)
def chunks(n: int) -> tuple[np.ndarray, ...]:
    """``check_order(n)`` cut into chunks of the sizes ``CHUNKS`` (the last size repeats)."""
    order, out, start = check_order(n), [], 0
    while start < n:
        size = CHUNKS[min(len(out), len(CHUNKS) - 1)]
        index = np.array(order[start:start + size])
        index.setflags(write=False)  # shared by every call (cached)
        out.append(index)
        start += size
    return tuple(out)


def _posed_boxes(mats: np.ndarray, halves: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres and world-aligned corners (lo, hi) of boxes posed by ``mats`` (..., 4, 4) with
    half extents ``halves`` (broadcast to the leading axes)."""
    centers = mats[..., :3, 3]
    reach = col.aabb_half(mats[..., :3, :3], np.broadcast_to(halves, centers.shape))
    return centers, centers - reach, centers + reach


def _group_by_state(si: np.ndarray, *rest: np.ndarray) -> dict[int, list[tuple]]:
    out: dict[int, list[tuple]] = {}
    for k, *vals in zip(si.tolist(), *(r.tolist() for r in rest), strict=False):
        out.setdefault(k, []).append(tuple(vals))
    return out


_REQUEST = fcl.CollisionRequest()


def _touch(a: fcl.CollisionObject, b: fcl.CollisionObject) -> bool:
    return fcl.collide(a, b, _REQUEST, fcl.CollisionResult()) > 0


class BaseChecker:
    """Is the robot, as it stands (arms, lift, held items), free at base pose (x, y, yaw)?

    The robot is the box around everything it is made of (``travel_box``); the numpy
    prefilter clears most obstacles, FCL decides the rest. A query confined to a region
    checks only the obstacles within the robot's reach of it (``cropped``).
    """

    def __init__(self, geo: GeometricScene, robot: MobileManipulator) -> None:
        extents, center = robot.travel_box()
        self.box = fcl.CollisionObject(fcl.Box(*extents), fcl.Transform())
        self.half = np.asarray(extents, float)[None, :] / 2
        self.offset = np.asarray(center, float)
        # How far from the base origin (x, y) the box reaches, at any heading.
        self.radius = float(np.hypot(*(np.abs(self.offset[:2]) + self.half[0, :2])))
        self.geo = geo
        objects = [o for owner in geo.obstacle_owners() for o in geo.objects.objects(owner)]
        boxes = geo.objects.box_arrays(objects)
        # The box keeps its height: what lies wholly above or below it can never touch it.
        z_lo, z_hi = self.offset[2] - self.half[0, 2], self.offset[2] + self.half[0, 2]
        level = np.nonzero((boxes.lo[:, 2] <= z_hi) & (boxes.hi[:, 2] >= z_lo))[0]
        self.all_objects = [objects[i] for i in level.tolist()]
        self.all_boxes = boxes.subset(level)
        self.obstacle_objects, self.obstacles = self.all_objects, self.all_boxes
        self.checks = 0

    @contextmanager
    def cropped(self, lo, hi):
        """Check only the obstacles that the robot can touch while its base (x, y) stays in
        the rectangle [lo, hi]. Exact for every state an OMPL query with these bounds
        checks: it samples inside them and interpolates straight, which stays inside."""
        index = self.all_boxes.within(np.subtract(lo, self.radius), np.add(hi, self.radius))
        saved = self.obstacle_objects, self.obstacles
        self.obstacle_objects = [self.all_objects[i] for i in index.tolist()]
        self.obstacles = self.all_boxes.subset(index)
        try:
            yield self
        finally:
            self.obstacle_objects, self.obstacles = saved

    def _mats(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, float).reshape(-1, 3)
        n = len(states)
        c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
        mats = np.zeros((n, 1, 4, 4))
        mats[:, 0, 0, 0], mats[:, 0, 0, 1], mats[:, 0, 1, 0], mats[:, 0, 1, 1] = c, -s, s, c
        mats[:, 0, 2, 2] = mats[:, 0, 3, 3] = 1.0
        ox, oy, oz = self.offset
        mats[:, 0, 0, 3] = states[:, 0] + c * ox - s * oy
        mats[:, 0, 1, 3] = states[:, 1] + s * ox + c * oy
        mats[:, 0, 2, 3] = oz
        return mats

    def valid_batch(self, states: np.ndarray) -> bool:
        """All of ``states`` (n, 3) free? In bisection order and growing chunks (see
        ``chunks``). The box only turns about z, so its world-aligned box comes from the
        heading alone; oriented boxes and FCL follow for the obstacles that meets."""
        states = np.asarray(states, float).reshape(-1, 3)
        obs = self.obstacles
        hx, hy, _hz = self.half[0]
        ox, oy, oz = self.offset
        for idx in chunks(len(states)):
            x, y, yaw = states[idx].T
            c, s = np.cos(yaw), np.sin(yaw)
            cx, cy = x + c * ox - s * oy, y + s * ox + c * oy
            ac, as_ = np.abs(c), np.abs(s)
            near = ((np.abs(cx[:, None] - obs.centers[:, 0]) <= (ac * hx + as_ * hy)[:, None]
                     + obs.aabb[:, 0]) &
                    (np.abs(cy[:, None] - obs.centers[:, 1]) <= (as_ * hx + ac * hy)[:, None]
                     + obs.aabb[:, 1]))
            si, oj = np.nonzero(near)
            if len(si) > FEW_PAIRS:
                si, oj = self._separate(si, oj, cx, cy, c, s)
            if len(si) == 0:
                self.checks += len(idx)
                continue
            starts = np.searchsorted(si, np.arange(len(idx) + 1)).tolist()  # si ascends
            hits = oj.tolist()
            for k in range(len(idx)):
                self.checks += 1
                if starts[k] < starts[k + 1]:
                    ck, sk = float(c[k]), float(s[k])
                    self.box.setTransform(fcl.Transform(
                        np.array(((ck, -sk, 0.0), (sk, ck, 0.0), (0.0, 0.0, 1.0))),
                        np.array((cx[k], cy[k], oz))))
                    touched = [j for j in hits[starts[k]:starts[k + 1]]
                               if _touch(self.box, self.obstacle_objects[j])]
                    if touched and not self._box_touch_is_free(
                            float(x[k]), float(y[k]), float(yaw[k]), touched):
                        return False
        return True

    def _box_touch_is_free(self, x: float, y: float, yaw: float, touched: list[int]) -> bool:
        """Is the state whose box touches obstacles ``touched`` free after all? Never, for
        the box itself; ``ExactBaseChecker`` asks the robot's own solids."""
        return False

    def _separate(self, si, oj, cx, cy, c, s) -> tuple[np.ndarray, np.ndarray]:
        """The candidate pairs (state, obstacle) the separating-axis test leaves: in the plane
        for upright obstacles (heights overlap: others were dropped), in 3-D for the rest."""
        obs = self.obstacles
        ca = np.stack([cx[si], cy[si], np.full(len(si), self.offset[2])], axis=1)
        half = np.broadcast_to(self.half, ca.shape)
        rb = obs.rotations[oj]
        keep = col.rect_overlap(ca, c[si], s[si], half, obs.centers[oj], rb, obs.halves[oj])
        tilted = np.nonzero(~col.upright(rb))[0]
        if len(tilted):
            t = tilted
            keep[t] = col.obb_overlap(ca[t], _yaw_rotations(c[si[t]], s[si[t]]), half[t],
                                      obs.centers[oj[t]], rb[t], obs.halves[oj[t]])
        return si[keep], oj[keep]

    def valid(self, x: float, y: float, yaw: float) -> bool:
        return self.valid_batch(np.array([[x, y, yaw]]))

    def __call__(self, state) -> bool:
        return self.valid(state.getX(), state.getY(), state.getYaw())

    def explain(self, x: float, y: float, yaw: float) -> str:
        col.set_pose(self.box, self._mats(np.array([[x, y, yaw]]))[0, 0])
        hit = self.geo.colliding_owners([self.box])
        return ", ".join(sorted(hit)) or "nothing"


class ExactBaseChecker(BaseChecker):
    """``BaseChecker`` whose travel box is only a prefilter: a state where the box touches an
    obstacle is decided by the robot's own solids, posed rigidly with the base (the body's
    boxes, every link's exact hull, the held items' parts).

    Why: the box is the hull of everything the robot is, and with a plate carried at arm's
    length it is about a metre wide. A robot that has just put something on a table then
    stands with its box in the table though no part of it is there, and a passage between an
    open door and a table that the robot fits through is shut to its box. The planner tries the
    box first (fast, and enough for almost every drive) and this checker when that fails.
    """

    def __init__(self, geo: GeometricScene, robot: MobileManipulator) -> None:
        super().__init__(geo, robot)
        inv = tf.invert(robot.base_pose())
        # (collision object, its pose in the base frame): the robot does not change shape
        # while the base drives.
        self.solids: list[tuple[fcl.CollisionObject, np.ndarray]] = []
        for name, pose in robot.body_poses().items():
            box = fcl.CollisionObject(fcl.Box(*BODY_EXTENTS[name]), fcl.Transform())
            self.solids.append((box, inv @ pose))
        for arm in robot.arms.values():
            frames = arm.frames()
            for k in arm.link_ids:
                hull = fcl.CollisionObject(hull_geometry(robot.chain, k), fcl.Transform())
                self.solids.append((hull, inv @ frames[k]))
            if arm.held is not None:
                item_pose = arm.held_item_pose()
                for part in arm.held.shape.parts:
                    obj = fcl.CollisionObject(col.geometry(part), fcl.Transform())
                    self.solids.append((obj, inv @ item_pose @ part.matrix))

    def _posed(self, x: float, y: float, yaw: float) -> list[fcl.CollisionObject]:
        world = tf.planar(x, y, yaw)
        for obj, local in self.solids:
            col.set_pose(obj, world @ local)
        return [obj for obj, _local in self.solids]

    def _box_touch_is_free(self, x: float, y: float, yaw: float, touched: list[int]) -> bool:
        posed = self._posed(x, y, yaw)
        return not any(_touch(obj, self.obstacle_objects[j]) for j in touched for obj in posed)

    def explain(self, x: float, y: float, yaw: float) -> str:
        hit = self.geo.colliding_owners(self._posed(x, y, yaw))
        return ", ".join(sorted(hit)) or "nothing"


def hull_geometry(chain, link: int) -> fcl.Convex:
    """The FCL convex of a link's exact hull, made once per chain and shared by every
    checker's objects (building one takes milliseconds, a query's checker needs 19)."""
    cache = chain.__dict__.setdefault("fcl_hulls", {})
    if link not in cache:
        cache[link] = col.convex(*chain.hull_faces(link))
    return cache[link]


def _yaw_rotations(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Rotations (n, 3, 3) about z by the angles with cosines ``c`` and sines ``s``."""
    rot = np.zeros((len(c), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    return rot


def _shape_half(shape) -> np.ndarray:
    if shape.kind == "capsule":
        r, length = shape.dims
        return np.array([r, r, length / 2 + r])
    return np.asarray(shape.dims, float) / 2


class ArmChecker:
    """Is arm ``side`` free at joint values q, with the rest of the robot where it is now?

    The arm is a list of *moving* solids: each link's box or capsule (``robot.LinkShape``,
    one or two per link) and the held item's parts. Checking a batch of configurations:
    1. forward kinematics for all of them at once (numpy);
    2. the numpy separating-axis prefilter between every moving solid and every obstacle
       within reach (scene, the robot's body, its other arm and what that holds), and between
       the link pairs that can self-collide;
    3. FCL for the pairs the prefilter cannot clear: first the primitive, and only if that
       touches, the link's exact convex hull (the collision mesh's hull).
    ``ignore``: scene owners the arm may touch in this query (the item being grasped, the door
    whose handle it takes).
    """

    def __init__(self, geo: GeometricScene, robot: MobileManipulator, side: str,
                 ignore: frozenset[str] = frozenset()) -> None:
        self.geo = geo
        self.arm = robot.arms[side]
        self.chain = robot.chain
        other = robot.arms["left" if side == "right" else "right"]
        other.place_objects(other.q)
        self.arm.place_objects(self.arm.q)
        self.mount = self.arm.mount
        # Moving solids: link shapes, then held parts.
        self.link_ids = [*range(ARM_JOINTS), HAND_LINK]
        self.moving_links: list[int | str] = []
        self.moving_objects: list[fcl.CollisionObject] = []
        locals_, halves = [], []
        for k in self.link_ids:
            for shape, obj in zip(robot.chain.shapes[k], self.arm.objects[k], strict=True):
                self.moving_links.append(k)
                self.moving_objects.append(obj)
                locals_.append(shape.local)
                halves.append(_shape_half(shape))
        self.n_links = len(self.moving_objects)
        held = self.arm.held
        if held is not None:
            self.grasp_T_item = held.grasp_T_item
            for part, obj in zip(held.shape.parts, self.arm.held_objects, strict=True):
                self.moving_links.append("held")
                self.moving_objects.append(obj)
                locals_.append(part.matrix)
                halves.append(part.half_extents())
        self.locals = np.array(locals_)
        self.halves = np.array(halves)
        self.link_of = np.array([k if k != "held" else -99 for k in self.moving_links])
        # Obstacles: the scene within reach, the body, the other arm (and its held item).
        shoulder = self.mount[:3, 3] + self.mount[:3, 2] * 0.333
        reach = REACH + (held.shape.footprint_radius() + held.shape.size[2] if held else 0.0)
        scene_objs = geo.objects.near(shoulder, reach, geo.obstacle_owners(ignore))
        poses = [geo.objects.boxes[id(o)][0] for o in scene_objs]
        obs_halves = [geo.objects.boxes[id(o)][1] for o in scene_objs]
        self.obstacle_objects = list(scene_objs)
        self.obstacle_names = [geo.objects.owner_of.get(id(o)) for o in scene_objs]
        body = robot.body_poses()
        extents = robot.body_extents()
        for name, obj in robot.body_objects.items():
            self.obstacle_objects.append(obj)
            self.obstacle_names.append(None)
            poses.append(body[name])
            obs_halves.append(np.asarray(extents[name]) / 2)
        # The other arm by its exact hulls (prefiltered by the boxes around its primitives):
        # two arms side by side are close, and their fat primitives would touch too often.
        frames = other.frames()
        for k in other.link_ids:
            hull = fcl.CollisionObject(hull_geometry(robot.chain, k), fcl.Transform())
            col.set_pose(hull, frames[k])
            for shape in robot.chain.shapes[k]:
                self.obstacle_objects.append(hull)
                self.obstacle_names.append(None)
                poses.append(frames[k] @ shape.local)
                obs_halves.append(_shape_half(shape))
        if other.held is not None:
            item = other.held_item_pose()
            for part, obj in zip(other.held.shape.parts, other.held_objects, strict=True):
                self.obstacle_objects.append(obj)
                self.obstacle_names.append(None)
                poses.append(item @ part.matrix)
                obs_halves.append(part.half_extents())
        self.obstacles = col.BoxSet.of(poses, obs_halves)
        # The arm's own static base link, for self-collision with distal links.
        base_frames = self.arm.frames()
        self.base_objects = list(self.arm.objects[-1])
        self.base_boxes = col.BoxSet.of([base_frames[-1] @ s.local for s in robot.chain.shapes[-1]],
                                        [_shape_half(s) for s in robot.chain.shapes[-1]])
        # Self pairs (indices into the moving solids), and moving-vs-own-base pairs.
        wanted = set(robot.chain.self_pairs)
        if held is not None:
            wanted |= {(k, "held") for k in (0, 1, 2, 3)}
        pairs_a, pairs_b = [], []
        for i, ki in enumerate(self.moving_links):
            for j, kj in enumerate(self.moving_links):
                if i < j and ((ki, kj) in wanted or (kj, ki) in wanted):
                    pairs_a.append(i)
                    pairs_b.append(j)
        self.pair_a, self.pair_b = np.array(pairs_a, dtype=int), np.array(pairs_b, dtype=int)
        base_partners = {b for a, b in wanted if a == -1} | ({"held"} if held else set())
        self.base_moving = np.array([i for i, k in enumerate(self.moving_links)
                                     if k in base_partners], dtype=int)
        self.hulls = {k: fcl.CollisionObject(hull_geometry(robot.chain, k), fcl.Transform())
                      for k in [-1, *self.link_ids]}
        # A link's frame from the pose of one of its solids (the exact hull sits there).
        self.inv_locals = np.array([np.linalg.inv(m) for m in self.locals])
        self.n_pairs = len(self.pair_a)
        self.checks = 0

    # ---------------------------------------------------------------- kinematics
    def _mats(self, qs: np.ndarray) -> np.ndarray:
        """World poses (n, M, 4, 4) of the moving solids."""
        frames = self.chain.link_frames_batch(qs)
        per = [frames[k] for k in self.moving_links[:self.n_links]]
        links = self.mount @ np.stack(per, axis=1)  # (n, L, 4, 4) link frames
        mats = links @ self.locals[:self.n_links]
        if len(self.moving_links) > self.n_links:
            item = self.mount @ frames[GRASP] @ self.grasp_T_item  # (n, 4, 4)
            held = item[:, None] @ self.locals[self.n_links:]
            mats = np.concatenate([mats, held], axis=1)
        return mats

    # ------------------------------------------------------------------- checks
    def valid_batch(self, qs) -> bool:
        """All of ``qs`` free? States go in bisection order, in chunks: a motion that collides
        is usually rejected in the first chunk, before the rest is even posed."""
        qs = np.asarray(qs, float).reshape(-1, ARM_JOINTS)
        for idx in chunks(len(qs)):
            if not self._chunk_ok(qs[idx]):
                return False
        return True

    def _candidates(self, mats: np.ndarray) -> dict[int, list[tuple[int, int, int]]]:
        """State -> the (kind, i, j) pairs that FCL must decide: kind 0 moving solid i against
        obstacle j, 1 the self pair number i, 2 moving solid i against own-base solid j.
        One world-aligned box test per kind, then one separating-axis test for them all."""
        centers, lo, hi = _posed_boxes(mats, self.halves)
        obs, base = self.obstacles, self.base_boxes
        si, mi, oj = col.aabb_pairs(lo, hi, obs)
        a, b = self.pair_a, self.pair_b
        meets = ((lo[:, a] <= hi[:, b]) & (hi[:, a] >= lo[:, b])).all(axis=-1)
        sp, pp = np.nonzero(meets)
        bm = self.base_moving
        sb, mb, bj = col.aabb_pairs(lo[:, bm], hi[:, bm], base)
        state = np.concatenate([si, sp, sb])
        kind = np.repeat([0, 1, 2], [len(si), len(sp), len(sb)])
        i, j = np.concatenate([mi, pp, mb]), np.concatenate([oj, pp, bj])
        if len(state) > FEW_PAIRS:
            # The two boxes of each candidate: a moving solid, then the obstacle, the other
            # solid of the self pair or the arm's base part.
            first = np.concatenate([mi, a[pp], bm[mb]])
            second = b[pp]
            cb = np.concatenate([obs.centers[oj], centers[sp, second], base.centers[bj]])
            rb = np.concatenate([obs.rotations[oj], mats[sp, second, :3, :3],
                                 base.rotations[bj]])
            hb = np.concatenate([obs.halves[oj], self.halves[second], base.halves[bj]])
            keep = col.obb_overlap(centers[state, first], mats[state, first, :3, :3],
                                   self.halves[first], cb, rb, hb)
            state, kind, i, j = state[keep], kind[keep], i[keep], j[keep]
        return _group_by_state(state, kind, i, j)

    def _chunk_ok(self, qs: np.ndarray) -> bool:
        mats = self._mats(qs)
        pending = self._candidates(mats)
        for k in range(len(qs)):
            self.checks += 1
            pairs = pending.get(k)
            if pairs and self._state_hits(mats[k], pairs, first_only=True):
                return False
        return True

    def _state_hits(self, mats: np.ndarray, pairs, first_only: bool) -> list[str | None]:
        """The pairs of one state that FCL finds touching, as obstacle names (None: the
        robot's body or other arm; "self": the arm itself); only the first if ``first_only``."""
        hits: list[str | None] = []
        for kind, i, j in pairs:
            if kind == 0:
                hit = self._exact_pair(mats, i, self.obstacle_objects[j])
                name = self.obstacle_names[j]
            elif kind == 1:
                hit = self._self_pair(mats, int(self.pair_a[i]), int(self.pair_b[i]))
                name = "self"
            else:
                m = int(self.base_moving[i])
                base_hull = self.hulls[-1]
                col.set_pose(base_hull, self.mount)
                col.set_pose(self.base_objects[j], self.mount @ self.chain.shapes[-1][j].local)
                hit = self._exact_pair(mats, m, self.base_objects[j]) and \
                    self._exact_pair(mats, m, base_hull)
                name = "self"
            if hit:
                hits.append(name)
                if first_only:
                    break
        return hits

    def _exact(self, mats, i: int) -> fcl.CollisionObject:
        """Moving solid ``i``'s exact shape, posed: the link's hull or the held item's part."""
        k = self.moving_links[i]
        if k == "held":
            obj = self.moving_objects[i]
            col.set_pose(obj, mats[i])
            return obj
        hull = self.hulls[k]
        col.set_pose(hull, mats[i] @ self.inv_locals[i])
        return hull

    def _exact_pair(self, mats, i: int, other: fcl.CollisionObject) -> bool:
        """FCL on moving solid ``i`` against ``other``: the primitive, then the link's hull."""
        obj = self.moving_objects[i]
        col.set_pose(obj, mats[i])
        if not _touch(obj, other):
            return False
        if self.moving_links[i] == "held":
            return True
        return _touch(self._exact(mats, i), other)

    def _self_pair(self, mats, i: int, j: int) -> bool:
        a, b = self.moving_objects[i], self.moving_objects[j]
        col.set_pose(a, mats[i])
        col.set_pose(b, mats[j])
        if not _touch(a, b):
            return False
        # The primitives touch: the exact hulls decide (item parts are exact already). Two
        # solids of one link share its hull object: they are never a self pair.
        exact_a = self._exact(mats, i)
        return _touch(exact_a, self._exact(mats, j))

    def valid(self, q) -> bool:
        return self.valid_batch(np.asarray(q, float)[None, :])

    def __call__(self, state) -> bool:
        return self.valid([state[i] for i in range(ARM_JOINTS)])

    def explain(self, q) -> str:
        """What a configuration collides with, in words (for failure reasons)."""
        q = np.asarray(q, float)
        mats = self._mats(q[None])
        pairs = self._candidates(mats).get(0, [])
        hits = set()
        for name in self._state_hits(mats[0], pairs, first_only=False):
            if name == "self":
                hits.add("the arm itself")
            else:
                hits.add(owner_base(name) if name else "the robot's own body or other arm")
        return ", ".join(sorted(hits)) or "nothing"


def _motion_validator(ob, si, checker, segment):
    """An OMPL motion validator that checks a whole segment in one batch (``segment`` makes
    the interpolated states of a motion, ``checker.valid_batch`` checks them)."""

    class BatchMotionValidator(ob.MotionValidator):
        def checkMotion(self, s1, s2, *_last_valid):
            return checker.valid_batch(segment(s1, s2))

    return BatchMotionValidator(si)


# ============================================================================ planning

def arm_segment(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """States after ``a`` up to and including ``b``, at most ``step`` apart (Euclidean)."""
    n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step))
    return a + (b - a) * (np.arange(1, n + 1)[:, None] / n)


def base_segment(a: np.ndarray, b: np.ndarray, step: float, yaw_step: float) -> np.ndarray:
    """Like ``arm_segment`` for (x, y, yaw), turning the short way round. (In Python floats:
    the planners call this for every motion they check.)"""
    ax, ay, ayaw = float(a[0]), float(a[1]), float(a[2])
    dx, dy, dyaw = float(b[0]) - ax, float(b[1]) - ay, wrap(float(b[2]) - ayaw)
    n = max(1, math.ceil(math.hypot(dx, dy) / step), math.ceil(abs(dyaw) / yaw_step))
    return np.array((ax, ay, ayaw)) + np.array((dx, dy, dyaw)) * _fractions(n)


@lru_cache(maxsize=1024)
def _fractions(n: int) -> np.ndarray:
    """(n, 1): 1/n, 2/n, ..., 1 (cached, read-only)."""
    out = np.arange(1, n + 1)[:, None] / n
    out.setflags(write=False)
    return out


def densify(vertices: np.ndarray, segment) -> np.ndarray:
    """A path through ``vertices`` with every interpolated state ``segment`` produces."""
    parts = [vertices[:1]]
    for a, b in zip(vertices, vertices[1:], strict=False):
        parts.append(segment(a, b))
    return np.concatenate(parts)


@dataclass
class MotionPlanner:
    """Plans base and arm motions with OMPL; one object per executor, no global state."""

    config: MotionConfig = field(default_factory=MotionConfig)

    def __post_init__(self) -> None:
        if self.config.planner not in PLANNERS:
            raise ValueError(f"unknown planner {self.config.planner!r}; expected one of "
                             f"{', '.join(PLANNERS)}")
        set_log(self.config.verbose)

    # ---------------------------------------------------------------------- base
    def base_segment(self, a, b) -> np.ndarray:
        return base_segment(np.asarray(a, float), np.asarray(b, float), self.config.base_step,
                            self.config.base_yaw_step)

    def arm_segment(self, a, b) -> np.ndarray:
        return arm_segment(np.asarray(a, float), np.asarray(b, float), self.config.arm_step)

    def plan_base(self, geo: GeometricScene, robot: MobileManipulator, goal, rng:
                  np.random.Generator, checker: BaseChecker | None = None) -> MotionResult:
        """A collision-free SE(2) path from the robot's base pose to ``goal`` (x, y, yaw).

        Across rooms the drive goes door by door (the rooms' door graph gives the route; each
        doorway is crossed straight, square to its wall), so OMPL only ever solves local
        queries; if a doorway crossing is blocked, one query over the whole apartment.
        """
        if checker is not None:
            return self._plan_base(geo, robot, goal, rng, checker)
        result = self._plan_base(geo, robot, goal, rng, BaseChecker(geo, robot))
        if isinstance(result, MotionPath) or not self.config.exact_base:
            return result
        # The box failed (a start, a goal or a passage it does not fit): ask the robot's
        # own solids (``ExactBaseChecker``).
        exact = self._plan_base(geo, robot, goal, rng, ExactBaseChecker(geo, robot))
        exact.planning_time += result.planning_time
        exact.checks += result.checks
        return exact

    def _plan_base(self, geo: GeometricScene, robot: MobileManipulator, goal,
                   rng: np.random.Generator, checker: BaseChecker) -> MotionResult:
        route = door_route(geo, robot.base, goal)
        if len(route) > 2:
            t0 = time.perf_counter()
            saved = robot.base.copy()
            parts = []
            try:
                for a, b in zip(route, route[1:], strict=False):
                    kind = b[1]
                    robot.set_base(*a[0])
                    if kind == "cross":
                        line = self.base_segment(a[0], b[0])
                        if not checker.valid_batch(line):
                            parts = None
                            break
                        parts.append(np.vstack([a[0], line]))
                        continue
                    result = self._plan_base_local(geo, robot, b[0], rng, checker)
                    if isinstance(result, MotionFailure):
                        return MotionFailure(result.reason, time.perf_counter() - t0,
                                             checker.checks)
                    parts.append(result.waypoints)
            finally:
                robot.set_base(*saved)
            if parts is not None:
                path = np.concatenate([parts[0]] + [p[1:] for p in parts[1:]])
                path[:, 2] = np.unwrap(path[:, 2])
                return MotionPath(path, time.perf_counter() - t0, checker.checks,
                                  self.config.planner)
        return self._plan_base_local(geo, robot, goal, rng, checker)

    def _plan_base_local(self, geo: GeometricScene, robot: MobileManipulator, goal, rng:
                         np.random.Generator, checker: BaseChecker) -> MotionResult:
        ob, og, _ = _ompl()
        start = (float(robot.base[0]), float(robot.base[1]), wrap(float(robot.base[2])))
        goal = (float(goal[0]), float(goal[1]), wrap(float(goal[2])))
        t0 = time.perf_counter()
        lo, hi = scene_bounds(geo)
        for name, p in (("start", start), ("goal", goal)):
            if not (lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1]):
                return MotionFailure(f"the base {name} ({p[0]:.2f}, {p[1]:.2f}) is outside the "
                                     "apartment", time.perf_counter() - t0, checker.checks)
        if not checker.valid(*start):
            return MotionFailure(f"the robot's start pose collides with {checker.explain(*start)}",
                                 time.perf_counter() - t0, checker.checks)
        if not checker.valid(*goal):
            return MotionFailure(f"the base goal collides with {checker.explain(*goal)}",
                                 time.perf_counter() - t0, checker.checks)
        if _close(start, goal, 1e-6, True):
            return MotionPath(np.array([start]), time.perf_counter() - t0, checker.checks,
                              self.config.planner)
        line = self.base_segment(start, goal)
        with checker.cropped(np.minimum(start[:2], goal[:2]), np.maximum(start[:2], goal[:2])):
            free = checker.valid_batch(line)  # the line stays in the box of its ends
        if free:
            return MotionPath(np.vstack([start, line]), time.perf_counter() - t0,
                              checker.checks, "straight")
        c = self.config
        reach = c.base_range if c.base_range is not None else c.planner_range

        def to_state(s, v):
            s.setX(v[0])
            s.setY(v[1])
            s.setYaw(v[2])

        def from_state(s):
            return (s.getX(), s.getY(), s.getYaw())

        def coarse(a, b):
            return base_segment(np.asarray(a, float), np.asarray(b, float),
                                c.base_step * c.coarse, c.base_yaw_step * c.coarse)

        # Most drives are local (to the next piece in the room): sample around start and goal
        # first, with half the time; then the whole apartment.
        local_lo = (max(lo[0], min(start[0], goal[0]) - LOCAL_MARGIN),
                    max(lo[1], min(start[1], goal[1]) - LOCAL_MARGIN))
        local_hi = (min(hi[0], max(start[0], goal[0]) + LOCAL_MARGIN),
                    min(hi[1], max(start[1], goal[1]) + LOCAL_MARGIN))
        attempts = [(local_lo, local_hi, 0.5), (lo, hi, 0.5)]
        if local_lo == lo and local_hi == hi:
            attempts = [(lo, hi, 1.0)]
        result: MotionResult = MotionFailure("no attempt")
        for box_lo, box_hi, share in attempts:
            space = ob.SE2StateSpace()
            bounds = ob.RealVectorBounds(2)
            bounds.setLow(0, box_lo[0])
            bounds.setLow(1, box_lo[1])
            bounds.setHigh(0, box_hi[0])
            bounds.setHigh(1, box_hi[1])
            space.setBounds(bounds)
            diag = float(np.hypot(box_hi[0] - box_lo[0], box_hi[1] - box_lo[1]))
            fraction = min(resolution_fraction(c.base_step, diag),
                           resolution_fraction(c.base_yaw_step, math.pi))
            with checker.cropped(box_lo, box_hi):
                result = self._solve(space, checker, fraction, start, goal, to_state,
                                     from_state, self.base_segment, coarse, rng, t0, share,
                                     reach)
            if isinstance(result, MotionPath):
                break
        if isinstance(result, MotionFailure) and result.reason.startswith(c.planner):
            result = MotionFailure(self._no_path(result.reason.endswith(" s")),
                                   time.perf_counter() - t0, checker.checks)
        return result

    # ----------------------------------------------------------------------- arm
    def plan_arm(self, geo: GeometricScene, robot: MobileManipulator, side: str, goal,
                 rng: np.random.Generator, ignore: frozenset[str] = frozenset(),
                 checker: ArmChecker | None = None) -> MotionResult:
        """A collision-free joint-space path for arm ``side`` from its current q to ``goal``."""
        ob, og, _ = _ompl()
        arm = robot.arms[side]
        start = tuple(float(v) for v in arm.q)
        goal = tuple(float(v) for v in goal)
        checker = checker or ArmChecker(geo, robot, side, ignore)
        t0 = time.perf_counter()
        if not arm.within_limits(goal):
            return MotionFailure("the arm goal is outside the joint limits")
        if not checker.valid(start):
            return MotionFailure(f"the arm's start configuration collides with "
                                 f"{checker.explain(start)}", time.perf_counter() - t0,
                                 checker.checks)
        if not checker.valid(goal):
            return MotionFailure(f"the arm goal collides with {checker.explain(goal)}",
                                 time.perf_counter() - t0, checker.checks)
        if _close(start, goal, 1e-6, False):
            return MotionPath(np.array([start]), time.perf_counter() - t0, checker.checks,
                              self.config.planner)
        # The straight line first: most arm moves between nearby poses need no search.
        line = self.arm_segment(start, goal)
        if checker.valid_batch(line):
            return MotionPath(np.vstack([start, line]), time.perf_counter() - t0,
                              checker.checks, "straight")
        space = ob.RealVectorStateSpace(ARM_JOINTS)
        bounds = ob.RealVectorBounds(ARM_JOINTS)
        for j in range(ARM_JOINTS):
            bounds.setLow(j, float(arm.chain.lower[j]))
            bounds.setHigh(j, float(arm.chain.upper[j]))
        space.setBounds(bounds)
        extent = float(np.linalg.norm(arm.chain.upper - arm.chain.lower))
        fraction = resolution_fraction(self.config.arm_step, extent)

        def to_state(s, v):
            for j in range(ARM_JOINTS):
                s[j] = v[j]

        def from_state(s):
            return tuple(s[j] for j in range(ARM_JOINTS))

        step = self.config.arm_step * self.config.coarse

        def coarse(a, b):
            return arm_segment(np.asarray(a, float), np.asarray(b, float), step)

        return self._solve(space, checker, fraction, start, goal, to_state, from_state,
                           self.arm_segment, coarse, rng, t0, 1.0, self.config.planner_range)

    def straight_arm(self, robot: MobileManipulator, side: str, goal, checker: ArmChecker
                     ) -> MotionResult:
        """The straight joint-space segment to ``goal``, checked at the arm step (approaches,
        lifts and retreats, where a planner's detour would be wrong)."""
        t0 = time.perf_counter()
        start = np.array(robot.arms[side].q, float)
        line = self.arm_segment(start, goal)
        for q in line:
            if not checker.valid(q):
                return MotionFailure(f"the straight move collides with {checker.explain(q)}",
                                     time.perf_counter() - t0, checker.checks)
        return MotionPath(np.vstack([start, line]), time.perf_counter() - t0, checker.checks,
                          "straight")

    # ----------------------------------------------------------------- internals
    def _solve(self, space, checker, fraction, start, goal, to_state, from_state, segment,
               coarse, rng, t0, share: float, reach: float | None) -> MotionResult:
        """Plan at the coarse resolution, and at the step itself if the coarse path fails its
        check at the step; ``share`` of the query's budget (checks and seconds) is spent here,
        ``reach`` is the planner's range (None: OMPL's default)."""
        c = self.config
        budget = None if c.max_checks is None else int(c.max_checks * share)
        stop = _Budget(checker, budget, c.time_limit * share)
        result = self._solve_at(space, checker, fraction * c.coarse, start, goal, to_state,
                                from_state, segment, coarse, rng, t0, stop, reach)
        if isinstance(result, MotionFailure) and result.reason == _FAILED_CHECK \
                and c.coarse != 1.0 and not stop():
            result = self._solve_at(space, checker, fraction, start, goal, to_state,
                                    from_state, segment, segment, rng, t0, stop, reach)
        return result

    def _no_path(self, timed_out: bool) -> str:
        c = self.config
        if c.max_checks is None or timed_out:
            return f"{c.planner} found no path in {c.time_limit:g} s"
        return f"{c.planner} found no path in {c.max_checks} checked states"

    def _solve_at(self, space, checker, fraction, start, goal, to_state, from_state, segment,
                  plan_segment, rng, t0, stop: _Budget, reach: float | None) -> MotionResult:
        ob, og, _ = _ompl()
        _seed_ompl(rng, self.config.verbose)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(checker)
        si.setStateValidityCheckingResolution(fraction)
        validator = _motion_validator(
            ob, si, checker, lambda s1, s2: plan_segment(from_state(s1), from_state(s2)))
        si.setMotionValidator(validator)
        si.setup()
        s, g = space.allocState(), space.allocState()
        to_state(s, start)
        to_state(g, goal)
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(s, g)
        planner = getattr(og, self.config.planner)(si)
        if reach is not None and hasattr(planner, "setRange"):
            planner.setRange(reach)
        planner.setProblemDefinition(pdef)
        planner.setup()
        planner.solve(ob.PlannerTerminationCondition(stop))
        if not pdef.hasExactSolution():
            return MotionFailure(self._no_path(stop.timed_out), time.perf_counter() - t0,
                                 checker.checks)
        path = pdef.getSolutionPath()
        if self.config.simplify:
            simplifier = og.PathSimplifier(si)
            simplifier.reduceVertices(path)
            simplifier.partialShortcutPath(path)
            simplifier.collapseCloseVertices(path)
        vertices = np.array([from_state(path.getState(k)) for k in range(path.getStateCount())])
        waypoints = densify(vertices, segment)
        # Every state of the returned path is checked here at the configured step, whatever
        # the planner and the simplifier did: the path is collision-free by construction.
        if not checker.valid_batch(waypoints):
            return MotionFailure(_FAILED_CHECK, time.perf_counter() - t0, checker.checks)
        return MotionPath(waypoints, time.perf_counter() - t0, checker.checks,
                          self.config.planner)


class _Budget:
    """OMPL's termination condition: true once the checker has checked ``checks`` more states
    (the budget that makes a seeded query repeatable), or this process has spent ``seconds``
    of CPU time (the safety net; CPU time barely grows with the machine's load, wall time
    does)."""

    def __init__(self, checker, checks: int | None, seconds: float) -> None:
        self.checker = checker
        self.stop_at = None if checks is None else checker.checks + checks
        self.deadline = time.process_time() + seconds
        self.timed_out = False

    def __call__(self) -> bool:
        if self.stop_at is not None and self.checker.checks >= self.stop_at:
            return True
        self.timed_out = time.process_time() >= self.deadline
        return self.timed_out


_FAILED_CHECK = "the planned path failed its final collision check"
DOOR_CLEARANCE = 0.65  # metres before and after a doorway where a crossing starts and ends


def room_at(geo: GeometricScene, x: float, y: float) -> str | None:
    for r in geo.scene.rooms:
        if r.min[0] <= x <= r.max[0] and r.min[1] <= y <= r.max[1]:
            return r.id
    return None


def door_route(geo: GeometricScene, start, goal) -> list[tuple[tuple, str]]:
    """Waypoints (pose, how to reach it) from ``start`` to ``goal``: for each doorway on the
    shortest room route, a pose in front of it ("plan") and one past it ("cross"), then the
    goal ("plan"). Just [start, goal] within one room."""
    a, b = room_at(geo, start[0], start[1]), room_at(geo, goal[0], goal[1])
    begin = ((float(start[0]), float(start[1]), float(start[2])), "start")
    end = ((float(goal[0]), float(goal[1]), float(goal[2])), "plan")
    if a is None or b is None or a == b:
        return [begin, end]
    previous = {a: None}
    frontier = [a]
    while frontier and b not in previous:
        nxt = []
        for room in frontier:
            for door in geo.scene.doors:
                if room in door.rooms:
                    other = door.rooms[1] if door.rooms[0] == room else door.rooms[0]
                    if other not in previous:
                        previous[other] = (room, door)
                        nxt.append(other)
        frontier = nxt
    if b not in previous:
        return [begin, end]
    hops = []
    room = b
    while previous[room] is not None:
        prev, door = previous[room]
        hops.append((prev, room, door))
        room = prev
    route = [begin]
    for src, _dst, door in reversed(hops):
        here = geo.scene.room(src)
        cx, cy = door.center
        vertical = abs(cx - here.min[0]) < 1e-6 or abs(cx - here.max[0]) < 1e-6
        if vertical:  # the wall is x = cx: cross along x
            direction = 1.0 if cx > here.center[0] else -1.0
            yaw = 0.0 if direction > 0 else math.pi
            before = (cx - direction * DOOR_CLEARANCE, cy, yaw)
            after = (cx + direction * DOOR_CLEARANCE, cy, yaw)
        else:
            direction = 1.0 if cy > here.center[1] else -1.0
            yaw = math.pi / 2 if direction > 0 else -math.pi / 2
            before = (cx, cy - direction * DOOR_CLEARANCE, yaw)
            after = (cx, cy + direction * DOOR_CLEARANCE, yaw)
        route += [(before, "plan"), (after, "cross")]
    return route + [end]


def wrap(angle: float) -> float:
    """An angle in [-pi, pi), the range OMPL's SO(2) accepts."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def scene_bounds(geo: GeometricScene) -> tuple[tuple[float, float], tuple[float, float]]:
    xs = [v for r in geo.scene.rooms for v in (r.min[0], r.max[0])]
    ys = [v for r in geo.scene.rooms for v in (r.min[1], r.max[1])]
    return (min(xs), min(ys)), (max(xs), max(ys))


def _close(a, b, tol: float, yaw_last: bool) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    d = np.abs(a - b)
    if yaw_last:
        d[-1] = abs(wrap(a[-1] - b[-1]))
    return bool(np.all(d < tol))
