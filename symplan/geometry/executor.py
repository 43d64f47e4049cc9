"""Grounded execution: a symbolic household plan carried out by the robot in the scene.

``execute_grounded(world, state, plan)`` builds the solid scene of ``state``, puts the robot
where the agent is, and for each action of the plan (``"(walk fridge_1)"``, ``"(grab milk_1
fridge_1 right)"``, short VirtualHome forms too) first asks the symbolic simulator whether the
action applies, then plans its motion with the primitives, carries the motion out, and checks
that the symbolic state and the geometry still agree (``check_agreement``). An action either
succeeds with a collision-free motion or fails with a stated reason and a ``kind``
("no_space", "unreachable", "blocked", "grasp", "carry", "symbolic"...): then nothing moved,
so an expert can replan from the same state (place elsewhere, clear a shelf, open first).

``GroundedExecutor`` is the same step by step, for an expert that interleaves grounding with
its own replanning: ``executor.step(state, action) -> (GroundedStep, next_state)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as pb

from symplan.geometry import transforms as tf
from symplan.geometry.grounded_expert import RETRY_KINDS
from symplan.geometry.motion import MotionConfig, MotionPlanner
from symplan.geometry.primitives import (
    Manipulator,
    Motion,
    Pose,
    PrimitiveFailure,
    approach_poses,
    carry_config,
    room_pose,
    stands_at,
)
from symplan.geometry.robot import TUCK, MobileManipulator
from symplan.geometry.scene import GeometricScene, GeometryError, build_scene
from symplan.world.simulator import HouseholdWorld, InfeasibleAction, action_text
from symplan.world.state import WorldState

CAMERA_FOV = 70.0
CAMERA_RANGE = (0.05, 8.0)


@dataclass
class GroundedStep:
    """What one action did in the scene (everything JSON-able through ``to_dict``)."""

    action: str
    ok: bool
    reason: str | None = None
    kind: str | None = None
    base_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    arm_paths: list[tuple[str, np.ndarray]] = field(default_factory=list)
    object_poses: dict[str, list[float]] = field(default_factory=dict)
    robot: dict = field(default_factory=dict)
    planning_time: float = 0.0
    checks: int = 0
    disagreements: list[str] = field(default_factory=list)
    frames: list[dict] = field(default_factory=list)
    # Every distinct reason the failed attempts gave (``reason`` first); empty on success.
    reasons: list[str] = field(default_factory=list)
    tries: int = 1  # plannings of the action (``execute_grounded``'s retries), the last one this

    def arm_trajectory(self) -> np.ndarray:
        """All arm waypoints of the step as rows (side index 0 right / 1 left, q1..q7)."""
        rows = [np.hstack([np.full((len(p), 1), 0.0 if s == "right" else 1.0), p])
                for s, p in self.arm_paths]
        return np.concatenate(rows) if rows else np.zeros((0, 8))

    def to_dict(self) -> dict:
        return {
            "action": self.action, "ok": self.ok, "reason": self.reason, "kind": self.kind,
            "base_path": self.base_path.round(5).tolist(),
            "arm_paths": [{"hand": s, "path": p.round(5).tolist()} for s, p in self.arm_paths],
            "object_poses": self.object_poses, "robot": self.robot,
            "planning_time": self.planning_time, "checks": self.checks,
            "disagreements": list(self.disagreements), "reasons": list(self.reasons),
            "tries": self.tries,
        }


@dataclass
class GroundedRun:
    steps: list[GroundedStep]
    final_state: WorldState
    wall_time: float = 0.0

    @property
    def success(self) -> bool:
        return all(s.ok for s in self.steps)

    @property
    def failure(self) -> GroundedStep | None:
        return next((s for s in self.steps if not s.ok), None)


class GroundedExecutor:
    """The scene, the robot and the planners of one episode; ``step`` grounds one action."""

    def __init__(self, world: HouseholdWorld, state: WorldState, seed: int = 0,
                 config: MotionConfig | None = None, client=None, gui: bool = False,
                 render_size: int | tuple[int, int] | None = None,
                 observer: Callable[[GroundedExecutor, str], None] | None = None) -> None:
        self.world = world
        self.rng = np.random.default_rng(seed)
        self.geo: GeometricScene = build_scene(world.scene, state, client=client, gui=gui,
                                               rng=self.rng)
        self.robot = MobileManipulator(self.geo.client)  # self-collision pairs cached
        self.config = config or MotionConfig()
        self.planner = MotionPlanner(self.config)
        self.manipulator = Manipulator(self.geo, self.robot, self.planner, self.rng)
        self.render_size = _size(render_size)
        self.observer = observer
        self.current_action = ""
        self._place_robot(state)

    def close(self) -> None:
        self.geo.close()

    def __enter__(self) -> GroundedExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ start
    def _place_robot(self, state: WorldState) -> None:
        place = state.agent_place()
        geo, robot = self.geo, self.robot
        for side in ("right", "left"):
            robot.set_arm(side, TUCK)
        if geo.scene.is_room(place):
            pose = room_pose(geo, robot, place, self.rng)
        else:
            poses = approach_poses(geo, robot, place, self.rng, count=1)
            pose = poses[0] if poses else None
        if pose is None:
            raise GeometryError(f"no free spot for the robot at {place} in scene "
                                f"{geo.scene.index}")
        robot.set_base(*pose)
        for hand, item in sorted(state.held().items()):
            self._attach_initially(hand, item)

    def _attach_initially(self, hand: str, item: str) -> None:
        """A state that starts with an item in hand: hold it with its first workable grasp."""
        geo, robot = self.geo, self.robot
        for grasp in geo.shapes[item].grasps:
            robot.attach(hand, item, geo.shapes[item], grasp)
            try:
                q = carry_config(geo, robot, hand, grasp, item, self.rng)
            except PrimitiveFailure:
                robot.detach(hand)
                continue
            robot.set_arm(hand, q)
            geo.item_poses[item] = robot.arms[hand].held_item_pose()
            return
        raise GeometryError(f"the robot cannot hold {item} in its {hand} hand")

    # ------------------------------------------------------------------- step
    def step(self, state: WorldState, action: str | Sequence[str],
             upcoming: Sequence[str] = (), retry: bool = False
             ) -> tuple[GroundedStep, WorldState]:
        """Ground one action. On failure the returned state is ``state`` and nothing moved.

        ``upcoming``: the rest of the plan (PDDL texts), if known: a grab then takes the item
        with a grasp that suits where the plan puts it next. ``retry``: the action failed
        before; its base motions (and a walk's stances, where the box fits none) are then
        checked exactly where the travel box fails (``MotionConfig.exact_base``). A first
        try plans with the box alone: the exact check costs more, and a drive it allows
        could take the place of another that the box finds."""
        self.planner.config = replace(self.config,
                                      exact_base=self.config.exact_base and retry)
        try:
            act = self.world.complete(state, action)
        except InfeasibleAction as err:
            return self._failed(err.action, "symbolic", err.reason), state
        text = action_text(act)
        self.current_action = text
        reason = self.world.why_not(state, act)
        if reason is not None:
            return self._failed(text, "symbolic", reason), state
        saved = Pose.of(self.robot)
        t0 = time.perf_counter()
        try:
            motion = self._plan(act, upcoming)
        except PrimitiveFailure as err:
            saved.restore(self.robot)
            step = self._failed(text, err.kind, err.reason)
            step.reasons = list(err.details)
            step.planning_time = time.perf_counter() - t0
            return step, state
        planning = time.perf_counter() - t0
        saved.restore(self.robot)
        step = GroundedStep(text, True, planning_time=planning, checks=motion.checks)
        frames: list[dict] = []

        def on_state(kind: str) -> None:
            if self.observer is not None:
                self.observer(self, kind)

        motion.apply(self.geo, self.robot, on_state)
        if self.render_size is not None:
            frames.append(self.camera_frame())
        next_state = self.world.apply(state, act)
        step.base_path = motion.base_path()
        step.arm_paths = motion.arm_paths()
        step.object_poses = self.object_poses()
        step.robot = self.robot_state()
        step.frames = frames
        step.disagreements = check_agreement(self.geo, self.robot, self.world, next_state)
        return step, next_state

    def _plan(self, act: tuple[str, ...], upcoming: Sequence[str] = ()) -> Motion:
        verb, args = act[0], act[1:]
        m = self.manipulator
        if verb == "walk":
            target = args[0]
            if self.geo.scene.is_room(target):
                return m.walk_to_room(target)
            return m.walk_to_furniture(target)
        if verb == "grab":
            return m.grab(args[0], args[1], args[2], then=next_put(args[0], upcoming))
        if verb == "putin":
            return m.place(args[0], args[1], "inside", args[2])
        if verb == "putback":
            return m.place(args[0], args[1], "on", args[2])
        if verb in ("open", "close"):
            return m.set_door(args[0], verb == "open")
        if verb in ("switchon", "switchoff"):
            return m.switch(args[0], verb == "switchon")
        raise PrimitiveFailure("symbolic", f"no grounding for the action '{verb}'")

    def _failed(self, text: str, kind: str, reason: str) -> GroundedStep:
        return GroundedStep(text, False, reason, kind, object_poses=self.object_poses(),
                            robot=self.robot_state(), reasons=[reason])

    # ------------------------------------------------------------- observation
    def object_poses(self) -> dict[str, list[float]]:
        """Item id -> [x, y, z, qx, qy, qz, qw] (held items where the hand has them)."""
        out = {}
        for item, pose in sorted(self.geo.item_poses.items()):
            pos, quat = tf.to_pos_quat(pose)
            out[item] = [round(v, 5) for v in (*pos, *quat)]
        return out

    def robot_state(self) -> dict:
        r = self.robot
        return {"base": [round(float(v), 5) for v in r.base], "lift": round(r.lift, 5),
                "arms": {s: [round(float(v), 5) for v in a.q] for s, a in r.arms.items()},
                "holding": r.holding()}

    def camera_frame(self) -> dict:
        """An egocentric RGB-D frame from the camera on the robot's head."""
        w, h = self.render_size
        eye, target, up = head_camera(self.robot)
        return render_view(self.geo.client, eye, target, up, w, h)


def next_put(item: str, upcoming: Sequence[str]) -> tuple[str, str] | None:
    """(holder, relation) of the first ``putin``/``putback`` of ``item`` in ``upcoming``."""
    for text in upcoming:
        words = text.strip().strip("()").split()
        if len(words) >= 3 and words[0] in ("putin", "putback") and words[1] == item:
            return words[2], "inside" if words[0] == "putin" else "on"
    return None


def head_camera(robot: MobileManipulator) -> tuple[list, list, list]:
    """Camera on a mast at the back of the shoulder plate, looking ahead and down."""
    base = robot.base_pose()
    z = robot.plate_z() + 0.85
    eye = base @ np.array([-0.1, 0.0, z, 1.0])
    target = base @ np.array([1.2, 0.0, z - 0.75, 1.0])
    return eye[:3].tolist(), target[:3].tolist(), [0.0, 0.0, 1.0]


def render_view(client, eye, target, up, width: int, height: int, fov: float = CAMERA_FOV
                ) -> dict:
    """RGB (uint8, h x w x 3) and metric depth (float32, h x w) from PyBullet's TinyRenderer,
    which needs no GPU or display."""
    near, far = CAMERA_RANGE
    view = client.computeViewMatrix(eye, target, up)
    proj = client.computeProjectionMatrixFOV(fov, width / height, near, far)
    _, _, rgb, depth, _ = client.getCameraImage(width, height, view, proj,
                                                renderer=pb.ER_TINY_RENDERER)
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]
    zbuf = np.asarray(depth, dtype=np.float32).reshape(height, width)
    metric = far * near / (far - (far - near) * zbuf)
    return {"rgb": rgb, "depth": metric.astype(np.float32)}


