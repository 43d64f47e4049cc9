"""FCL helpers: collision objects from parts, a named broadphase, fast and explaining queries.

The scene keeps every solid in one ``fcl.DynamicAABBTreeCollisionManager``; a query either asks
"does anything collide?" (the planners' inner loop: one C++ call, stops at the first contact) or
"what collides?" (error messages and tests: the names of the owners hit). FCL reports exactly
touching shapes as colliding, which is why furniture is inset and items float a millimetre above
what carries them.

The motion planners' inner loop prefilters in numpy, over many states and pairs at once:
world-aligned boxes (``aabb_pairs``, one axis on every pair, the other two on what is left),
then the separating-axis test of the oriented boxes around every solid (``obb_overlap``; in the
plane, ``rect_overlap``, for boxes that only turn about z). These can only prove that two
solids are apart (each lies inside its box); every pair they cannot clear goes to FCL. In free
space that is no FCL call at all, near furniture a few.
"""

from __future__ import annotations

from collections.abc import Iterable

import fcl
import numpy as np

from symplan.geometry.shapes import Part


def geometry(part: Part) -> fcl.CollisionGeometry:
    if part.kind == "box":
        return fcl.Box(*part.dims)
    if part.kind == "cylinder":
        return fcl.Cylinder(part.dims[0], part.dims[1])
    if part.kind == "sphere":
        return fcl.Sphere(part.dims[0])
    raise ValueError(f"unknown part kind {part.kind!r}")


def convex(vertices: np.ndarray, faces: np.ndarray) -> fcl.Convex:
    flat = np.hstack([np.full((len(faces), 1), 3), faces]).ravel()
    return fcl.Convex(np.asarray(vertices, float), len(faces), flat)


def set_pose(obj: fcl.CollisionObject, pose: np.ndarray) -> None:
    obj.setTransform(fcl.Transform(pose[:3, :3], pose[:3, 3]))


def part_objects(parts: Iterable[Part], pose: np.ndarray) -> list[fcl.CollisionObject]:
    """Fresh FCL objects of ``parts`` (an item's, a door leaf's) with their frame at ``pose``,
    registered in no manager: for a check of where something would be."""
    out = []
    for part in parts:
        obj = fcl.CollisionObject(geometry(part), fcl.Transform())
        set_pose(obj, pose @ part.matrix)
        out.append(obj)
    return out


class NamedObjects:
    """FCL objects that belong to named owners, each with its pose in the owner's frame."""

    def __init__(self) -> None:
        self.by_owner: dict[str, list[tuple[fcl.CollisionObject, np.ndarray]]] = {}
        self.owner_of: dict[int, str] = {}  # id(geometry) -> owner
        self._geoms: list[fcl.CollisionGeometry] = []  # keep geometries alive for owner_of
        # Each object's world pose and the half extents of a box around it (its OBB), for the
        # numpy prefilter and for picking nearby obstacles.
        self.boxes: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def add(self, owner: str, geom: fcl.CollisionGeometry, local: np.ndarray,
            owner_pose: np.ndarray, half: np.ndarray) -> fcl.CollisionObject:
        obj = fcl.CollisionObject(geom, fcl.Transform())
        pose = owner_pose @ local
        set_pose(obj, pose)
        self.by_owner.setdefault(owner, []).append((obj, local))
        self.owner_of[id(geom)] = owner
        self.owner_of[id(obj)] = owner  # checkers name what they hit by the object
        self._geoms.append(geom)
        self.boxes[id(obj)] = (pose, np.asarray(half, float))
        return obj

    def objects(self, owner: str) -> list[fcl.CollisionObject]:
        return [o for o, _ in self.by_owner.get(owner, ())]

    def move(self, owner: str, owner_pose: np.ndarray) -> None:
        for obj, local in self.by_owner.get(owner, ()):
            pose = owner_pose @ local
            set_pose(obj, pose)
            self.boxes[id(obj)] = (pose, self.boxes[id(obj)][1])

    def near(self, point: np.ndarray, radius: float, owners) -> list[fcl.CollisionObject]:
        """Objects of ``owners`` whose bounding sphere comes within ``radius`` of ``point``."""
        objs = [obj for owner in owners for obj, _ in self.by_owner.get(owner, ())]
        if not objs:
            return []
        boxes = [self.boxes[id(obj)] for obj in objs]
        centers = np.array([pose[:3, 3] for pose, _ in boxes])
        spheres = np.linalg.norm(np.array([half for _, half in boxes]), axis=1)
        close = np.linalg.norm(centers - np.asarray(point, float), axis=1) <= radius + spheres
        return [obj for obj, keep in zip(objs, close.tolist(), strict=True) if keep]

    def box_arrays(self, objects: list) -> BoxSet:
        poses = [self.boxes[id(o)][0] for o in objects]
        halves = [self.boxes[id(o)][1] for o in objects]
        return BoxSet.of(poses, halves)


