"""The mobile manipulator: a holonomic base with a lifting torso and two Franka Panda arms.

The household domain has two hands (``right`` and ``left``), so the robot has two 7-DoF Pandas
with their parallel grippers (the URDF that ships with ``pybullet_data``), mounted side by side
on a shoulder plate that a prismatic torso lifts between ``LIFT_RANGE``. The base moves in
SE(2) by being reset (holonomic, kinematic): motion planning decides where it may go.

Two kinematic models of each arm exist, and a test keeps them equal:
- PyBullet's, for inverse kinematics (``calculateInverseKinematics`` with a null space) and for
  the pictures;
- a numpy forward-kinematics chain (``ArmChain``) read off the URDF at load time, with the
  convex hull of each link's collision mesh as an FCL object. Collision checking runs on this
  one: it costs tens of microseconds and never touches the physics client.

Self-collision filtering: pairs of arm links that touch in every sampled configuration (the
adjacent ones) or never do are not checked; the rest are (``ArmChain.self_pairs``). The pairs
are a property of the robot model, not of a run: ``cached_self_pairs`` samples them once per
process and model (URDF path and file stamp, seed, sample count). A held item
is carried kinematically: its pose is the gripper's pose times the inverse grasp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import fcl
import numpy as np
import pybullet as pb
import pybullet_data
import trimesh
from pybullet_utils.bullet_client import BulletClient

from symplan.geometry import collision as col
from symplan.geometry import transforms as tf
from symplan.geometry.client import connect
from symplan.geometry.shapes import Grasp, ItemShape

HANDS = ("right", "left")
CHASSIS = (0.56, 0.56, 0.12)  # x (forward), y, z of the base box (a low base: low shelves)
CHASSIS_Z = 0.02  # ground clearance
COLUMN = (0.14, 0.20)
COLUMN_X = -0.02
PLATE = (0.36, 0.56, 0.04)
PLATE_X = 0.12
# The body's solids (collision boxes, extents in metres), posed by ``body_poses``; the column
# box is a metre tall, whatever the lift.
BODY_EXTENTS = {"chassis": CHASSIS, "column": (COLUMN[0], COLUMN[1], 1.0), "plate": PLATE}
MOUNT_Y = 0.17  # arms at y = +-MOUNT_Y (right arm on -y)
MOUNT_X = 0.18
LIFT_RANGE = (0.0, 0.90)  # plate bottom above the chassis top: shoulders 0.51-1.41 m up
TRAVEL_LIFT = 0.40
ARM_JOINTS = 7
GRASP_LINK = 11  # panda_grasptarget
HAND_LINK = 8
FINGERS = (9, 10)
FINGER_OPEN = 0.04
# Arms folded back over the plate, inside the chassis outline: the pose for driving around.
TUCK = (0.0, -1.8, 0.0, -2.67, 0.0, 0.8, 0.785)
# Reaching forward, elbow up: where IK restarts begin (the Panda's usual "ready" posture).
READY = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)
BODY_COLOR = (0.3, 0.32, 0.36, 1.0)
IK_TOLERANCE = (0.004, 0.03)  # metres, radians an IK solution may miss its target by


@dataclass
class ArmChain:
    """Forward kinematics and FCL geometry of one Panda, in the arm's base (mount) frame."""

    fixed: list[np.ndarray]  # joint j: parent link frame -> child frame at q_j = 0
    after7: dict[int, np.ndarray]  # link7 frame -> hand (8), grasp target (11)
    hulls: dict[int, np.ndarray]  # link -> collision mesh vertices in the link frame
    shapes: dict[int, tuple[LinkShape, ...]]  # one or two primitives per link
    lower: np.ndarray
    upper: np.ndarray
    self_pairs: list[tuple[int, int]] = field(default_factory=list)
    _faces: dict = field(default_factory=dict, repr=False)

    def link_frames(self, q) -> dict[int, np.ndarray]:
        """Frames of links 0..6 (panda_link1..7), 8 (hand) and 11 (grasp target); -1 the base."""
        frames = {-1: np.eye(4)}
        t = np.eye(4)
        for j in range(ARM_JOINTS):
            c, s = math.cos(q[j]), math.sin(q[j])
            rz = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
            t = t @ self.fixed[j] @ rz
            frames[j] = t
        for link, off in self.after7.items():
            frames[link] = t @ off
        return frames

    def hull_faces(self, link: int) -> tuple[np.ndarray, np.ndarray]:
        """(vertices, faces) of the link's exact convex hull (computed once)."""
        if link not in self._faces:
            hull = trimesh.convex.convex_hull(self.hulls[link])
            self._faces[link] = (np.asarray(hull.vertices), np.asarray(hull.faces))
        return self._faces[link]

    def link_frames_batch(self, qs: np.ndarray) -> dict[int, np.ndarray]:
        """``link_frames`` for n configurations at once: link -> (n, 4, 4)."""
        n = len(qs)
        c, s = np.cos(qs), np.sin(qs)
        rz = np.zeros((n, ARM_JOINTS, 4, 4))
        rz[:, :, 0, 0], rz[:, :, 0, 1], rz[:, :, 1, 0], rz[:, :, 1, 1] = c, -s, s, c
        rz[:, :, 2, 2] = rz[:, :, 3, 3] = 1.0
        steps = self._fixed_stack @ rz  # (n, 7, 4, 4): parent -> child for each joint
        frames = {-1: np.broadcast_to(np.eye(4), (n, 4, 4))}
        t = steps[:, 0]
        frames[0] = t
        for j in range(1, ARM_JOINTS):
            t = t @ steps[:, j]
            frames[j] = t
        for link, off in self.after7.items():
            frames[link] = t @ off
        return frames

    @property
    def _fixed_stack(self) -> np.ndarray:
        if "fixed" not in self._faces:
            self._faces["fixed"] = np.stack(self.fixed)
        return self._faces["fixed"]


