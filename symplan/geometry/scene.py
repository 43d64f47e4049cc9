"""The PyBullet world of a household scene, with a matching FCL broadphase.

``build_scene(scene, state)`` turns a layout (``symplan.world.Scene``) and a world state into
solids: a floor, walls with doorways, every piece of furniture with its interior and doors
(``furniture.py``), and every item of the state where the state says it is (on the symbolic
slot's level; inside a container where a hand keeps a lane to it, ``find_spot``).
The PyBullet client is an object the caller may pass (``pybullet_utils.bullet_client``), so
several worlds can live in one process; the scene owns and closes a client it made itself.

Each solid also exists as FCL collision objects in ``GeometricScene.manager``, kept in step with
PyBullet by every method that moves something (doors, items). The FCL side is what collision
checking and motion planning use; PyBullet is for physics (stability checks), inverse
kinematics and pictures.

Walls: an exterior wall stands outside its room, an interior wall is centred on the shared
edge. A piece flush against an interior wall loses the few centimetres that are inside the wall
(``fitted_piece``), the only place the geometry departs from the layout file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from symplan.errors import SymplanError
from symplan.geometry import collision as col
from symplan.geometry import transforms as tf
from symplan.geometry.client import connect
from symplan.geometry.furniture import (
    DOOR,
    INSET,
    STILE,
    STRIP,
    FurnitureModel,
    Region,
    furniture_model,
)
from symplan.geometry.shapes import (
    DISH_SEGMENTS,
    Grasp,
    ItemShape,
    Part,
    item_shape,
    visual_arrays,
)
from symplan.world.placement import slot_position
from symplan.world.scene import WALL, Furniture, Scene
from symplan.world.state import WorldState

WALL_THICKNESS = 0.06
MAX_NUDGE = 0.12  # at most this much of a piece may be inside a wall
STACK_HEIGHT = 0.3  # an item this far above a surface (on a stack) still counts as on it
GAP = 0.001  # items float this much above their support (FCL counts touching as contact)
WALL_COLOR = (0.9, 0.88, 0.83, 1.0)
FLOOR_COLOR = (0.78, 0.74, 0.68, 1.0)
FRICTION = 0.9


class GeometryError(SymplanError):
    """A scene or state that cannot be made solid (an item that fits nowhere, a bad layout)."""


@dataclass
class Leaves:
    """The PyBullet joints of one piece's door leaves and each leaf's opening angle: a leaf
    swings open as far as its hinge and the things beside the piece let it, so the two
    leaves of a double door can stand at different angles."""

    joints: list[int]
    angles: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.angles:
            self.angles = [0.0] * len(self.joints)

    @property
    def angle(self) -> float:
        """How far the piece is open: its widest leaf's angle."""
        return max(self.angles)


def per_leaf(angle: float | Sequence[float], count: int) -> list[float]:
    """Leaf angles from one angle for all ``count`` leaves, or from one per leaf."""
    return [float(angle)] * count if np.ndim(angle) == 0 else [float(a) for a in angle]