class BoxSet:
    """Oriented boxes as arrays: centres (J, 3), rotations (J, 3, 3), half extents (J, 3)."""

    def __init__(self, centers: np.ndarray, rotations: np.ndarray, halves: np.ndarray) -> None:
        self.centers = centers
        self.rotations = rotations
        self.halves = halves
        self.aabb = aabb_half(rotations, halves)  # half extents of the world-aligned boxes
        self.lo = centers - self.aabb  # corners of the world-aligned boxes
        self.hi = centers + self.aabb

    @classmethod
    def of(cls, poses, halves) -> BoxSet:
        if not poses:
            return cls(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)))
        p = np.asarray(poses, float)
        return cls(p[:, :3, 3].copy(), p[:, :3, :3].copy(), np.asarray(halves, float))

    def __len__(self) -> int:
        return len(self.centers)

    def subset(self, index: np.ndarray) -> BoxSet:
        return BoxSet(self.centers[index], self.rotations[index], self.halves[index])

    def within(self, lo, hi) -> np.ndarray:
        """Indices of the boxes whose world-aligned box meets the region [lo, hi] (x, y, z;
        fewer coordinates leave the others free)."""
        k = len(lo)
        meets = (self.lo[:, :k] <= np.asarray(hi)) & (self.hi[:, :k] >= np.asarray(lo))
        return np.nonzero(meets.all(axis=1))[0]


def aabb_half(rotations: np.ndarray, halves: np.ndarray) -> np.ndarray:
    """Half extents of the axis-aligned boxes around oriented boxes: |R| h."""
    return (np.abs(rotations) @ halves[..., None])[..., 0]


_I1 = np.array([(i + 1) % 3 for i in range(3) for _ in range(3)])
_I2 = np.array([(i + 2) % 3 for i in range(3) for _ in range(3)])
_I0 = np.array([i for i in range(3) for _ in range(3)])
_J0 = np.array([j for _ in range(3) for j in range(3)])
_J1 = (_J0 + 1) % 3
_J2 = (_J0 + 2) % 3


def obb_overlap(ca, ra, ha, cb, rb, hb, eps: float = 1e-9) -> np.ndarray:
    """Separating-axis test of box pairs (arrays with one leading axis, N pairs): True where
    the boxes may touch. Exact for boxes, so a False proves two solids inside them are
    apart; FCL decides every pair this does not rule out. The 15 axes are tested at once."""
    ra_t = np.swapaxes(ra, -1, -2)
    r = ra_t @ rb  # B's axes in A's frame
    ar = np.abs(r) + eps
    ta = (ra_t @ (cb - ca)[..., None])[..., 0]  # B's centre in A's frame
    # A's face axes, then B's.
    out = ~(np.abs(ta) > ha + (ar @ hb[..., None])[..., 0]).any(axis=-1)
    tb = (np.swapaxes(r, -1, -2) @ ta[..., None])[..., 0]
    out &= ~(np.abs(tb) > (np.swapaxes(ar, -1, -2) @ ha[..., None])[..., 0] + hb).any(axis=-1)
    # The nine edge-edge axes.
    lhs = np.abs(ta[..., _I2] * r[..., _I1, _J0] - ta[..., _I1] * r[..., _I2, _J0])
    rhs = (ha[..., _I1] * ar[..., _I2, _J0] + ha[..., _I2] * ar[..., _I1, _J0] +
           hb[..., _J1] * ar[..., _I0, _J2] + hb[..., _J2] * ar[..., _I0, _J1])
    out &= (lhs <= rhs).all(axis=-1)
    return out


def upright(rotations: np.ndarray) -> np.ndarray:
    """Which rotations (N, 3, 3) only turn about z (their z axis is the world's, up or down)."""
    return np.abs(rotations[:, 2, 2]) >= 1.0 - 1e-9


