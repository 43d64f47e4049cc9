"""Primitive parts, the generated item shapes per class, and grasps on them.

Everything solid in a scene is a list of ``Part``s: boxes, cylinders and spheres with a pose in
their owner's frame. The same list becomes the PyBullet collision shape, the FCL collision
objects and (merged with trimesh) the visual mesh, so the physics, the collision checker and the
pictures can never disagree about where something is. Primitives only, because PyBullet turns any
dynamic mesh into its convex hull: a hollow thing is built from several parts instead.

Items are generated per class from the catalogue size (the bounding box): a plate, a bowl or a
pancake (on its plate) a shallow dish, a wine glass a foot, stem and bowl, a packaged chicken a
tray with a lip to pinch. A class
this module does not know is a box of its catalogue size, so classes added as data still work.
Grasps come with the shape: each family knows where a parallel gripper can hold it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import trimesh

from symplan.geometry import transforms as tf

MAX_GRASP_WIDTH = 0.075  # the Panda gripper opens to 0.08 m; keep 5 mm to spare
HAND_HALF_THICKNESS = 0.032  # the Panda hand's hull, either side of the fingers' plane
GRIPPABLE = 0.07  # what a round or boxy item is narrowed to when its box is wider
NARROW_UP_TO = 0.11  # boxes at most this wide across are narrowed; wider ones get a seam
SEAM = 0.01  # thickness of the pinchable seam / lip of items too wide to grasp whole


@dataclass(frozen=True)
class Part:
    """One primitive solid. ``dims``: box (sx, sy, sz) full extents; cylinder (radius, height)
    along local z; sphere (radius,)."""

    kind: str
    dims: tuple[float, ...]
    pose: tuple[tuple[float, ...], ...] = tuple(map(tuple, np.eye(4)))  # 4x4, owner frame
    color: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    role: str = ""  # "door", "handle", "button", "shelf", "basin"...: what primitives look for

    @property
    def matrix(self) -> np.ndarray:
        return np.array(self.pose)

    def mesh(self) -> trimesh.Trimesh:
        """The part as a triangle mesh in its owner's frame."""
        if self.kind == "box":
            m = trimesh.creation.box(extents=self.dims)
        elif self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=self.dims[0], height=self.dims[1], sections=20)
        elif self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=2, radius=self.dims[0])
        else:
            raise ValueError(f"unknown part kind {self.kind!r}")
        m.apply_transform(self.matrix)
        return m

    def half_extents(self) -> np.ndarray:
        """Half extents of the part's own axis-aligned box (in the part frame)."""
        if self.kind == "box":
            return np.array(self.dims) / 2
        if self.kind == "cylinder":
            return np.array([self.dims[0], self.dims[0], self.dims[1] / 2])
        return np.array([self.dims[0]] * 3)

    def radius(self) -> float:
        """Radius of a sphere about the part's centre that contains it."""
        return float(np.linalg.norm(self.half_extents()))

    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.dims))
        if self.kind == "cylinder":
            return math.pi * self.dims[0] ** 2 * self.dims[1]
        return 4 / 3 * math.pi * self.dims[0] ** 3


def box(sx: float, sy: float, sz: float, at=(0.0, 0.0, 0.0), color=(0.7, 0.7, 0.7, 1.0),
        role: str = "", rotation: np.ndarray | None = None) -> Part:
    return Part("box", (sx, sy, sz), _rows(tf.make(rotation, at)), color, role)


def cylinder(radius: float, height: float, at=(0.0, 0.0, 0.0), color=(0.7, 0.7, 0.7, 1.0),
             role: str = "", rotation: np.ndarray | None = None) -> Part:
    return Part("cylinder", (radius, height), _rows(tf.make(rotation, at)), color, role)


def sphere(radius: float, at=(0.0, 0.0, 0.0), color=(0.7, 0.7, 0.7, 1.0), role: str = "") -> Part:
    return Part("sphere", (radius,), _rows(tf.translation(*at)), color, role)