@dataclass
class GeometricScene:
    scene: Scene
    client: BulletClient
    owns_client: bool
    models: dict[str, FurnitureModel]
    frames: dict[str, np.ndarray]  # furniture id -> world pose of its frame (after nudging)
    bodies: dict[str, int]  # furniture, item, "walls", "floor" -> PyBullet body id
    objects: col.NamedObjects
    manager: object  # fcl.DynamicAABBTreeCollisionManager
    walls: list[tuple[float, float, float, float]]
    doors: dict[str, Leaves] = field(default_factory=dict)
    switched_on: dict[str, bool] = field(default_factory=dict)
    shapes: dict[str, ItemShape] = field(default_factory=dict)
    item_poses: dict[str, np.ndarray] = field(default_factory=dict)
    in_world: set[str] = field(default_factory=set)  # items registered in the manager

    # ------------------------------------------------------------------ frames and regions
    def frame(self, furniture_id: str) -> np.ndarray:
        return self.frames[furniture_id]

    def piece(self, furniture_id: str) -> Furniture:
        """The piece as built (its size less any part that was inside a wall)."""
        return self.models[furniture_id].piece

    def region_pose(self, furniture_id: str, region: Region) -> np.ndarray:
        """World pose of a support region's centre (z up, x along the furniture's front)."""
        return self.frames[furniture_id] @ tf.translation(*region.center)

    def front(self, furniture_id: str) -> np.ndarray:
        """Unit vector (x, y) the piece faces."""
        f = self.frames[furniture_id]
        return f[:2, 0] / np.linalg.norm(f[:2, 0])

    # ------------------------------------------------------------------------- doors
    def leaf_pose(self, furniture_id: str, k: int, angle: float | None = None) -> np.ndarray:
        leaf = self.models[furniture_id].leaves[k]
        a = self.doors[furniture_id].angles[k] if angle is None else angle
        return self.frames[furniture_id] @ leaf.hinge_pose(a)

    def set_door(self, furniture_id: str, angle: float | Sequence[float]) -> None:
        """Open the leaves of a piece to ``angle`` radians (0 = closed; one angle for every
        leaf, or one per leaf), in PyBullet and FCL."""
        leaves = self.doors[furniture_id]
        model = self.models[furniture_id]
        angles = per_leaf(angle, len(model.leaves))
        leaves.angles = angles
        for k, (joint, leaf) in enumerate(zip(leaves.joints, model.leaves, strict=True)):
            self.client.resetJointState(self.bodies[furniture_id], joint, leaf.sign * angles[k])
            owner = leaf_owner(furniture_id, k)
            self.objects.move(owner, self.leaf_pose(furniture_id, k, angles[k]))
            for obj in self.objects.objects(owner):
                self.manager.update(obj)

    def is_open(self, furniture_id: str) -> bool:
        return self.doors[furniture_id].angle > 1e-3

    def handle_pose(self, furniture_id: str, k: int, angle: float | None = None) -> np.ndarray:
        """World pose of leaf ``k``'s handle bar centre (the leaf's orientation)."""
        leaf = self.models[furniture_id].leaves[k]
        return self.leaf_pose(furniture_id, k, angle) @ tf.translation(*leaf.handle)

    # ------------------------------------------------------------------------- items
    def set_item_pose(self, item: str, pose: np.ndarray) -> None:
        self.item_poses[item] = pose
        pos, quat = tf.to_pos_quat(pose)
        self.client.resetBasePositionAndOrientation(self.bodies[item], pos, quat)
        self.objects.move(item, pose)
        if item in self.in_world:
            for obj in self.objects.objects(item):
                self.manager.update(obj)

    def lift_item(self, item: str) -> None:
        """Take an item out of the collision world (it is held): it moves with a hand now."""
        if item in self.in_world:
            for obj in self.objects.objects(item):
                self.manager.unregisterObject(obj)
            self.in_world.discard(item)
        self.client.changeDynamics(self.bodies[item], -1, mass=0.0)

    def drop_item(self, item: str, pose: np.ndarray) -> None:
        """Put a held item back into the collision world at ``pose``."""
        self.set_item_pose(item, pose)
        if item not in self.in_world:
            for obj in self.objects.objects(item):
                self.manager.registerObject(obj)
            self.in_world.add(item)
        self.client.changeDynamics(self.bodies[item], -1, mass=self.shapes[item].mass())

    def sync_item_from_physics(self, item: str) -> np.ndarray:
        pos, quat = self.client.getBasePositionAndOrientation(self.bodies[item])
        pose = tf.from_pos_quat(pos, quat)
        self.set_item_pose(item, pose)
        return pose

    def item_bottom(self, item: str) -> float:
        pose = self.item_poses[item]
        return float(pose[2, 3] - resting_half(self.shapes[item], pose[:3, :3])[2])

    # ------------------------------------------------------------------ collision queries
    def item_objects(self, item: str, pose: np.ndarray) -> list:
        """Fresh FCL objects of an item at ``pose`` (not registered anywhere)."""
        return shape_objects(self.shapes[item], pose)

    def collides(self, objects: list, ignore: frozenset[str] = frozenset()) -> bool:
        """Whether any of ``objects`` touches the scene (owners in ``ignore`` excepted)."""
        if not ignore:
            return any(col.any_collision(self.manager, o) for o in objects)
        return bool(self.colliding_owners(objects, ignore))

    def colliding_owners(self, objects: list, ignore: frozenset[str] = frozenset()) -> set[str]:
        hit: set[str] = set()
        for obj in objects:
            for c in col.contacts(self.manager, obj):
                for g in (c.o1, c.o2):
                    owner = self.objects.owner_of.get(id(g))
                    if owner is not None and owner_base(owner) not in ignore \
                            and owner not in ignore:
                        hit.add(owner_base(owner))
        return hit

    def obstacle_owners(self, ignore: frozenset[str] = frozenset()) -> list[str]:
        """FCL owners that are in the collision world now, less ``ignore`` (by base name)."""
        return [o for o in self.objects.by_owner
                if owner_base(o) not in ignore and o not in ignore
                and (owner_base(o) not in self.shapes or owner_base(o) in self.in_world)]

    def interpenetrations(self, tolerance: float = 1e-4) -> list[tuple[str, str, float]]:
        """Pairs of different solids that overlap deeper than ``tolerance`` (metres)."""
        found: dict[tuple[str, str], float] = {}
        for c in col.contacts(self.manager, None, max_contacts=100000):
            a = owner_base(self.objects.owner_of.get(id(c.o1), "?"))
            b = owner_base(self.objects.owner_of.get(id(c.o2), "?"))
            if a == b or c.penetration_depth <= tolerance:
                continue
            key = (min(a, b), max(a, b))
            found[key] = max(found.get(key, 0.0), c.penetration_depth)
        return [(a, b, d) for (a, b), d in sorted(found.items())]

    # ------------------------------------------------------------------------ physics
    def settle_drift(self, item: str, pose: np.ndarray, seconds: float = 0.25
                     ) -> tuple[float, float]:
        """How far (metres, radians) ``item`` moves when let go at ``pose`` for ``seconds`` of
        simulated time. The world is restored afterwards."""
        c = self.client
        saved = c.saveState()
        body = self.bodies[item]
        pos, quat = tf.to_pos_quat(pose)
        c.changeDynamics(body, -1, mass=self.shapes[item].mass())
        c.resetBasePositionAndOrientation(body, pos, quat)
        c.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        for _ in range(int(seconds * 240)):
            c.stepSimulation()
        end_pos, end_quat = c.getBasePositionAndOrientation(body)
        c.restoreState(saved)
        c.removeState(saved)
        moved = float(np.linalg.norm(np.array(end_pos) - pose[:3, 3]))
        turned = tf.rotation_angle(tf.matrix_from_quat(end_quat).T @ pose[:3, :3])
        return moved, turned

    # ------------------------------------------------------------------------- support
    def support_of(self, item: str) -> tuple[str, str] | None:
        """(furniture, "on" | "inside") the item stands on or in, judged from geometry only."""
        pose = self.item_poses[item]
        bottom = self.item_bottom(item)
        for fid, model in self.models.items():
            inv = tf.invert(self.frames[fid])
            p = inv @ np.append(pose[:3, 3], 1.0)
            for region in model.regions:
                cx, cy, cz = region.center
                if abs(p[0] - cx) > region.half[0] + 1e-3 or abs(p[1] - cy) > region.half[1] + 1e-3:
                    continue
                face = self.frames[fid][2, 3] + cz
                if region.relation == "inside":
                    if face - 0.01 <= bottom <= face + region.clearance:
                        return fid, "inside"
                elif face - 0.01 <= bottom <= face + STACK_HEIGHT:
                    return fid, "on"
        return None

    def close(self) -> None:
        if self.owns_client:
            try:
                self.client.disconnect()
            except pb.error:
                pass
            self.owns_client = False

    def __enter__(self) -> GeometricScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def leaf_owner(furniture_id: str, k: int) -> str:
    return f"{furniture_id}#door{k}"


def owner_base(owner: str) -> str:
    """The scene object an FCL owner belongs to: ``fridge_1#door0`` -> ``fridge_1``."""
    return owner.split("#", 1)[0]


# ================================================================================ building