def _size(size) -> tuple[int, int] | None:
    if size is None:
        return None
    if isinstance(size, int):
        return (size, size)
    return (int(size[0]), int(size[1]))


# ---------------------------------------------------------------------------- agreement

def check_agreement(geo: GeometricScene, robot: MobileManipulator, world: HouseholdWorld,
                    state: WorldState) -> list[str]:
    """Where the symbolic state and the geometry disagree, in words (empty: they agree).

    Items: held by the hand the state says, or resting on/in the holder and with the relation
    the state says (judged from their poses and the support regions only). Doors: open exactly
    when the state has the piece accessible. Switches: on exactly when switched-on. The agent:
    inside its room, or in front of (and facing) the piece it is at.
    """
    problems: list[str] = []
    held = robot.holding()
    for item, _cls in state.items:
        holder = state.holder_of(item)
        if holder is None:
            hand = next((h for h, i in state.held().items() if i == item), None)
            if held.get(hand) != item:
                problems.append(f"{item} should be in the {hand} hand")
            continue
        if item in held.values():
            problems.append(f"{item} is held but should be at {holder}")
            continue
        support = geo.support_of(item)
        expect = (holder, state.relation_of(item))
        if support != expect:
            where = f"{support[1]} {support[0]}" if support else "on nothing"
            problems.append(f"{item} should be {expect[1]} {expect[0]} but is {where}")
    for fid in geo.doors:
        closed = ("closed", fid) in state.facts
        if closed == geo.is_open(fid):
            problems.append(f"{fid} should be {'closed' if closed else 'open'}")
    for fid, on in geo.switched_on.items():
        if (("switched-on", fid) in state.facts) != on:
            problems.append(f"{fid} should be {'on' if not on else 'off'}")
    place = state.agent_place()
    x, y, _yaw = robot.base
    if world.scene.is_room(place):
        r = world.scene.room(place)
        if not (r.min[0] <= x <= r.max[0] and r.min[1] <= y <= r.max[1]):
            problems.append(f"the robot should be in {place}")
    elif not stands_at(geo, robot, place):
        problems.append(f"the robot should stand at {place}")
    return problems