def _rows(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in m)


def merged_mesh(parts: list[Part]) -> trimesh.Trimesh:
    return trimesh.util.concatenate([p.mesh() for p in parts])


@lru_cache(maxsize=1024)
def _flat_primitive(kind: str, dims: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """A primitive's triangles as (vertices (3n, 3), normals (3n, 3)), one normal per face."""
    m = Part(kind, dims).mesh()
    tri = m.vertices[m.faces].reshape(-1, 3)
    normals = np.repeat(m.face_normals, 3, axis=0)
    return tri, normals


def visual_arrays(parts: list[Part]) -> tuple[list, list, list]:
    """Vertices, indices and normals of the parts' triangles, flat-shaded, for PyBullet's
    ``createVisualShape(GEOM_MESH, ...)``. Trimesh makes each primitive once per size."""
    verts, norms = [], []
    for p in parts:
        tri, normals = _flat_primitive(p.kind, p.dims)
        m = p.matrix
        verts.append(tri @ m[:3, :3].T + m[:3, 3])
        norms.append(normals @ m[:3, :3].T)
    v = np.concatenate(verts)
    return v.tolist(), list(range(len(v))), np.concatenate(norms).tolist()


def parts_bounds(parts: list[Part]) -> np.ndarray:
    """(2, 3) array: min and max corner of the parts' axis-aligned box in the owner frame."""
    corners = []
    for p in parts:
        h = p.half_extents()
        m = p.matrix
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    corners.append(m[:3, :3] @ (h * (sx, sy, sz)) + m[:3, 3])
    c = np.array(corners)
    return np.stack([c.min(axis=0), c.max(axis=0)])


# ----------------------------------------------------------------------------- items

# Which generated shape each shipped class gets; anything else is a "box".
ITEM_FAMILIES = {
    "plate": "dish", "pancake": "dish", "bowl": "dish",
    "waterglass": "cylinder", "candle": "cylinder", "cupcake": "cupcake", "mug": "mug",
    "wineglass": "goblet", "cutleryfork": "fork", "apple": "sphere", "banana": "rod",
    "toothbrush": "rod", "chicken": "tray", "pillow": "cushion",
}
ITEM_COLORS = {
    "plate": (0.95, 0.95, 0.92, 1), "pancake": (0.85, 0.65, 0.3, 1), "bowl": (0.9, 0.9, 0.95, 1),
    "waterglass": (0.7, 0.85, 0.95, 0.8), "wineglass": (0.75, 0.85, 0.95, 0.8),
    "milk": (0.98, 0.98, 0.98, 1), "chicken": (0.95, 0.8, 0.6, 1), "cupcake": (0.8, 0.4, 0.5, 1),
    "poundcake": (0.9, 0.75, 0.45, 1), "cutleryfork": (0.75, 0.75, 0.78, 1),
    "apple": (0.85, 0.1, 0.1, 1), "banana": (0.95, 0.85, 0.2, 1),
}


@dataclass(frozen=True)
class Grasp:
    """A gripper pose in the item's frame: z is the approach direction (from the gripper into
    the item), y the axis the fingers close along; ``width`` the finger gap when closed."""

    item_T_grasp: np.ndarray
    width: float
    label: str

    @property
    def approach(self) -> np.ndarray:
        return self.item_T_grasp[:3, 2]


@dataclass(frozen=True)
class ItemShape:
    cls: str
    family: str
    size: tuple[float, float, float]
    parts: tuple[Part, ...]
    grasps: tuple[Grasp, ...]

    @property
    def half_height(self) -> float:
        return self.size[2] / 2

    def mass(self) -> float:
        return float(min(2.0, max(0.05, 400.0 * sum(p.volume() for p in self.parts))))

    def footprint_radius(self) -> float:
        return math.hypot(self.size[0], self.size[1]) / 2

    @cached_property
    def front_grasp_tops(self) -> tuple[float | None, float | None]:
        """How high above the item's bottom the highest level grasp (approach horizontal)
        takes it, with the fingers closing horizontally / vertically (None: no such grasp).
        The scene's hand lanes depend on nothing else of the grasps; computed once, since a
        crowded shelf asks for them at every candidate spot."""
        level = upright = None
        for g in self.grasps:
            a, closing = g.approach, g.item_T_grasp[:3, 1]
            if abs(a[2]) > 0.1:
                continue
            height = float(g.item_T_grasp[2, 3]) + self.size[2] / 2
            if abs(closing[2]) < 0.1:
                level = height if level is None else max(level, height)
            elif abs(closing[2]) > 0.9:
                upright = height if upright is None else max(upright, height)
        return level, upright


def item_shape(cls: str, size: tuple[float, float, float]) -> ItemShape:
    """The generated shape of an item of class ``cls`` whose bounding box is ``size``.

    The item frame has its origin at the bounding-box centre, z up; the item rests on its
    bottom face (z = -size_z / 2). Shapes are immutable and made once per class and size: a
    scene build asks for each of its items' shapes, and a shelf's candidates for theirs.
    """
    return _item_shape(cls, tuple(float(v) for v in size))


@lru_cache(maxsize=256)
def _item_shape(cls: str, size: tuple[float, float, float]) -> ItemShape:
    family = ITEM_FAMILIES.get(cls, "box")
    sx, sy, sz = size
    if family == "box" and min(size) > MAX_GRASP_WIDTH:
        if min(size) <= NARROW_UP_TO:
            # A carton a little too wide to hold: as wide as the gripper allows, across every
            # side that is only a little too wide.
            sx, sy, sz = (GRIPPABLE if MAX_GRASP_WIDTH < d <= NARROW_UP_TO else d
                          for d in size)
        else:
            family = "cushion"  # too wide everywhere: give it a seam to pinch
    color = ITEM_COLORS.get(cls, _class_color(cls))
    bottom = -sz / 2
    parts: list[Part]
    grasps: list[Grasp]
    if family == "dish":
        r = min(sx, sy) / 2
        parts = _dish_parts(r, sz, color)
        grasps = _dish_grasps(r, sz)
    elif family == "cylinder":
        r = min(min(sx, sy) / 2, GRIPPABLE / 2)
        parts = [cylinder(r, sz, color=color)]
        grasps = _side_grasps(2 * r, 0.0) + _top_grasps(2 * r, sz / 2, depth=0.03)
    elif family == "cupcake":
        r = min(sx, sy) / 2
        hb = 0.6 * sz
        parts = [cylinder(0.85 * r, hb, at=(0, 0, bottom + hb / 2), color=(0.9, 0.85, 0.75, 1)),
                 sphere(min(r, (sz - hb) * 1.2), at=(0, 0, bottom + hb), color=color)]
        # High enough on the paper cup that the hand (3.2 cm either side of the grasp point
        # across the fingers' plane) clears the surface the cupcake stands on.
        grasps = _side_grasps(1.7 * r, min(bottom + max(hb / 2, HAND_HALF_THICKNESS + 0.006),
                                           bottom + hb)) + \
            _top_grasps(1.7 * r, bottom + hb, depth=hb / 2)  # fingers around the cup
    elif family == "mug":
        r = min(sy / 2, (sx - 0.03) / 2)
        cx = -sx / 2 + r
        parts = [cylinder(r, sz, at=(cx, 0, 0), color=color),
                 box(sx - 2 * r, 0.012, 0.6 * sz, at=(cx + r + (sx - 2 * r) / 2 - 0.002, 0, 0),
                     color=color, role="handle")]
        grasps = [g for g in _side_grasps(2 * r, 0.0, center=(cx, 0))
                  if g.approach[0] > -0.5]  # not through the handle
    elif family == "goblet":
        r = min(min(sx, sy) / 2, GRIPPABLE / 2)
        foot, stem = 0.008, 0.42 * sz
        bowl = sz - foot - stem
        parts = [cylinder(0.8 * r, foot, at=(0, 0, bottom + foot / 2), color=color),
                 cylinder(0.006, stem, at=(0, 0, bottom + foot + stem / 2), color=color),
                 cylinder(r, bowl, at=(0, 0, sz / 2 - bowl / 2), color=color)]
        grasps = _side_grasps(0.012, bottom + foot + 0.6 * stem) + \
            _side_grasps(2 * r, sz / 2 - bowl / 2)
    elif family == "fork":
        # The handle rises off the table (a real fork's handle is bent up), resting on the
        # head and on a knuckle at its end: fingers closing on it from above stay clear of
        # the surface (the hand's hull reaches 7 mm past the grasp point).
        handle = 0.6 * sx
        hz = bottom + 0.75 * sz  # the raised handle's centre
        parts = [box(handle, 0.35 * sy, 0.5 * sz, at=(-sx / 2 + handle / 2, 0, hz), color=color),
                 box(0.015, 0.35 * sy, 0.5 * sz, at=(-sx / 2 + 0.0075, 0, bottom + sz / 4),
                     color=color),
                 box(sx - handle, sy, 0.3 * sz, at=(sx / 2 - (sx - handle) / 2, 0,
                                                     bottom + 0.15 * sz), color=color),
                 box(0.02, 0.35 * sy, 0.5 * sz, at=(sx / 2 - (sx - handle) - 0.01, 0,
                                                    bottom + sz / 2), color=color)]
        grasps = _top_axis_grasps(0.35 * sy, (-sx / 2 + handle / 2, 0, hz)) + \
            _flat_grasps(handle, 0.35 * sy, 0.5 * sz, (-sx / 2 + handle / 2, 0, hz)) + \
            _handle_end_grasps(0.35 * sy, (-sx / 2 + BOX_PITCH_DEPTH, 0, hz))
    elif family == "sphere":
        r = min(0.9 * min(size), GRIPPABLE) / 2
        parts = [sphere(r, at=(0, 0, bottom + r), color=color)]
        grasps = _side_grasps(2 * r, bottom + r) + _top_grasps(2 * r, bottom + 2 * r, depth=0.03)
    elif family == "rod":
        r = min(sy, sz) / 2
        parts = [cylinder(r, sx, rotation=tf.rot_y(math.pi / 2), at=(0, 0, bottom + r),
                          color=color)]
        # Fingers from above close at least 14 mm over the surface (the hand's hull reaches
        # 7 mm past the grasp point): above the axis of a thin rod.
        grasps = _top_axis_grasps(2 * r, (0, 0, bottom + min(max(r, 0.014), 1.8 * r))) + \
            _flat_grasps(sx, 2 * r, 2 * r, (0, 0, bottom + r))
    elif family == "tray":
        inset = 0.025
        body_h = sz - SEAM
        parts = [box(sx - 2 * inset, sy - 2 * inset, body_h, at=(0, 0, bottom + body_h / 2),
                     color=color),
                 box(sx, sy, SEAM, at=(0, 0, sz / 2 - SEAM / 2), color=(0.9, 0.9, 0.9, 1))]
        grasps = _edge_grasps(sx, sy, sz / 2 - SEAM / 2, SEAM, depth=0.015)
    elif family == "cushion":
        inset = 0.03
        parts = [box(sx - 2 * inset, sy - 2 * inset, sz, color=color),
                 box(sx, sy, SEAM, color=color)]
        grasps = _edge_grasps(sx, sy, 0.0, SEAM, depth=0.02)
    else:
        parts = [box(sx, sy, sz, color=color)]
        grasps = _box_grasps((sx, sy, sz))
    return ItemShape(cls, family, (sx, sy, sz) if family == "box" else size, tuple(parts),
                     tuple(grasps))


def _class_color(cls: str) -> tuple[float, float, float, float]:
    h = sum(ord(c) * (i + 1) for i, c in enumerate(cls))
    return (0.3 + (h % 7) / 10, 0.3 + (h // 7 % 7) / 10, 0.3 + (h // 49 % 7) / 10, 1.0)


def grasp_frame(point, approach, closing) -> np.ndarray:
    """The gripper frame at ``point`` approaching along ``approach``, closing along ``closing``."""
    z = np.asarray(approach, float)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, float)
    y = y - np.dot(y, z) * z
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return tf.make(np.stack([x, y, z], axis=1), point)


def _pair(point, approach, closing, width, label) -> list[Grasp]:
    """The grasp and its 180-degree roll twin (same fingers, swapped): more IK options."""
    closing = np.asarray(closing, float)
    return [Grasp(grasp_frame(point, approach, closing), width, label),
            Grasp(grasp_frame(point, approach, -closing), width, label + "~")]


SIDE_PITCHES = (0.0, math.radians(40))  # approach angles below horizontal of side grasps


def _side_grasps(width: float, z: float, center=(0.0, 0.0), n: int = 8,
                 pitches: tuple[float, ...] = SIDE_PITCHES) -> list[Grasp]:
    """Approaches toward a vertical axis, level or pitched down (the wrist above the item:
    into a basin, or onto a low item over a counter's edge), fingers closing horizontally
    across the axis, so the contacts are the same two points whatever the pitch."""
    if width > MAX_GRASP_WIDTH:
        return []
    out: list[Grasp] = []
    for pitch in pitches:
        c, s = math.cos(pitch), math.sin(pitch)
        tag = "" if pitch == 0.0 else f"p{round(math.degrees(pitch))}"
        for k in range(n):
            th = 2 * math.pi * k / n
            out += _pair((center[0], center[1], z), (-c * math.cos(th), -c * math.sin(th), -s),
                         (-math.sin(th), math.cos(th), 0.0), width, f"side{k}{tag}")
    return out


def _top_grasps(width: float, top: float, depth: float, n: int = 4) -> list[Grasp]:
    """Downward approaches at the top of a vertical axis, fingers at ``n`` headings."""
    if width > MAX_GRASP_WIDTH:
        return []
    out: list[Grasp] = []
    for k in range(n):
        th = math.pi * k / n
        out.append(Grasp(grasp_frame((0, 0, top - depth), (0, 0, -1),
                                     (math.cos(th), math.sin(th), 0)), width, f"top{k}"))
    return out


def _top_axis_grasps(width: float, point) -> list[Grasp]:
    """Downward approaches on an object lying along x: fingers close across it (along y)."""
    return _pair(point, (0, 0, -1), (0, 1, 0), width, "top")


def _flat_grasps(length: float, width: float, thickness: float, center) -> list[Grasp]:
    """Horizontal approaches on a thin object lying along x (a fork handle, a toothbrush):
    from both ends and both sides, fingers closing vertically across its thickness."""
    if thickness > MAX_GRASP_WIDTH:
        return []
    out: list[Grasp] = []
    cx, cy, cz = center
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1)):
        half = (length, width)[axis] / 2
        depth = min(0.02, half)
        point = [cx, cy, cz]
        point[axis] += sign * (half - depth)
        approach = [0.0, 0.0, 0.0]
        approach[axis] = -sign
        out += _pair(point, approach, (0, 0, 1), thickness, f"flat{axis}{'+-'[sign < 0]}")
    return out