def rect_overlap(ca, c, s, ha, cb, rb, hb, eps: float = 1e-9) -> np.ndarray:
    """The separating-axis test of boxes A, turned by angles with cosine ``c`` and sine ``s``
    about z, against upright boxes B (``upright(rb)``), for pairs whose heights overlap: then
    only the four axes in the plane can separate them. Arrays with one leading axis (N);
    True where they may touch, like ``obb_overlap`` but a quarter of its work."""
    dx, dy = cb[:, 0] - ca[:, 0], cb[:, 1] - ca[:, 1]
    ux, uy, vx, vy = rb[:, 0, 0], rb[:, 1, 0], rb[:, 0, 1], rb[:, 1, 1]
    a1u, a1v = np.abs(c * ux + s * uy) + eps, np.abs(c * vx + s * vy) + eps
    a2u, a2v = np.abs(c * uy - s * ux) + eps, np.abs(c * vy - s * vx) + eps
    hax, hay, hbx, hby = ha[:, 0], ha[:, 1], hb[:, 0], hb[:, 1]
    out = np.abs(c * dx + s * dy) <= hax + hbx * a1u + hby * a1v
    out &= np.abs(c * dy - s * dx) <= hay + hbx * a2u + hby * a2v
    out &= np.abs(ux * dx + uy * dy) <= hbx + hax * a1u + hay * a2u
    out &= np.abs(vx * dx + vy * dy) <= hby + hax * a1v + hay * a2v
    return out


def aabb_pairs(lo: np.ndarray, hi: np.ndarray, obstacles: BoxSet) -> tuple[np.ndarray, ...]:
    """Index tuples (leading indices of the moving boxes..., obstacle) of the world-aligned
    boxes that meet: moving corners ``lo``, ``hi`` (..., 3) against the obstacles'. One axis
    is tested on every pair, the other two only on the pairs that survive it."""
    if len(obstacles) == 0:
        return tuple(np.zeros(0, dtype=int) for _ in range(lo.ndim))
    near = (lo[..., None, 0] <= obstacles.hi[:, 0]) & (hi[..., None, 0] >= obstacles.lo[:, 0])
    idx = np.nonzero(near)
    moving = idx[:-1]
    j = idx[-1]
    keep = ((lo[moving + (1,)] <= obstacles.hi[j, 1]) & (hi[moving + (1,)] >= obstacles.lo[j, 1])
            & (lo[moving + (2,)] <= obstacles.hi[j, 2]) & (hi[moving + (2,)] >= obstacles.lo[j, 2]))
    return tuple(i[keep] for i in idx)


def candidate_pairs(centers: np.ndarray, rotations: np.ndarray, halves: np.ndarray,
                    obstacles: BoxSet) -> tuple[np.ndarray, np.ndarray]:
    """Indices (moving, obstacle) of the box pairs that may touch: bounding spheres first,
    then the separating-axis test on what is left. ``centers`` (m, 3) etc. are the moving
    boxes of one state."""
    if len(obstacles) == 0 or len(centers) == 0:
        empty = np.zeros(0, dtype=int)
        return empty, empty
    reach = aabb_half(rotations, halves)
    near = (np.abs(centers[:, None, :] - obstacles.centers[None, :, :]) <=
            reach[:, None, :] + obstacles.aabb[None, :, :]).all(-1)
    mi, oj = np.nonzero(near)
    if len(mi) == 0:
        return mi, oj
    keep = obb_overlap(centers[mi], rotations[mi], halves[mi], obstacles.centers[oj],
                       obstacles.rotations[oj], obstacles.halves[oj])
    return mi[keep], oj[keep]


def new_manager(objects: Iterable[fcl.CollisionObject] = ()) -> fcl.DynamicAABBTreeCollisionManager:
    manager = fcl.DynamicAABBTreeCollisionManager()
    objs = list(objects)
    if objs:
        manager.registerObjects(objs)
    manager.setup()
    return manager


def any_collision(manager: fcl.DynamicAABBTreeCollisionManager, obj) -> bool:
    """Whether ``obj`` (an object or another manager) touches anything in ``manager``."""
    data = fcl.CollisionData(request=fcl.CollisionRequest())
    manager.collide(obj, data, fcl.defaultCollisionCallback)
    return data.result.is_collision


def contacts(manager: fcl.DynamicAABBTreeCollisionManager, obj, max_contacts: int = 64
             ) -> list[fcl.Contact]:
    request = fcl.CollisionRequest(num_max_contacts=max_contacts, enable_contact=True)
    data = fcl.CollisionData(request=request)
    if obj is None:
        manager.collide(data, fcl.defaultCollisionCallback)
    else:
        manager.collide(obj, data, fcl.defaultCollisionCallback)
    return list(data.result.contacts)


def pair_depth(a: fcl.CollisionObject, b: fcl.CollisionObject) -> float | None:
    """Penetration depth of two objects, or None when they are apart."""
    request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)
    result = fcl.CollisionResult()
    if not fcl.collide(a, b, request, result):
        return None
    return max((c.penetration_depth for c in result.contacts), default=0.0)