def load_chain(client: BulletClient, body: int) -> ArmChain:
    """Read the kinematic chain and collision hulls of a Panda loaded at the origin."""
    for j in range(ARM_JOINTS):
        client.resetJointState(body, j, 0.0)
    base_inertial = client.getDynamicsInfo(body, -1)[3:5]
    base_link = tf.invert(tf.from_pos_quat(*base_inertial)) @ tf.from_pos_quat(
        *client.getBasePositionAndOrientation(body))  # == identity at the origin

    def link_frame(j: int) -> np.ndarray:
        st = client.getLinkState(body, j, computeForwardKinematics=True)
        return tf.from_pos_quat(st[4], st[5])

    frames = {-1: base_link}
    frames.update({j: link_frame(j) for j in range(client.getNumJoints(body))})
    fixed = [tf.invert(frames[j - 1]) @ frames[j] for j in range(ARM_JOINTS)]
    after7 = {HAND_LINK: tf.invert(frames[6]) @ frames[HAND_LINK],
              GRASP_LINK: tf.invert(frames[6]) @ frames[GRASP_LINK]}
    hulls: dict[int, np.ndarray] = {}
    shapes: dict[int, tuple[LinkShape, ...]] = {}
    for link in [-1, *range(ARM_JOINTS), HAND_LINK]:
        points = _collision_points(client, body, link)
        fingers = np.zeros((0, 3))
        if link == HAND_LINK:
            # The hand's hull includes the open fingers: the gap between them is where a grasped
            # item goes, so nothing else may be there anyway.
            to_hand = tf.invert(frames[HAND_LINK])
            for finger in FINGERS:
                client.resetJointState(body, finger, FINGER_OPEN)
                f = link_frame(finger)
                pts = _collision_points(client, body, finger)
                fingers = np.vstack([fingers, (to_hand @ f @ _homog(pts).T).T[:, :3]])
        hull = np.vstack([points, fingers])
        hulls[link] = np.asarray(trimesh.convex.convex_hull(hull).vertices)
        if link == HAND_LINK:
            # The palm and the open fingers apart: one box around both would be as wide as the
            # palm (21 cm) down to the fingertips, and a hand holding a plate's rim or a low
            # item would always hit the shelf 10 cm below the fingers.
            palm = np.asarray(trimesh.convex.convex_hull(points).vertices)
            finger_hull = np.asarray(trimesh.convex.convex_hull(fingers).vertices)
            shapes[link] = (fit_link_shape(palm), fit_link_shape(finger_hull))
        else:
            shapes[link] = fit_link_shapes(hulls[link])
    lower = np.array([client.getJointInfo(body, j)[8] for j in range(ARM_JOINTS)])
    upper = np.array([client.getJointInfo(body, j)[9] for j in range(ARM_JOINTS)])
    return ArmChain(fixed, after7, hulls, shapes, lower, upper)