def _handle_end_grasps(width: float, point) -> list[Grasp]:
    """From the free end of a handle lying along x, pitched ``BOX_PITCH`` down, the fingers
    closing horizontally across it: a fork taken so has its wrist low behind it, not 0.2 m
    above (which no microwave or dishwasher level has room for), and the hand slides in
    along the handle."""
    c, s = math.cos(BOX_PITCH), math.sin(BOX_PITCH)
    return _pair(point, (c, 0.0, -s), (0, 1, 0), width,
                 f"end-p{round(math.degrees(BOX_PITCH))}")


# Dishes that may be put standing on edge, as a rack holds plates (``scene.find_edge_spot``):
# not a pancake, which is food on its plate.
STANDS_ON_EDGE = frozenset({"plate"})
DISH_WALL = 0.01  # radial thickness of a dish's rim wall
DISH_BASE = 0.006  # thickness of its floor
DISH_SEGMENTS = 12  # boxes the rim wall is built from (PyBullet has no ring primitive)
DISH_PINCH = 0.012  # how far below the rim's top the fingers' closing line runs
DISH_PITCH = math.radians(70)  # a pitched rim pinch: the approach this far off vertical
# ... closes a little higher on the wall: the tilted fingertips reach lower than upright ones,
# and 12 mm down they would graze the shelf beside the dish.
DISH_PINCH_PITCHED = 0.007
# The fingertips reach this far below the closing line, upright / pitched: a dish lower than a
# plate (a pancake's, 2 cm) is pinched nearer its top so that the outer finger stays
# ``TIP_CLEAR`` over the support.
TIP_BELOW = (0.011, 0.019)
TIP_CLEAR = 0.003