def build_scene(scene: Scene, state: WorldState | None = None, client: BulletClient | None = None,
                gui: bool = False, rng: np.random.Generator | None = None) -> GeometricScene:
    """Solid world for ``scene`` with the items of ``state`` (none when ``state`` is None).

    ``rng`` decides free spots when an item's symbolic slot is taken (default seed 0). Doors
    are opened as the state says (``accessible`` openables open, the rest closed).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    owns = client is None
    if client is None:
        client = connect(gui)
    client.resetSimulation()
    client.setGravity(0, 0, -9.81)
    client.setPhysicsEngineParameter(numSolverIterations=30)
    if gui:
        client.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0)
    objects = col.NamedObjects()
    walls = wall_rectangles(scene)
    fitted = {p.id: fitted_piece(p, walls, scene) for p in scene.furniture}
    frames = {i: tf.planar(p.center[0], p.center[1], p.yaw, p.center[2])
              for i, p in fitted.items()}
    models = {i: furniture_model(p) for i, p in fitted.items()}
    bodies: dict[str, int] = {}
    bodies["floor"] = _floor(client, scene)
    bodies["walls"] = _walls(client, scene, walls, objects)
    geo = GeometricScene(scene, client, owns, models, frames, bodies, objects,
                         col.new_manager(), walls)
    for piece in scene.furniture:
        bodies[piece.id], leaf_joints = _furniture_body(client, models[piece.id],
                                                        frames[piece.id], objects)
        if leaf_joints:
            geo.doors[piece.id] = Leaves(leaf_joints)
        if piece.cls.switchable:
            geo.switched_on[piece.id] = False
    all_objects = [o for owner in objects.by_owner for o in objects.objects(owner)]
    geo.manager = col.new_manager(all_objects)
    if state is not None:
        for fid in geo.doors:
            if ("closed", fid) not in state.facts:
                geo.set_door(fid, models[fid].leaves[0].open_angle)
        for fid in geo.switched_on:
            geo.switched_on[fid] = ("switched-on", fid) in state.facts
        # Placement draws from a generator of its own, seeded by one draw from ``rng``: how
        # many samples a crowded shelf takes then never shifts what the caller draws next.
        _place_items(geo, state, np.random.default_rng(int(rng.integers(2**63))))
    return geo


def _floor(client: BulletClient, scene: Scene) -> int:
    xs = [v for r in scene.rooms for v in (r.min[0], r.max[0])]
    ys = [v for r in scene.rooms for v in (r.min[1], r.max[1])]
    half = [(max(xs) - min(xs)) / 2 + 1.0, (max(ys) - min(ys)) / 2 + 1.0, 0.05]
    center = [(max(xs) + min(xs)) / 2, (max(ys) + min(ys)) / 2, -0.05]
    shape = client.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
    visual = client.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=FLOOR_COLOR)
    body = client.createMultiBody(0, shape, visual, basePosition=center)
    client.changeDynamics(body, -1, lateralFriction=FRICTION)
    return body


def wall_rectangles(scene: Scene) -> list[tuple[float, float, float, float]]:
    """Axis-aligned wall footprints (xmin, ymin, xmax, ymax) with gaps for the doors."""
    rooms = scene.rooms
    t = WALL_THICKNESS
    eps = 1e-6

    def inside_other(x: float, y: float, me: int) -> int | None:
        for k, r in enumerate(rooms):
            if k != me and r.min[0] < x < r.max[0] and r.min[1] < y < r.max[1]:
                return k
        return None

    rects: list[tuple[float, float, float, float]] = []
    for i, r in enumerate(rooms):
        sides = [(1, r.min[1], r.min[0], r.max[0], -1), (1, r.max[1], r.min[0], r.max[0], 1),
                 (0, r.min[0], r.min[1], r.max[1], -1), (0, r.max[0], r.min[1], r.max[1], 1)]
        for axis, c, lo, hi, out in sides:
            # axis 1: the side is a line y = c running along x; axis 0: x = c along y.
            along = 0 if axis == 1 else 1
            cuts = {lo, hi}
            for other in rooms:
                for v in (other.min[along], other.max[along]):
                    if lo < v < hi:
                        cuts.add(v)
            openings = []
            for door in scene.doors:
                if abs(door.center[axis] - c) < 1e-3:
                    a, b = door.center[along] - door.width / 2, door.center[along] + door.width / 2
                    openings.append((a, b))
                    for v in (a, b):
                        if lo < v < hi:
                            cuts.add(v)
            pts = sorted(cuts)
            for a, b in zip(pts, pts[1:], strict=False):
                if b - a < eps:
                    continue
                m = (a + b) / 2
                if any(oa - eps <= a and b <= ob + eps for oa, ob in openings):
                    continue
                probe = [0.0, 0.0]
                probe[along], probe[axis] = m, c + out * 1e-3
                neighbour = inside_other(probe[0], probe[1], i)
                if neighbour is not None:
                    if neighbour < i:
                        continue  # the shared wall is emitted once, by the lower room
                    span = (c - t / 2, c + t / 2)
                else:
                    span = (c, c + out * t) if out > 0 else (c - t, c)
                if axis == 1:
                    rects.append((a, span[0], b, span[1]))
                else:
                    rects.append((span[0], a, span[1], b))
    # Fill the outside corners so the exterior shell is closed.
    for x0, y0, x1, y1 in list(rects):
        for cx in (x0 - t, x1):
            for cy in (y0 - t, y1):
                sq = (cx, cy, cx + t, cy + t)
                touches = any(_overlap(sq, o) > 0 for o in rects)
                in_room = any(_overlap(sq, (r.min[0], r.min[1], r.max[0], r.max[1])) > 1e-9
                              for r in rooms)
                if not touches and not in_room and _touching_two(sq, rects):
                    rects.append(sq)
    return rects


def _touching_two(sq, rects) -> bool:
    grown = (sq[0] - 1e-6, sq[1] - 1e-6, sq[2] + 1e-6, sq[3] + 1e-6)
    return sum(1 for o in rects if _overlap(grown, o) > 0) >= 2


def _overlap(a, b) -> float:
    dx = min(a[2], b[2]) - max(a[0], b[0])
    dy = min(a[3], b[3]) - max(a[1], b[1])
    return dx * dy if dx > 0 and dy > 0 else 0.0


def fitted_piece(piece: Furniture, walls, scene: Scene) -> Furniture:
    """The piece with the side it presses into a wall pulled back out of the wall.

    A layout puts furniture flush with the room's edge, where an interior wall (centred on the
    edge) has half its thickness. Moving the piece would push it into its neighbour, so the
    face in the wall moves instead: the piece loses at most ``MAX_NUDGE`` on that side and
    the rest of it stays where the layout says.
    """
    x, y, z = piece.center
    size = list(piece.size)
    room = scene.room(piece.room)
    for _ in range(2):
        x0, y0, x1, y1 = _footprint_of(x, y, size, piece.yaw)
        for w in walls:
            if _overlap((x0, y0, x1, y1), w) <= 1e-9:
                continue
            along_x = (w[2] - w[0]) >= (w[3] - w[1])  # the wall runs along x: cut in y
            axis = 1 if along_x else 0
            lo, hi = (y0, y1) if along_x else (x0, x1)
            w_lo, w_hi = (w[1], w[3]) if along_x else (w[0], w[2])
            inside_positive = room.center[axis] > (w_lo + w_hi) / 2
            cut = (w_hi - lo) if inside_positive else (hi - w_lo)
            cut += 1e-4
            if cut <= 0 or cut > MAX_NUDGE:
                continue
            # The local axis (0 depth, 1 width) that lies along the world axis being cut.
            c, s_ = abs(math.cos(piece.yaw)), abs(math.sin(piece.yaw))
            local = 0 if (c >= s_) == (axis == 0) else 1
            size[local] -= cut
            shift = cut / 2 if inside_positive else -cut / 2
            if axis == 0:
                x += shift
            else:
                y += shift
            x0, y0, x1, y1 = _footprint_of(x, y, size, piece.yaw)
    if (x, y) == (piece.center[0], piece.center[1]):
        return piece
    return replace(piece, center=(x, y, z), size=(size[0], size[1], size[2]))


def _footprint_of(x: float, y: float, size, yaw: float) -> tuple[float, float, float, float]:
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    ex = c * size[0] / 2 + s * size[1] / 2 - INSET
    ey = s * size[0] / 2 + c * size[1] / 2 - INSET
    return (x - ex, y - ey, x + ex, y + ey)


def _walls(client: BulletClient, scene: Scene, walls, objects: col.NamedObjects) -> int:
    from symplan.geometry.shapes import box
    h = scene.wall_height
    parts = [box(x1 - x0, y1 - y0, h, at=((x0 + x1) / 2, (y0 + y1) / 2, h / 2), color=WALL_COLOR)
             for x0, y0, x1, y1 in walls]
    body = _static_body(client, parts, np.eye(4))
    for k, part in enumerate(parts):
        objects.add(f"walls#{k}", col.geometry(part), part.matrix, np.eye(4),
                    part.half_extents())
    return body


# ----------------------------------------------------------------------- PyBullet bodies

def _shape_arrays(parts: list[Part]) -> dict:
    types, half, radii, lengths, pos, orn = [], [], [], [], [], []
    for p in parts:
        m = p.matrix
        ppos, pquat = tf.to_pos_quat(m)
        if p.kind == "box":
            types.append(pb.GEOM_BOX)
            half.append([d / 2 for d in p.dims])
            radii.append(0.0)
            lengths.append(0.0)
        elif p.kind == "cylinder":
            types.append(pb.GEOM_CYLINDER)
            half.append([0, 0, 0])
            radii.append(p.dims[0])
            lengths.append(p.dims[1])
        else:
            types.append(pb.GEOM_SPHERE)
            half.append([0, 0, 0])
            radii.append(p.dims[0])
            lengths.append(0.0)
        pos.append(ppos)
        orn.append(pquat)
    return dict(shapeTypes=types, halfExtents=half, radii=radii, lengths=lengths,
                collisionFramePositions=pos, collisionFrameOrientations=orn)


def _collision_shape(client: BulletClient, parts: list[Part]) -> int:
    return client.createCollisionShapeArray(**_shape_arrays(parts))


def _visual_shapes(client: BulletClient, parts: list[Part]) -> list[tuple[int, tuple]]:
    """One trimesh-built visual mesh per colour among ``parts``."""
    groups: dict[tuple, list[Part]] = {}
    for p in parts:
        groups.setdefault(tuple(round(c, 3) for c in p.color), []).append(p)
    out = []
    for color, group in groups.items():
        vertices, indices, normals = visual_arrays(group)
        vis = client.createVisualShape(pb.GEOM_MESH, vertices=vertices, indices=indices,
                                       normals=normals, rgbaColor=color)
        out.append((vis, color))
    return out


def _static_body(client: BulletClient, parts: list[Part], pose: np.ndarray) -> int:
    """A static body: collision from the parts, one visual link per extra colour."""
    colshape = _collision_shape(client, parts)
    visuals = _visual_shapes(client, parts)
    pos, quat = tf.to_pos_quat(pose)
    extra = visuals[1:]
    body = client.createMultiBody(
        0, colshape, visuals[0][0], basePosition=pos, baseOrientation=quat,
        linkMasses=[0.0] * len(extra), linkCollisionShapeIndices=[-1] * len(extra),
        linkVisualShapeIndices=[v for v, _ in extra], linkPositions=[[0, 0, 0]] * len(extra),
        linkOrientations=[[0, 0, 0, 1]] * len(extra),
        linkInertialFramePositions=[[0, 0, 0]] * len(extra),
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * len(extra),
        linkParentIndices=[0] * len(extra), linkJointTypes=[pb.JOINT_FIXED] * len(extra),
        linkJointAxis=[[0, 0, 1]] * len(extra))
    client.changeDynamics(body, -1, lateralFriction=FRICTION)
    return body


def _furniture_body(client: BulletClient, model: FurnitureModel, frame: np.ndarray,
                    objects: col.NamedObjects) -> tuple[int, list[int]]:
    """The carcass as the static base (plus a fixed visual link per extra colour); each door
    leaf a link on a revolute joint at its hinge, followed by a fixed visual-only link for its
    handle colour. Returns the body and the revolute joint index of each leaf.
    """
    pid = model.piece.id
    carcass = list(model.carcass)
    colshape = _collision_shape(client, carcass)
    visuals = _visual_shapes(client, carcass)
    masses, cols, vis, lpos, lorn, parents, jtypes = [], [], [], [], [], [], []
    for _extra_vis, _ in visuals[1:]:
        masses.append(0.0)
        cols.append(-1)
        vis.append(_extra_vis)
        lpos.append([0, 0, 0])
        lorn.append([0, 0, 0, 1])
        parents.append(0)
        jtypes.append(pb.JOINT_FIXED)
    n_fixed = len(masses)
    for leaf in model.leaves:
        leaf_vis = _visual_shapes(client, list(leaf.parts))
        masses += [0.0, 0.0]
        cols += [_collision_shape(client, list(leaf.parts)), -1]
        vis += [leaf_vis[0][0], leaf_vis[1][0] if len(leaf_vis) > 1 else -1]
        lpos += [[leaf.hinge[0], leaf.hinge[1], 0.0], [0, 0, 0]]
        lorn += [[0, 0, 0, 1], [0, 0, 0, 1]]
        leaf_link = len(masses) - 2  # 0-based link index of the leaf
        parents += [0, leaf_link + 1]  # parent indices are 1-based (0 = base)
        jtypes += [pb.JOINT_REVOLUTE, pb.JOINT_FIXED]
    pos, quat = tf.to_pos_quat(frame)
    n = len(masses)
    body = client.createMultiBody(
        0, colshape, visuals[0][0], basePosition=pos, baseOrientation=quat,
        linkMasses=masses, linkCollisionShapeIndices=cols, linkVisualShapeIndices=vis,
        linkPositions=lpos, linkOrientations=lorn,
        linkInertialFramePositions=[[0, 0, 0]] * n,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=parents,
        linkJointTypes=jtypes, linkJointAxis=[[0, 0, 1]] * n)
    client.changeDynamics(body, -1, lateralFriction=FRICTION)
    for part in carcass:
        objects.add(pid, col.geometry(part), part.matrix, frame, part.half_extents())
    for k, leaf in enumerate(model.leaves):
        hinge = frame @ leaf.hinge_pose(0.0)
        for part in leaf.parts:
            objects.add(leaf_owner(pid, k), col.geometry(part), part.matrix, hinge,
                        part.half_extents())
    return body, [n_fixed + 2 * k for k in range(len(model.leaves))]


# ------------------------------------------------------------------------- item placement

def _item_body(client: BulletClient, shape: ItemShape, pose: np.ndarray) -> int:
    colshape = _collision_shape(client, list(shape.parts))
    visuals = _visual_shapes(client, list(shape.parts))
    pos, quat = tf.to_pos_quat(pose)
    extra = visuals[1:]
    n = len(extra)
    body = client.createMultiBody(
        shape.mass(), colshape, visuals[0][0], basePosition=pos, baseOrientation=quat,
        linkMasses=[0.001] * n, linkCollisionShapeIndices=[-1] * n,
        linkVisualShapeIndices=[v for v, _ in extra], linkPositions=[[0, 0, 0]] * n,
        linkOrientations=[[0, 0, 0, 1]] * n, linkInertialFramePositions=[[0, 0, 0]] * n,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
        linkJointTypes=[pb.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n)
    client.changeDynamics(body, -1, lateralFriction=FRICTION, rollingFriction=0.001,
                          spinningFriction=0.001)
    return body


def add_item(geo: GeometricScene, item: str, cls: str, pose: np.ndarray) -> None:
    shape = item_shape(cls, geo.scene.catalogue[cls].size)
    geo.shapes[item] = shape
    geo.bodies[item] = _item_body(geo.client, shape, pose)
    for part in shape.parts:
        geo.objects.add(item, col.geometry(part), part.matrix, pose, part.half_extents())
    geo.item_poses[item] = pose
    for obj in geo.objects.objects(item):
        geo.manager.registerObject(obj)
    geo.in_world.add(item)


def _place_items(geo: GeometricScene, state: WorldState, rng: np.random.Generator) -> None:
    scene = geo.scene
    classes = dict(state.items)
    held = {item: hand for hand, item in state.held().items()}
    # Per holder, the largest footprint first (what packs), then in slot order.
    def footprint(i: str) -> float:
        size = scene.catalogue[classes[i]].size
        return -float(size[0] * size[1])

    order = sorted((i for i, _ in state.items if i not in held),
                   key=lambda i: (state.holder_of(i) or "", footprint(i),
                                  state.slots.get(i, 0), i))
    for item in order:
        holder = state.holder_of(item)
        relation = state.relation_of(item) or "on"
        cls = classes[item]
        shape = item_shape(cls, scene.catalogue[cls].size)
        piece = scene.piece(holder)
        hint = slot_position(piece, state.slots.get(item, 0), shape.size, relation)
        pose = find_spot(geo, holder, relation, shape, rng, hint=hint)
        if pose is None:  # a crowded shelf: look harder before giving up
            pose = find_spot(geo, holder, relation, shape, rng, tries=400)
        if pose is None:
            raise GeometryError(f"cannot place {item} {relation} {holder} in scene "
                                f"{scene.index}: no collision-free spot is left")
        add_item(geo, item, cls, pose)
    for item, _hand in held.items():
        # Held items are created out of the way; the robot attaches them (robot.attach).
        add_item(geo, item, classes[item], tf.translation(0.0, 0.0, -5.0))
        geo.lift_item(item)


def find_spot(geo: GeometricScene, holder: str, relation: str, shape: ItemShape,
              rng: np.random.Generator, hint=None, tries: int = 60,
              regions: tuple[Region, ...] | None = None, accept=None,
              yaws: list[float] | None = None, keep_front: float = 0.0,
              straight_first: bool = False, within_reach: bool = False, hug: bool = False,
              from_back: bool = False, round_dish: bool = False, pack: bool = False
              ) -> np.ndarray | None:
    """A collision-free upright pose for an item of ``shape`` on/in ``holder``.

    The symbolic ``hint`` (a world point, from ``slot_position``) picks the region first: the
    level whose face is nearest the hint's bottom (the geometric levels sit up to a plinth
    higher than the symbolic ones, so "at or below" would put every hint one level down).
    Its spot is tried first on that region, then ``tries`` random positions and headings per
    region (headings from ``yaws``, furniture frame, when given). Inside a container a
    *reachable* spot (``_lane_free``: a hand's lane to the front) on any level comes before
    an unreachable one on the hint's level: a robot that has to take the item out again
    needs the lane more than the slot. ``accept(pose)``, if given, is a further test a
    candidate must pass (the physics stability check). ``keep_front`` (metres): inside,
    spots whose front is at least this far behind the level's front edge come first (a put
    leaves the front of a small cavity free for the next item: two cupcakes go into a
    microwave one behind the other, where beside each other the hand has no room).
    ``straight_first`` (a one-level cavity): inside, spots at the first of ``yaws`` before
    the turned ones. ``from_back`` (with it): the back-most first where the whole level is
    within reach (a microwave, not an oven), not the front-most. ``hug``:
    inside, the spots nearest a side wall of the level first, lane or not (an item slid
    behind a door's jamb, out of the next one's way).
    ``within_reach``: inside, a spot within reach whose lane is not free (it stands in front
    of another item, which a grab then moves aside) comes before a free lane deeper in: for
    a put that found the deep spots out of the arm's reach.
    ``round_dish``: a dish's footprint is its circle at any heading (``spot_half``), not the
    box around it turned: a put's headings come from its grasp, rarely square, and a 0.24 m
    plate turned 31 degrees would need 0.33 m.
    ``pack`` (an open-topped inside, a basin, which a hand reaches from above: no lanes to
    keep): the spots that leave the most room beside them first (``packing_gap``: in a
    corner of the walls and the items already there). A plate in the middle of a 0.52 m
    basin leaves 0.2 m on either side, where a second one does not fit; in a corner, the
    second goes in beside it.
    """
    model = geo.models[holder]
    frame = geo.frames[holder]
    candidates = list(regions if regions is not None else model.regions_for(relation))
    hint_local = None
    if hint is not None and candidates:
        piece = geo.scene.piece(holder)
        sym = tf.planar(piece.center[0], piece.center[1], piece.yaw, piece.center[2])
        hint_local = tf.invert(sym) @ np.array([hint[0], hint[1], hint[2], 1.0])
        bottom = hint_local[2] - shape.half_height
        candidates.sort(key=lambda r: abs(r.center[2] - bottom))
    cache: dict[int, list[tuple[tuple[float, float, float], bool]]] = {}
    square = front_yaws(shape)

    def halves(yaw: float) -> tuple[float, float]:
        return spot_half(shape, yaw) if round_dish else half_footprint(shape, yaw)

    def ordered(idx: int, region: Region
                ) -> list[tuple[tuple[float, float, float], tuple[bool, bool]]]:
        """The region's candidate spots (x, y, yaw in the furniture frame) with whether each
        is reachable (a free lane, and not deeper than ``DEEP_REACH``), in the order they
        are tried; sampled once, when first needed (a region never needed draws nothing
        from ``rng``)."""
        if idx in cache:
            return cache[idx]
        spots: list[tuple[float, float, float]] = []
        if hint_local is not None and idx == 0:
            spots.append((float(hint_local[0]), float(hint_local[1]), 0.0))
        for _ in range(tries):
            if yaws:
                yaw = float(yaws[int(rng.integers(len(yaws)))])
            elif relation == "inside":
                # Square to the front, as a shelf is stocked: a grasp from the front then
                # comes in straight along the item's lane, not across its neighbours'.
                yaw = float(rng.choice(square))
            elif rng.random() < 0.7:
                yaw = float(rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2]))
            else:
                yaw = float(rng.uniform(-math.pi, math.pi))
            hx, hy = halves(yaw)
            rx, ry = region.half[0] - hx, region.half[1] - hy
            if rx < 0 or ry < 0:
                continue
            spots.append((region.center[0] + float(rng.uniform(-rx, rx)),
                          region.center[1] + float(rng.uniform(-ry, ry)), yaw))
        if pack:
            others = _level_footprints(geo, holder, region, round_dish=True)
            # each sampled spot also pushed against what is nearest it, along x then y:
            # uniform samples seldom fall within a centimetre of a corner
            spots = [snug_spot(sp, halves(sp[2]), region, others) for sp in spots] + spots
            spots.sort(key=lambda sp: round(packing_gap(sp, halves(sp[2]), region, others)
                                            / PACK_STEP))
            cache[idx] = [(sp, (True, False)) for sp in spots]
            return cache[idx]
        if relation != "inside":
            # Within an arm's reach of the front edge first (stably: the symbolic slot
            # stays first when it is): a spot at the far side of a 0.9 m table can be
            # neither put down from the front nor taken again.
            edge = region.center[0] + region.half[0]
            spots.sort(key=lambda sp: edge - (sp[0] + halves(sp[2])[0])
                       > ON_REACH)
            cache[idx] = [(sp, (True, False)) for sp in spots]
            return cache[idx]
        # Reachable first: a spot with a free lane to the front, blocking no other item's
        # lane; among those one within an arm's reach of the front (``DEEP_REACH``), then
        # the lane that wastes least width (it hugs a wall or a neighbour: lanes side by
        # side leave room for more), then the front-most (a hand reaches in from the
        # front), then the symbolic slot. An unreachable spot at least leaves the others'
        # lanes free.
        jambs = leaf_jambs(model)
        inside = open_lanes(_level_footprints(geo, holder, region), region, jambs)
        hinted = bool(spots) and hint_local is not None and idx == 0
        edge = region.center[0] + region.half[0]
        low = frame[2, 3] + region.center[2] < LOW_LEVEL
        # A one-level cavity whose back is within reach fills from the back: an item just
        # behind ``keep_front`` leaves the space behind it unused, and the next ones no way
        # past it (the third cupcake found no spot).
        back_first = from_back and straight_first and edge - (
            region.center[0] - region.half[0] + halves(0.0)[0]) \
            <= DEEP_REACH[low]
        keyed = []
        for k, sp in enumerate(spots):
            free = _lane_free(sp, shape, region, inside, jambs)
            blocks = not free and _blocks_lanes(sp, shape, inside)
            slack = round(_lane_slack(sp, shape, region, inside, jambs) / 0.02) if free else 0
            if hug:
                hy = halves(sp[2])[1]
                slack = round(min(sp[1] - hy - (region.center[1] - region.half[1]),
                                  region.center[1] + region.half[1] - sp[1] - hy) / 0.02)
            deep = edge - sp[0] > DEEP_REACH[low]
            in_front = edge - sp[0] - halves(sp[2])[0] < keep_front - 1e-9
            # The first of ``yaws`` (a held item's heading that has the hand come straight
            # in) before the turned ones: turned, the hand comes in aslant and meets a
            # door's jamb, and a spot at the front that passes would win over the back.
            turned = straight_first and bool(yaws) and abs(sp[2] - yaws[0]) > 1e-9
            depth = round(sp[0] / 0.05) * (1 if back_first else -1)
            keyed.append(((not free, blocks, deep, in_front, turned,
                           *((depth, slack) if back_first else (slack, depth)),
                           0 if (hinted and k == 0) else 1), k, sp, (free, deep)))
        cache[idx] = [(sp, kind) for _key, _k, sp, kind in sorted(keyed)]
        return cache[idx]

    z_gap = shape.half_height + GAP
    # Each pass: the (free lane, deeper than an arm reaches) kinds it takes. A free lane
    # within reach on any level, then a free lane deeper in, then the rest (or, with
    # ``within_reach``, the rest within reach before the free lanes deeper in).
    if relation != "inside" or pack:
        passes: tuple[tuple[tuple[bool, bool], ...], ...] = (((True, False),),)
    elif within_reach:
        passes = (((True, False),), ((False, False),), ((True, True),), ((False, True),))
    else:
        passes = (((True, False),), ((True, True),), ((False, False), (False, True)))
    for kinds in passes:
        for idx, region in enumerate(candidates):
            if shape.size[2] + GAP > region.clearance:
                continue
            for (x, y, yaw), kind in ordered(idx, region):
                if kind not in kinds:
                    continue
                hx, hy = halves(yaw)
                if abs(x - region.center[0]) > region.half[0] - hx + 1e-9 \
                        or abs(y - region.center[1]) > region.half[1] - hy + 1e-9:
                    continue
                pose = frame @ tf.make(tf.rot_z(yaw), (x, y, region.center[2] + z_gap))
                if geo.collides(shape_objects(shape, pose)):
                    continue
                if accept is not None and not accept(pose):
                    continue
                return pose
    return _stack_spot(geo, holder, relation, shape, accept)


PACK_STEP = 0.01  # metres: packing gaps closer than this rank alike


PACK_MARGIN = 0.002  # metres a spot pushed against a wall or an item keeps from it


def packing_gap(spot: tuple[float, float, float], half: tuple[float, float], region: Region,
                others: list[Footprint]) -> float:
    """Metres between an item's footprint at ``spot`` (half sizes ``half``) and what is
    nearest it front or back, plus the same across: the region's edges and the footprints
    of ``others`` beside it. Zero in a corner; the smaller, the more room it leaves."""
    back, ahead, left, right = _pack_gaps(spot, half, region, others)
    return max(min(back, ahead), 0.0) + max(min(left, right), 0.0)


def snug_spot(spot: tuple[float, float, float], half: tuple[float, float], region: Region,
              others: list[Footprint]) -> tuple[float, float, float]:
    """``spot`` moved front or back to ``PACK_MARGIN`` from what is nearest it that way,
    then across the same way (``_pack_gaps``)."""
    x, y, yaw = spot
    back, ahead, _left, _right = _pack_gaps(spot, half, region, others)
    x += -(back - PACK_MARGIN) if back <= ahead else ahead - PACK_MARGIN
    _back, _ahead, left, right = _pack_gaps((x, y, yaw), half, region, others)
    y += -(left - PACK_MARGIN) if left <= right else right - PACK_MARGIN
    return x, y, yaw


def _pack_gaps(spot: tuple[float, float, float], half: tuple[float, float], region: Region,
               others: list[Footprint]) -> tuple[float, float, float, float]:
    """Metres from an item's footprint at ``spot`` to the nearest region edge or footprint
    of ``others`` behind it, in front of it, and on either side."""
    x, y, _yaw = spot
    hx, hy = half
    x_lo, x_hi, y_lo, y_hi = x - hx, x + hx, y - hy, y + hy
    back = x_lo - (region.center[0] - region.half[0])
    ahead = region.center[0] + region.half[0] - x_hi
    left = y_lo - (region.center[1] - region.half[1])
    right = region.center[1] + region.half[1] - y_hi
    for o in others:
        if o[2] < y_hi and o[3] > y_lo:  # beside it front or back
            if o[1] <= x_lo + 1e-9:
                back = min(back, x_lo - o[1])
            elif o[0] >= x_hi - 1e-9:
                ahead = min(ahead, o[0] - x_hi)
        if o[0] < x_hi and o[1] > x_lo:  # beside it across
            if o[3] <= y_lo + 1e-9:
                left = min(left, y_lo - o[3])
            elif o[2] >= y_hi - 1e-9:
                right = min(right, o[2] - y_hi)
    return back, ahead, left, right


ON_REACH = 0.4  # metres behind a surface's front edge that a hand still reaches well
# ... and behind a shelf's front edge to an item's centre, on a level above / below
# ``LOW_LEVEL`` (world height): a hand at shin height, the arm stretched forward and down
# from a shoulder at 0.51 m, reaches 0.26 m into a cabinet's lowest level but not 0.33 m.
DEEP_REACH = {False: 0.3, True: 0.24}
LOW_LEVEL = 0.3
SQUARE_YAWS = (0.0, math.pi / 2, math.pi, -math.pi / 2)


def front_yaws(shape: ItemShape) -> list[float]:
    """The headings square to a shelf's front (furniture frame) at which the item has a
    grasp from the front whose fingers close horizontally (level or pitched): a pound cake
    lying across a shelf can only be taken from above or with the fingers closing
    vertically on its 7 cm, which puts the lower finger into the shelf; lying front to
    back, its end is pinched from the front. All four when no heading has one."""
    out = []
    for yaw in SQUARE_YAWS:
        rot = tf.rot_z(yaw)
        for g in shape.grasps:
            a = rot @ g.approach
            closing = g.item_T_grasp[:3, 1]
            if a[0] < -0.6 and abs(closing[2]) < 0.1:
                out.append(yaw)
                break
    return out or list(SQUARE_YAWS)


LANE = 0.21  # metres: the width a hand (the Panda's palm is 20.4 cm across) needs in a shelf
NARROW_LANE = 0.10  # ... with the palm upright (fingers closing vertically): hand and wrist
DISH_LANE = 0.11  # metres beside a dish's rim: a pitched rim pinch has half the palm there
# Below the grasp point of a level grasp whose fingers close horizontally, the wrist (the
# flange, 4.4 cm either side of the approach axis) and the palm reach this far down: lower
# items in front do not block that hand's lane.
UNDER_LEVEL_HAND = 0.05
UNDER_UPRIGHT_HAND = 0.11  # ... and under the upright palm of a vertically closing grasp
# The item itself comes out lifted at most ``primitives.LIFT_OVER`` (6.5 cm) off the shelf:
# what stands in front of it must be lower than this, whatever the hand passes over.
PASS_OVER = 0.06

# (y_lo, y_hi, floor): a corridor across the shelf and the height over the shelf below which
# an item in it is no obstacle.
Lane = tuple[float, float, float]
# (x_lo, x_hi, y_lo, y_hi, height, lanes) of an item on a shelf, in the holder's frame.
Footprint = tuple[float, float, float, float, float, tuple[Lane, ...]]


def hand_lanes(shape: ItemShape, y: float, hy: float) -> tuple[Lane, ...]:
    """The corridors, in the holder's frame, any one of which a hand needs free from an
    item at lateral position ``y`` (half width ``hy``) to the front. A dish's rim pinch is
    pitched along the rim, half the palm out beside the dish (either side). A level grasp
    from the front has the palm across the corridor (``LANE``) when the fingers close
    horizontally, only as wide as the item and the wrist when they close vertically; lower
    items than the hand in front are passed over (the wine glass taken by its bowl over the
    plates in front of it), if the item lifted out passes over them too (``PASS_OVER``: a
    wine glass comes out over a plate, not over a bowl)."""
    if shape.family == "dish":
        return ((y - hy - DISH_LANE, y + hy, 0.0), (y - hy, y + hy + DISH_LANE, 0.0))
    level_top, upright_top = shape.front_grasp_tops
    lanes: list[Lane] = []
    # (an upright grasp lower than the palm's reach under it would put the palm in the
    # shelf: no lane of its own)
    if upright_top is not None and upright_top >= UNDER_UPRIGHT_HAND:
        half = max(hy, NARROW_LANE / 2)
        lanes.append((y - half, y + half, min(upright_top - UNDER_UPRIGHT_HAND, PASS_OVER)))
    level = 0.0 if level_top is None else max(level_top - UNDER_LEVEL_HAND, 0.0)
    half = max(hy, LANE / 2)
    lanes.append((y - half, y + half, min(level, PASS_OVER)))
    return tuple(lanes)


def _lane_slack(spot: tuple[float, float, float], shape: ItemShape, region: Region,
                others: list[Footprint], jambs: tuple[float, float]) -> float:
    """Metres between the spot's clear lanes and the nearest wall, leaf or neighbour on the
    tighter side (smallest for a lane that hugs something)."""
    x, y, yaw = spot
    hx, hy = half_footprint(shape, yaw)
    wall_lo = region.center[1] - region.half[1] + jambs[0]
    wall_hi = region.center[1] + region.half[1] - jambs[1]
    best = math.inf
    for lo, hi, _floor in _clear_lanes(x - hx, hand_lanes(shape, y, hy), region, others,
                                       jambs):
        left = min([lo - wall_lo] + [lo - o[3] for o in others if o[3] <= lo + 1e-9])
        right = min([wall_hi - hi] + [o[2] - hi for o in others if o[2] >= hi - 1e-9])
        best = min(best, left, right)
    return best


def _level_footprints(geo: GeometricScene, holder: str, region: Region,
                      round_dish: bool = False) -> list[Footprint]:
    """The ``Footprint``s of the items standing on ``region`` (``round_dish``: a dish's as
    its circle, ``spot_half``)."""
    inv = tf.invert(geo.frames[holder])
    out = []
    for item, pose in geo.item_poses.items():
        if item not in geo.in_world:
            continue
        local = inv @ pose
        shape = geo.shapes[item]
        bottom = local[2, 3] - resting_half(shape, local[:3, :3])[2]
        if abs(bottom - region.center[2]) > 0.05 or \
                abs(local[0, 3] - region.center[0]) > region.half[0] + 0.05 or \
                abs(local[1, 3] - region.center[1]) > region.half[1] + 0.05:
            continue
        hx, hy, hz = resting_half(shape, local[:3, :3], round_dish)
        out.append((local[0, 3] - hx, local[0, 3] + hx, local[1, 3] - hy, local[1, 3] + hy,
                    2 * hz, hand_lanes(shape, float(local[1, 3]), hy)))
    return out


def leaf_jambs(model: FurnitureModel) -> tuple[float, float]:
    """How far inside the low-y and high-y side walls an open leaf stands (a stile's width
    and the leaf beside each hinge; nothing on a single leaf's free-edge side), or an
    appliance's control strip beside its door: a hand reaches in through the door's
    opening only (the cavity goes on behind the strip, where a wide item may stand)."""
    lo = hi = 0.0
    for leaf in model.leaves:
        if leaf.hinge[1] < 0:
            lo = STILE + DOOR
        else:
            hi = STILE + DOOR
    if model.button is not None and model.leaves:
        w = model.piece.size[1] - 2 * INSET
        hi = max(hi, STRIP * w - (WALL - INSET))
    return lo, hi


def _clear_lanes(x_lo: float, lanes, region: Region, others: list[Footprint],
                 jambs: tuple[float, float]) -> tuple[tuple[float, float], ...]:
    """Those of ``lanes`` (of an item whose back is at ``x_lo``) that are clear of the side
    walls and the open leaves and have no item of ``others`` in them in front of it."""
    wall_lo = region.center[1] - region.half[1] + jambs[0]
    wall_hi = region.center[1] + region.half[1] - jambs[1]
    return tuple(lane for lane in lanes
                 if wall_lo <= lane[0] and lane[1] <= wall_hi
                 and not any(o[1] > x_lo and o[3] > lane[0] and o[2] < lane[1]
                             and o[4] > lane[2] for o in others))


def open_lanes(others: list[Footprint], region: Region, jambs: tuple[float, float]
               ) -> list[Footprint]:
    """``others`` with only the lanes that are still open (see ``_clear_lanes``): an item
    whose every lane is taken is out of reach already, and the lanes another item lost
    need no protecting."""
    return [(*o[:5], _clear_lanes(o[0], o[5], region, others[:k] + others[k + 1:], jambs))
            for k, o in enumerate(others)]


def _lane_free(spot: tuple[float, float, float], shape: ItemShape, region: Region,
               others: list[Footprint], jambs: tuple[float, float] = (0.0, 0.0)) -> bool:
    """Whether an item at ``spot`` has one of its ``hand_lanes`` to the region's front edge
    clear (``_clear_lanes``), and leaves every other item one of its open lanes (``others``
    from ``open_lanes``)."""
    x, y, yaw = spot
    hx, hy = half_footprint(shape, yaw)
    if not _clear_lanes(x - hx, hand_lanes(shape, y, hy), region, others, jambs):
        return False
    return not _blocks_lanes(spot, shape, others)


def _blocks_lanes(spot: tuple[float, float, float], shape: ItemShape,
                  others: list[Footprint]) -> bool:
    """Whether an item at ``spot`` stands in front of another item in every one of its
    (open) lanes."""
    x, y, yaw = spot
    hx, hy = half_footprint(shape, yaw)
    height = shape.size[2]
    for x_lo, _x_hi, _y_lo, _y_hi, _height, lanes in others:
        if lanes and x + hx > x_lo and all(y + hy > lo and y - hy < hi and height > floor
                                           for lo, hi, floor in lanes):
            return True
    return False


STACKABLE = ("box", "tray", "cushion")


def _stack_spot(geo: GeometricScene, holder: str, relation: str, shape: ItemShape, accept
                ) -> np.ndarray | None:
    """On top of a stack of the same class on/in ``holder`` (plates on plates), when no spot
    on the bare shelf or surface is left."""
    if shape.family not in STACKABLE:
        return None
    tops: dict[tuple[float, float], tuple[float, np.ndarray]] = {}
    for other, pose in geo.item_poses.items():
        if other not in geo.in_world or geo.shapes[other].cls != shape.cls:
            continue
        if geo.support_of(other) != (holder, relation):
            continue
        key = (round(float(pose[0, 3]), 2), round(float(pose[1, 3]), 2))
        if key not in tops or pose[2, 3] > tops[key][0]:
            tops[key] = (float(pose[2, 3]), pose)
    for _z, pose in sorted(tops.values(), key=lambda zp: zp[0]):
        up = pose.copy()
        up[2, 3] += shape.size[2] + GAP
        if geo.collides(shape_objects(shape, up)):
            continue
        if accept is not None and not accept(up):
            continue
        return up
    return None


def shape_objects(shape: ItemShape, pose: np.ndarray) -> list:
    """Fresh FCL objects of an item shape at ``pose`` (registered nowhere)."""
    return col.part_objects(shape.parts, pose)


def half_footprint(shape: ItemShape, yaw: float) -> tuple[float, float]:
    """Half the depth (x) and width (y) of the box an item turned by ``yaw`` covers on its
    support, in the support's frame."""
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    sx, sy = shape.size[0], shape.size[1]
    return (c * sx + s * sy) / 2, (s * sx + c * sy) / 2


def spot_half(shape: ItemShape, yaw: float) -> tuple[float, float]:
    """``half_footprint``, but a dish covers only its circle, whatever its heading (the
    scene's build keeps the box: its spots, at square headings inside, are the same)."""
    if shape.family == "dish":
        r = min(shape.size[0], shape.size[1]) / 2
        return r, r
    return half_footprint(shape, yaw)


# The cosine of the tilt below which an item counts as upright: an item let go settles a few
# hundredths of a radian off (a put accepts 0.08), a plate on edge is a quarter turn off.
UPRIGHT = math.cos(0.15)


def resting_half(shape: ItemShape, rotation: np.ndarray, round_dish: bool = False
                 ) -> tuple[float, float, float]:
    """Half the x, y and z extent, in the frame ``rotation`` is given in, of an item's box
    turned by ``rotation``: ``half_footprint`` and half the height for an upright item, the
    turned box for one that is not (a plate standing on edge is 0.24 m tall, 3 cm deep),
    or for a dish its turned disc (upright too with ``round_dish``, ``spot_half``)."""
    if rotation[2, 2] > UPRIGHT:
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
        hx, hy = spot_half(shape, yaw) if round_dish else half_footprint(shape, yaw)
        return hx, hy, shape.half_height
    if shape.family == "dish":
        normal = np.abs(rotation[:, 2])  # the disc's axis
        radius = min(shape.size[0], shape.size[1]) / 2
        half = radius * np.sqrt(np.clip(1.0 - normal ** 2, 0.0, 1.0)) + shape.half_height * normal
        return float(half[0]), float(half[1]), float(half[2])
    half = np.abs(rotation) @ (np.asarray(shape.size, dtype=float) / 2)
    return float(half[0]), float(half[1]), float(half[2])


def edge_rotations() -> list[np.ndarray]:
    """Orientations, in a holder's frame, of a dish standing on edge with its well to the
    front (the holder's +x): the rim's ring of ``DISH_SEGMENTS`` flat boxes stands on one of
    them, as a plate stands in a rack. A rim pinch from above then comes in level from the
    front, and plates stand one behind the other 3 cm deep, where flat each takes 0.24 m
    of a level that an arm reaches 0.3 m into."""
    face_front = tf.rot_y(math.pi / 2)  # the item's z (out of its well) to the front
    return [face_front @ tf.rot_z(-2 * math.pi * k / DISH_SEGMENTS)
            for k in range(DISH_SEGMENTS)]


SIDE_PINCH = 0.5  # a pinch on edge at most this fraction of the radius above or below mid-height


def find_edge_spot(geo: GeometricScene, holder: str, shape: ItemShape,
                   rng: np.random.Generator, regions: tuple[Region, ...], tries: int = 60,
                   accept=None, back_first: bool = True, grasp: Grasp | None = None
                   ) -> np.ndarray | None:
    """A collision-free pose inside ``holder`` for a dish standing on edge (``edge_rotations``)
    on one of ``regions``, or None. Within an arm's reach of the front (``DEEP_REACH``)
    first; then the back-most (``back_first``: the next one goes in front of it, where
    behind it the hand would have to reach past it) or the front-most. ``accept(pose)``:
    a further test (the hand's way in, the physics check). ``grasp``: only the rotations
    that have its pinch at the side of the rim (``SIDE_PINCH``): at the top, the palm, 20
    cm along the closing axis, would stand 10 cm over the plate, above a 0.3 m level."""
    frame = geo.frames[holder]
    radius = min(shape.size[0], shape.size[1]) / 2
    rotations = [r for r in edge_rotations() if grasp is None
                 or abs(float((r @ grasp.item_T_grasp[:3, 3])[2])) <= SIDE_PINCH * radius]
    depth = shape.size[2] / 2  # the dish's height is its depth now
    for region in regions:
        if 2 * radius + GAP > region.clearance:
            continue
        edge = region.center[0] + region.half[0]
        low = frame[2, 3] + region.center[2] < LOW_LEVEL
        rx, ry = region.half[0] - depth, region.half[1] - radius
        if rx < 0 or ry < 0:
            continue
        spots = [(region.center[0] + float(rng.uniform(-rx, rx)),
                  region.center[1] + float(rng.uniform(-ry, ry)),
                  int(rng.integers(len(rotations)))) for _ in range(tries)]
        spots.sort(key=lambda sp: (edge - sp[0] > DEEP_REACH[low],
                                   round(sp[0] / 0.01) * (1 if back_first else -1)))
        for x, y, k in spots:
            # (the flat box at the bottom of the ring is ``radius`` from the centre)
            pose = frame @ tf.make(rotations[k], (x, y, region.center[2] + radius + GAP))
            if geo.collides(shape_objects(shape, pose)):
                continue
            if accept is not None and not accept(pose):
                continue
            return pose
    return None