@dataclass(frozen=True)
class LinkShape:
    """A primitive that contains a link's collision mesh: FCL tests capsules and boxes against
    the scene's boxes in a few microseconds, ten times faster than a mesh's convex hull."""

    kind: str  # "capsule" (dims: radius, length) or "box" (dims: full extents)
    dims: tuple[float, ...]
    local: np.ndarray  # pose in the link frame; the capsule's axis is its z

    def geometry(self) -> fcl.CollisionGeometry:
        if self.kind == "capsule":
            return fcl.Capsule(*self.dims)
        return fcl.Box(*self.dims)

    def extreme_points(self, to_frame: np.ndarray) -> np.ndarray:
        """Points whose axis-aligned box in ``to_frame`` coordinates is the shape's (exact for
        both kinds); ``to_frame`` maps link coordinates into that frame."""
        t = to_frame @ self.local
        if self.kind == "capsule":
            r, length = self.dims
            ends = (t @ np.array([[0, 0, -length / 2, 1.0], [0, 0, length / 2, 1.0]]).T).T[:, :3]
            offsets = np.vstack([np.eye(3) * r, -np.eye(3) * r])
            return (ends[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
        c = np.array([[sx * self.dims[0] / 2, sy * self.dims[1] / 2, sz * self.dims[2] / 2, 1.0]
                      for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return (t @ c.T).T[:, :3]

    def volume(self) -> float:
        if self.kind == "capsule":
            r, length = self.dims
            return math.pi * r * r * length + 4 / 3 * math.pi * r ** 3
        return float(np.prod(self.dims))


def fit_link_shapes(points: np.ndarray, pad: float = 0.004) -> tuple[LinkShape, ...]:
    """One primitive around the points, or two (the points split at the middle of their
    principal axis, each half fitted) when that wastes much less space: a Panda forearm
    is thick at the elbow and thin at the wrist."""
    one = fit_link_shape(points, pad)
    center = points.mean(axis=0)
    _, _, axes = np.linalg.svd(points - center, full_matrices=False)
    t = (points - center) @ axes[0]
    halves = [points[t <= 0], points[t >= 0]]
    if min(len(h) for h in halves) < 4:
        return (one,)
    two = tuple(fit_link_shape(h, pad) for h in halves)
    if sum(s.volume() for s in two) < 0.7 * one.volume():
        return two
    return (one,)


def fit_link_shape(points: np.ndarray, pad: float = 0.004) -> LinkShape:
    """The smallest of the enclosing boxes and capsules along the link frame's axes and along
    the points' principal axes, grown by ``pad``."""
    center = points.mean(axis=0)
    _, _, axes = np.linalg.svd(points - center, full_matrices=False)
    pca = axes.T if np.linalg.det(axes.T) > 0 else axes.T * [1, 1, -1]
    best: LinkShape | None = None
    for rotation in (np.eye(3), pca):
        local = points @ rotation  # coordinates along the candidate axes
        lo, hi = local.min(axis=0), local.max(axis=0)
        frame = tf.make(rotation)
        shapes = [LinkShape("box", tuple(float(v) for v in (hi - lo + 2 * pad)),
                            frame @ tf.translation(*((lo + hi) / 2)))]
        for axis in range(3):
            shapes.append(_capsule_along(local, axis, frame, pad))
        for shape in shapes:
            if best is None or shape.volume() < best.volume():
                best = shape
    return best


def _capsule_along(local: np.ndarray, axis: int, frame: np.ndarray, pad: float) -> LinkShape:
    """The capsule around ``local`` points whose axis is coordinate ``axis`` of ``frame``."""
    others = [k for k in range(3) if k != axis]
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = (lo[others] + hi[others]) / 2
    radial = np.linalg.norm(local[:, others] - mid, axis=1)
    r = float(radial.max())
    t = local[:, axis]
    reach = np.sqrt(np.maximum(0.0, r * r - radial ** 2))
    a, b = float((t + reach).min()), float((t - reach).max())
    if a > b:
        a = b = (a + b) / 2
    center = np.zeros(3)
    center[axis] = (a + b) / 2
    center[others] = mid
    # A rotation taking the capsule's z onto the chosen axis.
    z = np.zeros(3)
    z[axis] = 1.0
    x = np.zeros(3)
    x[others[0]] = 1.0
    y = np.cross(z, x)
    rot = np.stack([x, y, z], axis=1)
    return LinkShape("capsule", (r + pad, b - a), frame @ tf.make(rot, center))


def _homog(points: np.ndarray) -> np.ndarray:
    return np.hstack([points, np.ones((len(points), 1))])


def _collision_points(client: BulletClient, body: int, link: int) -> np.ndarray:
    """Collision mesh vertices of ``link`` in its URDF link frame."""
    data = client.getCollisionShapeData(body, link)[0]
    mesh = trimesh.load(data[4].decode(), force="mesh")
    local = tf.from_pos_quat(data[5], data[6])
    if link == -1:
        inertial = tf.from_pos_quat(*client.getDynamicsInfo(body, -1)[3:5])
    else:
        st = client.getLinkState(body, link)
        inertial = tf.from_pos_quat(st[2], st[3])
    t = inertial @ local
    return (t @ _homog(np.asarray(mesh.vertices)).T).T[:, :3]


def compute_self_pairs(chain: ArmChain, rng: np.random.Generator, samples: int = 300
                       ) -> list[tuple[int, int]]:
    """Link pairs worth checking for self-collision.

    Sampled with the exact convex hulls (as MoveIt's setup assistant does): pairs that touch in
    nearly every sample are neighbours by construction, pairs that never touch need no test.
    Links at most two joints apart are left out too: the Panda's joint limits keep them apart,
    and the capsules and boxes the checker uses are fatter than the links.
    """
    links = [-1, *range(ARM_JOINTS), HAND_LINK]
    objs = {}
    for k in links:
        objs[k] = fcl.CollisionObject(col.convex(*chain.hull_faces(k)), fcl.Transform())
    index = {k: i for i, k in enumerate(links)}
    counts = {(a, b): 0 for i, a in enumerate(links) for b in links[i + 1:]
              if index[b] - index[a] > 2}
    for _ in range(samples):
        q = rng.uniform(chain.lower, chain.upper)
        frames = chain.link_frames(q)
        for k, o in objs.items():
            col.set_pose(o, frames[k])
        for a, b in counts:
            if fcl.collide(objs[a], objs[b], fcl.CollisionRequest(), fcl.CollisionResult()):
                counts[(a, b)] += 1
    return [pair for pair, n in counts.items() if 0 < n < 0.9 * samples]


PANDA_URDF = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
SELF_PAIR_SEED = 0
SELF_PAIR_SAMPLES = 300


def _model_key(urdf: Path) -> tuple[str, int, int, int, int]:
    """What the self-collision pairs depend on: the model file (path, size, modification
    time: an edited URDF gets new pairs), the sampling seed and the sample count."""
    st = urdf.stat()
    return str(urdf), st.st_size, st.st_mtime_ns, SELF_PAIR_SEED, SELF_PAIR_SAMPLES


@lru_cache(maxsize=8)
def cached_self_pairs(urdf: str, size: int, mtime_ns: int, seed: int, samples: int
                      ) -> tuple[tuple[int, int], ...]:
    """``compute_self_pairs`` of the arm in ``urdf``, once per process and model: every
    grounded run builds a robot, and the pairs depend on the model only. Pure in its (immutable)
    arguments; it loads the arm in a private DIRECT client that it closes again, so no
    physics client is shared or kept. ``size`` and ``mtime_ns`` only key the cache."""
    del size, mtime_ns
    client = connect()
    try:
        body = client.loadURDF(urdf, useFixedBase=True)
        chain = load_chain(client, body)
        return tuple(compute_self_pairs(chain, np.random.default_rng(seed), samples))
    finally:
        client.disconnect()


def _dls(chain: ArmChain, q: np.ndarray, goal: np.ndarray, lower: np.ndarray,
         upper: np.ndarray, tolerance: tuple[float, float], iterations: int,
         want: int) -> np.ndarray:
    """Damped least squares from every row of ``q`` at once; the rows that converged (rows
    leave the batch as they converge; it stops once ``want`` have)."""
    gp, gr = goal[:3, 3], goal[:3, :3]
    eye = np.eye(6)
    found: list[np.ndarray] = []
    for _ in range(iterations):
        frames = chain.link_frames_batch(q)
        end = frames[GRASP_LINK]
        ep = gp - end[:, :3, 3]
        rerr = gr @ end[:, :3, :3].transpose(0, 2, 1)  # R_goal R_end^T
        ew = 0.5 * np.stack([rerr[:, 2, 1] - rerr[:, 1, 2], rerr[:, 0, 2] - rerr[:, 2, 0],
                             rerr[:, 1, 0] - rerr[:, 0, 1]], axis=1)
        # sin(angle) * axis is small near a half turn too: such rows are not converged.
        flipped = np.trace(rerr, axis1=1, axis2=2) < 0.0
        done = ((np.einsum("ij,ij->i", ep, ep) <= tolerance[0] ** 2)
                & (np.einsum("ij,ij->i", ew, ew) <= tolerance[1] ** 2) & ~flipped)
        if done.any():
            found.append(q[done])
            if sum(len(f) for f in found) >= want or done.all():
                break
            keep = ~done
            q, frames, end, ep, ew, flipped, rerr = (
                q[keep], {k: v[keep] for k, v in frames.items()}, end[keep], ep[keep],
                ew[keep], flipped[keep], rerr[keep])
        # Away from a half turn, push along the axis that lines the x axes up.
        ew = np.where(flipped[:, None], ew + _cross(end[:, :3, 0], gr[None, :, 0]), ew)
        z = np.stack([frames[j][:, :3, 2] for j in range(ARM_JOINTS)], axis=1)  # (n, 7, 3)
        p = np.stack([frames[j][:, :3, 3] for j in range(ARM_JOINTS)], axis=1)
        jac = np.concatenate([_cross(z, end[:, None, :3, 3] - p), z], axis=2)  # (n, 7, 6)
        err = np.concatenate([ep, ew], axis=1)
        dq = _dls_step(jac, err, eye)
        # Joints pinned at a limit and pushed past it: solve again without them.
        pinned = ((q <= lower + 1e-6) & (dq < 0)) | ((q >= upper - 1e-6) & (dq > 0))
        if pinned.any():
            dq = _dls_step(jac * ~pinned[:, :, None], err, eye)
        big = np.max(np.abs(dq), axis=1, keepdims=True)
        dq *= np.minimum(1.0, 0.4 / np.maximum(big, 1e-12))
        q = np.clip(q + dq, lower, upper)
    return np.concatenate(found) if found else np.zeros((0, ARM_JOINTS))


def _dls_step(jac: np.ndarray, err: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """J^T (J J^T + damping^2 I)^-1 err for every row (``jac`` is (n, 7, 6), J transposed).
    The damping shrinks with the error: robust far away, Gauss-Newton fast near the goal."""
    damping = 0.03 * np.clip(np.linalg.norm(err, axis=1) * 10.0, 0.03, 1.0)
    jjt = jac.transpose(0, 2, 1) @ jac + (damping ** 2)[:, None, None] * eye
    return (jac @ np.linalg.solve(jjt, err[:, :, None]))[:, :, 0]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross costs far more on small arrays)."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


@dataclass
class Held:
    item: str
    shape: ItemShape
    grasp: Grasp

    @property
    def grasp_T_item(self) -> np.ndarray:
        return tf.invert(self.grasp.item_T_grasp)


class Arm:
    """One Panda: its PyBullet body, its numpy chain, its FCL link objects and what it holds."""

    def __init__(self, client: BulletClient, side: str, chain: ArmChain) -> None:
        self.client = client
        self.side = side
        self.chain = chain
        path = str(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf")
        self.body = client.loadURDF(path, useFixedBase=True,
                                    flags=pb.URDF_ENABLE_CACHED_GRAPHICS_SHAPES)
        self.base_inertial = tf.from_pos_quat(*client.getDynamicsInfo(self.body, -1)[3:5])
        self.q = np.array(TUCK)
        self.mount = np.eye(4)  # world pose of the arm's base frame
        self.fingers = FINGER_OPEN
        self.held: Held | None = None
        # FCL objects per link, world poses kept current by ``update_objects``.
        self.link_ids = [-1, *range(ARM_JOINTS), HAND_LINK]
        self.objects = {k: [fcl.CollisionObject(shape.geometry(), fcl.Transform())
                            for shape in chain.shapes[k]] for k in self.link_ids}
        self.held_objects: list[fcl.CollisionObject] = []
        # Massless links: the arm is kinematic, so physics steps (stability checks) never
        # make it sag; it moves only when ``sync`` resets its joints.
        for j in range(-1, client.getNumJoints(self.body)):
            client.changeDynamics(self.body, j, mass=0.0)

    # ------------------------------------------------------------ kinematics
    def frames(self, q=None) -> dict[int, np.ndarray]:
        """World frames of the links for joint values ``q`` (default: the current ones)."""
        local = self.chain.link_frames(self.q if q is None else q)
        return {k: self.mount @ v for k, v in local.items()}

    def grasp_pose(self, q=None) -> np.ndarray:
        return self.mount @ self.chain.link_frames(self.q if q is None else q)[GRASP_LINK]

    def place_objects(self, q) -> None:
        """Move this arm's FCL objects (and the held item's) to configuration ``q``."""
        frames = self.chain.link_frames(q)
        m = self.mount
        for k, objs in self.objects.items():
            for obj, shape in zip(objs, self.chain.shapes[k], strict=True):
                col.set_pose(obj, m @ frames[k] @ shape.local)
        if self.held is not None:
            item_pose = m @ frames[GRASP_LINK] @ self.held.grasp_T_item
            for obj, part in zip(self.held_objects, self.held.shape.parts, strict=True):
                col.set_pose(obj, item_pose @ part.matrix)

    def held_item_pose(self, q=None) -> np.ndarray | None:
        if self.held is None:
            return None
        return self.grasp_pose(q) @ self.held.grasp_T_item

    def all_objects(self) -> list[fcl.CollisionObject]:
        """The link objects (and the held item's), placed by the last ``place_objects``."""
        return [o for objs in self.objects.values() for o in objs] + list(self.held_objects)

    def within_limits(self, q) -> bool:
        q = np.asarray(q)
        return bool(np.all(q >= self.chain.lower - 1e-9) and np.all(q <= self.chain.upper + 1e-9))

    # ------------------------------------------------------------- PyBullet
    def sync(self) -> None:
        """Show the current configuration in PyBullet (joints, fingers, held item)."""
        c = self.client
        pos, quat = tf.to_pos_quat(self.mount @ self.base_inertial)
        c.resetBasePositionAndOrientation(self.body, pos, quat)
        for j in range(ARM_JOINTS):
            c.resetJointState(self.body, j, float(self.q[j]))
        for f in FINGERS:
            c.resetJointState(self.body, f, self.fingers)

    def ik(self, target: np.ndarray, rng: np.random.Generator, restarts: int = 6,
           tolerance: tuple[float, float] = IK_TOLERANCE, seed_q=None) -> np.ndarray | None:
        """Joint values putting the grasp frame at ``target`` (world), or None: the best of
        a few ``ik_solutions`` (the one nearest the seed when a seed is given)."""
        sols = self.ik_solutions(target, rng, seeds=max(8, 3 * restarts), seed_q=seed_q,
                                 tolerance=tolerance, want=3)
        return sols[0] if sols else None

    def _ik_pybullet(self, target: np.ndarray, starts: np.ndarray,
                     tolerance: tuple[float, float]) -> np.ndarray | None:
        """PyBullet's damped least squares (joint limits as null space) from ``starts``,
        accepted when the numpy chain confirms it within ``tolerance``."""
        c = self.client
        pos, quat = tf.to_pos_quat(target)
        lower, upper = self.chain.lower, self.chain.upper
        ranges = upper - lower
        found = None
        for start in starts:
            for j in range(ARM_JOINTS):
                c.resetJointState(self.body, j, float(start[j]))
            sol = c.calculateInverseKinematics(
                self.body, GRASP_LINK, pos, quat, lowerLimits=list(lower) + [0, 0],
                upperLimits=list(upper) + [0.04, 0.04], jointRanges=list(ranges) + [0.04, 0.04],
                restPoses=list(start) + [self.fingers] * 2, maxNumIterations=200,
                residualThreshold=1e-5)
            q = np.clip(np.array(sol[:ARM_JOINTS]), lower, upper)
            reached = self.grasp_pose(q)
            if float(np.linalg.norm(reached[:3, 3] - target[:3, 3])) <= tolerance[0] and \
                    tf.rotation_angle(reached[:3, :3].T @ target[:3, :3]) <= tolerance[1]:
                found = q
                break
        self.sync()
        return found

    def ik_solutions(self, target: np.ndarray, rng: np.random.Generator, seeds: int = 24,
                     seed_q=None, tolerance: tuple[float, float] = IK_TOLERANCE,
                     iterations: int = 60, want: int = 8) -> list[np.ndarray]:
        """Distinct joint values putting the grasp frame at ``target`` (world).

        Damped least squares on the numpy chain, run from ``seeds`` starts at once (one batch
        of forward kinematics per iteration, stopping once ``want`` have converged): the
        seed (or the current q), the reaching
        posture ``READY``, then starts near ``READY`` and anywhere in the joint limits (drawn
        from ``rng``). Many starts matter more than a clever solver: reaches into a shelf have
        few solutions, in small pockets of the joint space. Solutions are ordered by distance
        to the seed when there is one (consecutive poses of a straight move stay close),
        else by how far they keep from the joint limits.
        """
        chain = self.chain
        lower, upper = chain.lower, chain.upper
        ranges = upper - lower
        goal = tf.invert(self.mount) @ target
        first = np.array(seed_q if seed_q is not None else self.q, float)
        n_near = (seeds - 2) // 2
        starts = [np.clip(first, lower, upper)[None], np.array(READY)[None],
                  np.clip(np.array(READY) + rng.normal(0.0, 0.6, (n_near, ARM_JOINTS)),
                          lower, upper),
                  rng.uniform(lower + 0.05 * ranges, upper - 0.05 * ranges,
                              (seeds - 2 - n_near, ARM_JOINTS))]
        q = np.concatenate(starts)
        solved = _dls(chain, q, goal, lower, upper, tolerance, iterations, want)
        # PyBullet's solver too, from the seed and from READY: with the start as its rest
        # pose it keeps the elbow where the start has it (the posture a reach into a shelf
        # wants), and it does not stall where the batch can (near interior singularities).
        bullet = self._ik_pybullet(target, q[:2], tolerance)
        if bullet is not None:
            solved = np.concatenate([bullet[None], solved])
        if not len(solved):
            return []
        if seed_q is not None:
            order = np.argsort(np.max(np.abs(solved - first), axis=1), kind="stable")
        elif bullet is not None:
            order = np.arange(len(solved))  # PyBullet's first, then as the batch found them
        else:
            margin = np.minimum(solved - lower, upper - solved) / ranges
            order = np.argsort(-margin.min(axis=1))
        out: list[np.ndarray] = []
        for k in order:
            if all(float(np.max(np.abs(solved[k] - o))) > 0.1 for o in out):
                out.append(solved[k])
        return out


class MobileManipulator:
    """Base pose (x, y, yaw), torso lift, two arms. Mutating methods keep PyBullet in step."""

    def __init__(self, client: BulletClient, rng: np.random.Generator | None = None) -> None:
        """``rng``: draw the self-collision pairs afresh from it; without one (the usual case)
        they come from ``cached_self_pairs``, sampled once per process with seed 0."""
        self.client = client
        probe = client.loadURDF(str(PANDA_URDF), useFixedBase=True)
        chain = load_chain(client, probe)
        if rng is None:
            chain.self_pairs = list(cached_self_pairs(*_model_key(PANDA_URDF)))
        else:
            chain.self_pairs = compute_self_pairs(chain, rng)
        client.removeBody(probe)
        self.chain = chain
        self.arms = {side: Arm(client, side, chain) for side in HANDS}
        self.base = np.array([0.0, 0.0, 0.0])
        self.lift = TRAVEL_LIFT
        self.body = self._make_body()
        self.body_objects = {name: fcl.CollisionObject(fcl.Box(*ext), fcl.Transform())
                             for name, ext in BODY_EXTENTS.items()}
        self.set_base(0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ frames
    def base_pose(self, base=None) -> np.ndarray:
        x, y, yaw = self.base if base is None else base
        return tf.planar(x, y, yaw)

    def plate_z(self, lift: float | None = None) -> float:
        return CHASSIS_Z + CHASSIS[2] + (self.lift if lift is None else lift)

    def mount_pose(self, side: str, base=None, lift: float | None = None) -> np.ndarray:
        y = -MOUNT_Y if side == "right" else MOUNT_Y
        return self.base_pose(base) @ tf.translation(
            MOUNT_X, y, self.plate_z(lift) + PLATE[2])

    def body_poses(self, base=None, lift: float | None = None) -> dict[str, np.ndarray]:
        """World poses of chassis, column and plate (the column box is 1 m tall, scaled by
        its placement: it reaches from the chassis top to the plate)."""
        b = self.base_pose(base)
        plate = self.plate_z(lift)
        return {
            "chassis": b @ tf.translation(0, 0, CHASSIS_Z + CHASSIS[2] / 2),
            "column": b @ tf.translation(COLUMN_X, 0, plate - 0.5),
            "plate": b @ tf.translation(PLATE_X, 0, plate + PLATE[2] / 2),
        }

    def body_extents(self) -> dict[str, tuple[float, float, float]]:
        return {"chassis": CHASSIS, "plate": PLATE, "column": (COLUMN[0], COLUMN[1], 1.0)}

    # ---------------------------------------------------------------- mutation
    def set_base(self, x: float, y: float, yaw: float) -> None:
        self.base = np.array([x, y, yaw], float)
        self._update_mounts()

    def set_lift(self, lift: float) -> None:
        self.lift = float(np.clip(lift, *LIFT_RANGE))
        self._update_mounts()

    def set_arm(self, side: str, q) -> None:
        arm = self.arms[side]
        arm.q = np.array(q, float)
        arm.sync()

    def _update_mounts(self) -> None:
        for side, arm in self.arms.items():
            arm.mount = self.mount_pose(side)
            arm.sync()
        pos, quat = tf.to_pos_quat(self.base_pose())
        self.client.resetBasePositionAndOrientation(self.body, pos, quat)
        self.client.resetJointState(self.body, 0, self.lift)
        for name, pose in self.body_poses().items():
            col.set_pose(self.body_objects[name], pose)

    def attach(self, side: str, item: str, shape: ItemShape, grasp: Grasp) -> None:
        arm = self.arms[side]
        arm.held = Held(item, shape, grasp)
        arm.held_objects = [fcl.CollisionObject(col.geometry(p), fcl.Transform())
                            for p in shape.parts]
        arm.fingers = min(FINGER_OPEN, grasp.width / 2)
        arm.sync()

    def detach(self, side: str) -> Held | None:
        arm = self.arms[side]
        held, arm.held, arm.held_objects = arm.held, None, []
        arm.fingers = FINGER_OPEN
        arm.sync()
        return held

    def holding(self) -> dict[str, str]:
        return {side: arm.held.item for side, arm in self.arms.items() if arm.held is not None}

    # ---------------------------------------------------------------- geometry
    def travel_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(extents, centre) in the base frame of a box around the whole robot as it stands
        now (arms and held items included, from the floor up): what the base planner moves."""
        inv = tf.invert(self.base_pose())
        points = []
        for name, pose in self.body_poses().items():
            ext = BODY_EXTENTS[name]
            corners = np.array([[sx * ext[0] / 2, sy * ext[1] / 2, sz * ext[2] / 2, 1]
                                for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            points.append((inv @ pose @ corners.T).T[:, :3])
        for arm in self.arms.values():
            frames = arm.frames()
            for k in arm.link_ids:
                for shape in self.chain.shapes[k]:
                    points.append(shape.extreme_points(inv @ frames[k]))
            if arm.held is not None:
                item_pose = arm.held_item_pose()
                for part in arm.held.shape.parts:
                    h = part.half_extents()
                    c = np.array([[sx * h[0], sy * h[1], sz * h[2], 1.0] for sx in (-1, 1)
                                  for sy in (-1, 1) for sz in (-1, 1)])
                    points.append((inv @ item_pose @ part.matrix @ c.T).T[:, :3])
        pts = np.vstack(points)
        lo = pts.min(axis=0)
        hi = pts.max(axis=0)
        lo[2] = max(lo[2], CHASSIS_Z / 2)
        pad = 0.01
        return hi - lo + 2 * pad, (hi + lo) / 2

    def _make_body(self) -> int:
        """Chassis (the base) and the shoulder plate with its column on a prismatic joint."""
        c = self.client
        half = [v / 2 for v in CHASSIS]
        at = [0, 0, CHASSIS_Z + CHASSIS[2] / 2]
        chassis = c.createCollisionShape(pb.GEOM_BOX, halfExtents=half, collisionFramePosition=at)
        chassis_vis = c.createVisualShape(pb.GEOM_BOX, halfExtents=half, visualFramePosition=at,
                                          rgbaColor=BODY_COLOR)
        plate_vis = c.createVisualShapeArray(
            [pb.GEOM_BOX, pb.GEOM_BOX],
            halfExtents=[[v / 2 for v in PLATE], [COLUMN[0] / 2, COLUMN[1] / 2, 0.5]],
            visualFramePositions=[[0, 0, PLATE[2] / 2], [COLUMN_X - PLATE_X, 0, -0.5]])
        return c.createMultiBody(
            0, chassis, chassis_vis, basePosition=[0, 0, 0],
            linkMasses=[0.0], linkCollisionShapeIndices=[-1], linkVisualShapeIndices=[plate_vis],
            linkPositions=[[PLATE_X, 0, CHASSIS_Z + CHASSIS[2]]], linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0], linkJointTypes=[pb.JOINT_PRISMATIC], linkJointAxis=[[0, 0, 1]])