def _dish_parts(r: float, height: float, color) -> list[Part]:
    """A plate or bowl as what it is, a shallow dish: a thin floor inside a rim wall that
    stands up to the full height. The rim is what a hand pinches (one finger in the well, one
    outside), and the well is the room the inner finger needs; a solid disc has neither.
    The wall is a ring of boxes: PyBullet turns a dynamic mesh into its convex hull."""
    bottom = -height / 2
    rc = r - DISH_WALL / 2
    seg = 2 * rc * math.tan(math.pi / DISH_SEGMENTS) + 0.002  # closes the corners
    parts = [cylinder(r - DISH_WALL, DISH_BASE, at=(0, 0, bottom + DISH_BASE / 2), color=color)]
    for k in range(DISH_SEGMENTS):
        th = 2 * math.pi * k / DISH_SEGMENTS
        parts.append(box(DISH_WALL, seg, height, at=(rc * math.cos(th), rc * math.sin(th), 0.0),
                         rotation=tf.rot_z(th), color=color))
    return parts


def _dish_grasps(r: float, height: float, n: int = 8) -> list[Grasp]:
    """Rim pinches from above: the hand comes down over the rim and closes radially across
    the wall, ``DISH_PINCH`` below its top, as a person takes a plate off a shelf by its edge.
    The fingertips (11 mm past the closing line) stay over the dish's floor, and the hand's
    open fingers (7 cm either side across the wall) stay within the dish's height of the
    support: nothing needs room under or beside the dish but the outer finger. A dish lower
    than a plate is pinched nearer its top (``TIP_BELOW``), and too low for a pitched pinch it
    has only the upright ones."""
    rc = r - DISH_WALL / 2
    top = height / 2  # the rim's top in the item frame (origin at the bounding-box centre)
    pinch = min(DISH_PINCH, height - TIP_BELOW[0] - TIP_CLEAR)
    pinch_pitched = min(DISH_PINCH_PITCHED, height - TIP_BELOW[1] - TIP_CLEAR)
    out: list[Grasp] = []
    for k in range(n):
        th = 2 * math.pi * k / n
        d = (math.cos(th), math.sin(th), 0.0)
        out += _pair((rc * d[0], rc * d[1], top - pinch), (0, 0, -1), d, DISH_WALL,
                     f"rim{k}")
    if pinch_pitched < 0.004:
        return out
    # The same pinches with the hand pitched along the rim (the fingers still close radially
    # across the wall): the wrist then leans back over the hand instead of standing above
    # it, 11 cm lower, so a plate on a 0.3 m shelf level can be taken from the front.
    pc, ps = math.cos(DISH_PITCH), math.sin(DISH_PITCH)
    for k in range(n):
        th = 2 * math.pi * k / n
        d = (math.cos(th), math.sin(th), 0.0)
        for sign, tag in ((1, "a"), (-1, "b")):
            t = (-sign * math.sin(th), sign * math.cos(th))
            out += _pair((rc * d[0], rc * d[1], top - pinch_pitched),
                         (ps * t[0], ps * t[1], -pc), d, DISH_WALL,
                         f"rim{k}{tag}p{round(math.degrees(DISH_PITCH))}")
    return out