# ---------------------------------------------------------------------------- one call

def execute_grounded(world: HouseholdWorld, state: WorldState, plan: Sequence[str],
                     seed: int = 0, config: MotionConfig | None = None,
                     render_size: int | tuple[int, int] | None = None,
                     stop_on_failure: bool = True, client=None, gui: bool = False,
                     observer: Callable[[GroundedExecutor, str], None] | None = None,
                     progress: Callable[[int, int], None] | None = None,
                     retries: int = 1) -> GroundedRun:
    """Carry out ``plan`` from ``state`` in a fresh scene; see the module docstring.

    ``render_size`` (pixels, an int or (width, height)) adds an egocentric RGB-D frame after
    every step; ``observer(executor, kind)`` is called after every waypoint (for videos);
    ``progress(done, total)`` after every step. An action whose sampling failed
    (``RETRY_KINDS``) is planned again from the same state up to ``retries`` times with fresh
    samples, as the grounded expert retries before it replans: a failure moves nothing, so
    a retry is the same action, not a new plan (``GroundedStep.tries`` counts them).
    """
    t0 = time.perf_counter()
    executor = GroundedExecutor(world, state, seed=seed, config=config, client=client, gui=gui,
                                render_size=render_size, observer=observer)
    try:
        steps: list[GroundedStep] = []
        for k, action in enumerate(plan):
            step, after = executor.step(state, action, upcoming=plan[k + 1:])
            spent, reasons = step.planning_time, list(step.reasons)
            while not step.ok and step.kind in RETRY_KINDS and step.tries <= retries:
                tries = step.tries + 1
                step, after = executor.step(state, action, upcoming=plan[k + 1:], retry=True)
                step.tries, spent = tries, spent + step.planning_time
                step.planning_time = spent
                reasons += [r for r in step.reasons if r not in reasons]
                if not step.ok:
                    step.reasons = [step.reason, *(r for r in reasons if r != step.reason)]
            state = after
            steps.append(step)
            if progress is not None:
                progress(k + 1, len(plan))
            if not step.ok and stop_on_failure:
                break
        return GroundedRun(steps, state, time.perf_counter() - t0)
    finally:
        executor.close()