def _edge_grasps(sx: float, sy: float, z: float, thickness: float, depth: float) -> list[Grasp]:
    """Horizontal approaches at the middle of each side edge, pinching a flat seam or lip."""
    out: list[Grasp] = []
    for axis, sign in ((0, 1), (0, -1), (1, 1), (1, -1)):
        half = (sx, sy)[axis] / 2
        point = [0.0, 0.0, z]
        point[axis] = sign * (half - depth)
        approach = [0.0, 0.0, 0.0]
        approach[axis] = -sign
        out += _pair(point, approach, (0, 0, 1), thickness, f"edge{axis}{'+' if sign > 0 else '-'}")
    return out


def _box_grasps(size: tuple[float, float, float]) -> list[Grasp]:
    """For each axis thin enough to close across, approach along the other two (both ways)."""
    out: list[Grasp] = []
    for k in range(3):
        if size[k] > MAX_GRASP_WIDTH:
            continue
        closing = [0.0, 0.0, 0.0]
        closing[k] = 1.0
        for m in range(3):
            if m == k:
                continue
            for sign in (1, -1):
                if m == 2 and sign == -1:
                    continue  # never from below: the item stands on its bottom
                depth = min(size[m] / 2, 0.03)
                point = [0.0, 0.0, 0.0]
                point[m] = sign * (size[m] / 2 - depth)
                approach = [0.0, 0.0, 0.0]
                approach[m] = -sign
                out += _pair(point, approach, closing, size[k], f"box{k}{m}{'+-'[sign < 0]}")
    return out + _pitched_box_grasps(size)


BOX_PITCH = math.radians(40)  # how far below horizontal a pitched grasp of a box comes in
BOX_PITCH_DEPTH = 0.025  # metres the closing line runs inside the top front edge
# Boxes at most this tall get pitched grasps: a level grasp at half the height of a taller
# one (a milk carton) has its wrist clear of the shelf already.
PITCHED_UP_TO = 0.12


def _pitched_box_grasps(size: tuple[float, float, float]) -> list[Grasp]:
    """Approaches from the side pitched ``BOX_PITCH`` down at the top edge, fingers closing
    horizontally across the box. A level grasp of a low box (a pound cake, 7 cm) has the
    wrist below the shelf, and one from above stands the wrist 0.2 m over the box, which a
    0.3 m level (a microwave) has no room for; pitched, the wrist leans back over the hand,
    above the box and in front of it."""
    out: list[Grasp] = []
    if size[2] > PITCHED_UP_TO:
        return out
    c, s = math.cos(BOX_PITCH), math.sin(BOX_PITCH)
    for k in (0, 1):
        if size[k] > MAX_GRASP_WIDTH:
            continue
        m = 1 - k
        closing = [0.0, 0.0, 0.0]
        closing[k] = 1.0
        for sign in (1, -1):
            point = [0.0, 0.0, size[2] / 2 - min(BOX_PITCH_DEPTH, size[2] / 2)]
            point[m] = sign * (size[m] / 2 - min(BOX_PITCH_DEPTH, size[m] / 2))
            approach = [0.0, 0.0, -s]
            approach[m] = -sign * c
            out += _pair(point, approach, closing, size[k],
                         f"box{k}{m}{'+-'[sign < 0]}p{round(math.degrees(BOX_PITCH))}")
    return out
