"""Furniture with real interiors, generated from the catalogue flags and the layout's box.

A piece is described in its own frame (origin at the bounding-box centre, local x its front):
- the *carcass*, static parts: a container is hollow (bottom, top, back, two sides, shelves
  between its levels), a table is a top on four legs, a counter or a bed a solid block, the sink
  a cabinet with a basin on one side and a drainboard on the other;
- *door leaves*, each turning about a vertical hinge at a front corner (two leaves on wide
  pieces), with a bar handle near the free edge; side-hinged doors on every openable, the
  dishwasher and oven included, so the robot can stand in front while a door is open;
- a *button* on a control strip beside the door of a switchable appliance;
- *support regions*: rectangles items stand on, one per interior level (``inside``) or the top
  (``on``). The interior levels are those of ``symplan.world.placement`` (walls of ``WALL``, the
  catalogue's ``interior`` and ``shelves``), so a symbolic slot lies in the region it names.

The whole piece is inset by ``INSET`` from its box so that flush neighbours (a microwave standing
on a cabinet, a counter against a wall) touch without interpenetrating.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from symplan.geometry import transforms as tf
from symplan.geometry.shapes import Part, box, cylinder
from symplan.world.scene import SURFACE_MARGIN, WALL, Furniture

INSET = 0.002
PLINTH = 0.12  # metres: no interior level lower than this above the floor
BASIN_DEPTH = 0.20  # metres: a sink's basin, rim to bottom
PANEL = 0.02  # side, back, shelf thickness
DOOR = 0.02  # leaf thickness
OPEN_ANGLE = math.pi / 2  # a leaf square to the front: how far every opening swings first
# How far a hinge lets a leaf swing at most: kitchen cabinet hinges open 110-170 degrees. Past
# OPEN_ANGLE a leaf folds back beside the piece, out of the space in front of its opening.
WIDEST_ANGLE = math.radians(165)
HANDLE_STANDOFF = 0.035  # gap between the door face and the handle bar
HANDLE_BAR = 0.014
DOUBLE_DOOR_WIDTH = 0.85  # wider openables get two leaves
STILE = HANDLE_STANDOFF + HANDLE_BAR + 0.006  # fixed front strip beside a hinge
STRIP = 0.25  # fraction of an appliance's width its control strip (beside the door) takes

WOOD = (0.62, 0.45, 0.3, 1.0)
WHITE = (0.92, 0.92, 0.9, 1.0)
STEEL = (0.7, 0.72, 0.75, 1.0)
DARK = (0.25, 0.25, 0.28, 1.0)
FABRIC = (0.35, 0.45, 0.6, 1.0)
COLORS = {"fridge": WHITE, "dishwasher": STEEL, "microwave": DARK, "stove": DARK,
          "washingmachine": WHITE, "sink": STEEL, "sofa": FABRIC, "bed": (0.85, 0.85, 0.95, 1),
          "tv": DARK, "toilet": WHITE, "counter": (0.8, 0.78, 0.72, 1),
          "bathroomcounter": (0.85, 0.85, 0.85, 1)}
TABLES = ("kitchentable", "desk", "coffeetable")


@dataclass(frozen=True)
class Leaf:
    """A door leaf: parts in the hinge frame (the leaf closed), turning by ``sign * angle``."""

    hinge: tuple[float, float]  # (x, y) of the hinge axis in the furniture frame
    sign: int
    parts: tuple[Part, ...]
    handle: tuple[float, float, float]  # the bar's centre in the hinge frame
    open_angle: float = OPEN_ANGLE
    widest_angle: float = WIDEST_ANGLE

    def hinge_pose(self, angle: float) -> np.ndarray:
        """Furniture-frame pose of the hinge frame when the leaf is opened by ``angle``."""
        return tf.make(tf.rot_z(self.sign * angle), (self.hinge[0], self.hinge[1], 0.0))


@dataclass(frozen=True)
class Region:
    """A rectangle items stand on: ``center`` is its middle on the supporting face."""

    relation: str  # "on" or "inside"
    level: int
    center: tuple[float, float, float]
    half: tuple[float, float]
    clearance: float  # free height above the face


@dataclass(frozen=True)
class FurnitureModel:
    piece: Furniture
    carcass: tuple[Part, ...]
    leaves: tuple[Leaf, ...]
    regions: tuple[Region, ...]
    button: tuple[float, float, float] | None  # front face point of the switch, furniture frame

    def regions_for(self, relation: str) -> tuple[Region, ...]:
        return tuple(r for r in self.regions if r.relation == relation)

    def open_top(self, relation: str) -> bool:
        """Whether ``relation`` regions are reached from above, as a surface is: an inside
        without doors whose free height reaches over the piece's top (a sink's basin), not
        a shelf entered from the front."""
        if relation == "on":
            return True
        top = self.piece.size[2] / 2
        return not self.leaves and any(r.center[2] + r.clearance > top + 0.05
                                       for r in self.regions_for(relation))


def furniture_model(piece: Furniture) -> FurnitureModel:
    cls = piece.cls
    d, w, h = (s - 2 * INSET for s in piece.size)
    color = COLORS.get(cls.name, WOOD)
    if cls.name == "sink":
        return _sink(piece, d, w, h)
    if cls.container:
        return _container(piece, d, w, h, color)
    if cls.name in TABLES or (cls.surface and cls.name.endswith("table")):
        carcass = _table(d, w, h, color)
    elif cls.name == "chair":
        carcass = _chair(d, w, h, color)
    elif cls.name == "toilet":
        carcass = (box(d * 0.35, w, h, at=(-d / 2 + d * 0.175, 0, 0), color=color),
                   box(d * 0.6, w * 0.9, h * 0.5, at=(d * 0.2, 0, -h / 4), color=color))
    else:
        carcass = (box(d, w, h, color=color),)
    regions = ()
    if cls.surface:
        regions = (_top_region(piece, h),)
    return FurnitureModel(piece, carcass, (), regions, None)


def _top_region(piece: Furniture, h: float) -> Region:
    m = SURFACE_MARGIN
    return Region("on", 0, (0.0, 0.0, h / 2), (piece.size[0] / 2 - m, piece.size[1] / 2 - m), 1.0)


def _table(d: float, w: float, h: float, color) -> tuple[Part, ...]:
    top = 0.04
    leg = 0.05
    parts = [box(d, w, top, at=(0, 0, h / 2 - top / 2), color=color)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(box(leg, leg, h - top, at=(sx * (d / 2 - leg), sy * (w / 2 - leg),
                                                  -top / 2), color=color))
    return tuple(parts)


def _chair(d: float, w: float, h: float, color) -> tuple[Part, ...]:
    seat = min(-h / 2 + 0.45, h / 2 - 0.1)  # seat height in the chair frame
    leg, slab = 0.04, 0.04
    parts = [box(d, w, slab, at=(0, 0, seat - slab / 2), color=color),
             box(0.04, w, h / 2 - seat, at=(-d / 2 + 0.02, 0, (seat + h / 2) / 2), color=color)]
    leg_h = seat - slab + h / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(box(leg, leg, leg_h, at=(sx * (d / 2 - leg), sy * (w / 2 - leg),
                                                  -h / 2 + leg_h / 2), color=color))
    return tuple(parts)


def _levels(piece: Furniture, h: float) -> tuple[float, float, float]:
    """Interior bottom z, top z and level height, as ``placement.interior`` defines them,
    except that the lowest level stands at least ``PLINTH`` above the floor (a kitchen base
    cabinet's toe kick): a hand on an arm whose shoulder is half a metre up cannot reach in
    at ankle height. The levels keep their number and share the rest of the height."""
    lo, hi = piece.cls.interior
    H = piece.size[2]
    bottom = -H / 2 + H * lo
    top = -H / 2 + H * hi
    floor = -piece.center[2]  # the floor in the furniture frame
    if floor + 0.01 >= -H / 2 and bottom < floor + PLINTH < top - 0.2:
        bottom = floor + PLINTH
    return bottom, top, (top - bottom) / max(piece.cls.shelves, 1)


def _container(piece: Furniture, d: float, w: float, h: float, color) -> FurnitureModel:
    cls = piece.cls
    bottom, top, level_h = _levels(piece, h)
    front = d / 2 - (DOOR + 0.004 if cls.openable else 0.0)  # where the carcass ends
    back = -d / 2
    depth = front - back
    cx = (front + back) / 2
    parts = [
        box(depth, w, bottom - (-h / 2), at=(cx, 0, (-h / 2 + bottom) / 2), color=color),
        box(depth, w, h / 2 - top, at=(cx, 0, (top + h / 2) / 2), color=color),
        box(PANEL, w, top - bottom, at=(back + PANEL / 2, 0, (bottom + top) / 2), color=color),
        box(depth - PANEL, PANEL, top - bottom,
            at=(cx + PANEL / 2, -w / 2 + PANEL / 2, (bottom + top) / 2), color=color),
        box(depth - PANEL, PANEL, top - bottom,
            at=(cx + PANEL / 2, w / 2 - PANEL / 2, (bottom + top) / 2), color=color),
    ]
    for k in range(1, max(cls.shelves, 1)):
        z = bottom + k * level_h
        parts.append(box(depth - PANEL, w - 2 * PANEL, PANEL,
                         at=(cx + PANEL / 2, 0, z - PANEL / 2), color=color, role="shelf"))
    ix, iy = piece.size[0] / 2 - WALL, piece.size[1] / 2 - WALL
    regions = []
    for k in range(max(cls.shelves, 1)):
        z = bottom + k * level_h
        clearance = level_h - (PANEL if k < cls.shelves - 1 else 0.0)
        regions.append(Region("inside", k, (0.0, 0.0, z), (ix, iy), clearance))
    leaves: list[Leaf] = []
    button = None
    if cls.openable:
        span_lo, span_hi = -w / 2, w / 2
        if cls.switchable:
            strip = STRIP * w
            span_hi = w / 2 - strip
            parts.append(box(DOOR, strip, h, at=(d / 2 - DOOR / 2, w / 2 - strip / 2, 0),
                             color=DARK))
            bz = _handle_z(piece, h)
            button = (d / 2 + 0.012, w / 2 - strip / 2, bz)
            parts.append(box(0.024, 0.04, 0.04, at=(d / 2 + 0.01, w / 2 - strip / 2, bz),
                             color=(0.8, 0.15, 0.1, 1), role="button"))
        n = 2 if span_hi - span_lo > DOUBLE_DOOR_WIDTH else 1
        # A stile beside each hinge: an open leaf then stands inside the piece's width with its
        # handle too, so open doors of neighbours never meet.
        for k in range(n):
            y = span_lo + STILE / 2 if k == 0 else span_hi - STILE / 2
            parts.append(box(DOOR, STILE, h, at=(d / 2 - DOOR / 2, y, 0), color=color))
        span_lo, span_hi = span_lo + STILE, span_hi - (STILE if n == 2 else 0.0)
        span = span_hi - span_lo
        leaf_w = span / n - 0.004
        hz = _handle_z(piece, h)
        door_color = tuple(min(1.0, c * 1.08) for c in color[:3]) + (1.0,)
        for k in range(n):
            if k == 0:  # hinge on the low-y edge, the free edge toward +y, opens by -angle
                hinge, sign, yoff = (d / 2, span_lo), -1, 1.0
            else:
                hinge, sign, yoff = (d / 2, span_hi), 1, -1.0
            leaf_parts = [box(DOOR, leaf_w, h - 0.004, at=(-DOOR / 2, yoff * leaf_w / 2, 0),
                              color=door_color, role="door")]
            hy = yoff * (leaf_w - 0.05)
            bar_x = HANDLE_STANDOFF + HANDLE_BAR / 2
            bar_h = min(0.16, 0.5 * h)
            leaf_parts += [
                box(HANDLE_BAR, HANDLE_BAR, bar_h, at=(bar_x, hy, hz), color=STEEL,
                    role="handle"),
                box(HANDLE_STANDOFF, 0.01, 0.01,
                    at=(HANDLE_STANDOFF / 2, hy, hz + bar_h / 2 - 0.005), color=STEEL,
                    role="handle"),
                box(HANDLE_STANDOFF, 0.01, 0.01,
                    at=(HANDLE_STANDOFF / 2, hy, hz - bar_h / 2 + 0.005), color=STEEL,
                    role="handle"),
            ]
            leaves.append(Leaf(hinge, sign, tuple(leaf_parts), (bar_x, hy, hz)))
    return FurnitureModel(piece, tuple(parts), tuple(leaves), tuple(regions), button)


def door_span(model: FurnitureModel) -> tuple[float, float] | None:
    """Lateral limits (furniture-frame y) of a piece's door opening with its leaves fully
    open, as its parts stand: from the inner face of a leaf open beside its hinge (the leaf
    stands ``DOOR`` thick in front of the stile) or a side panel, to the other leaf or the
    control strip. None without leaves. (``scene.leaf_jambs`` measures the stile and leaf
    from the level's side wall, which is ``WALL - INSET`` thick there, not from the piece's
    outer side, so its opening is 3.8 cm narrower on a hinge side than this one.)"""
    if not model.leaves:
        return None
    w = model.piece.size[1] - 2 * INSET
    lo, hi = -w / 2 + PANEL, w / 2 - PANEL
    for leaf in model.leaves:
        if leaf.sign < 0:  # hinged on the low-y edge: open, it stands on the hinge's +y side
            lo = max(lo, leaf.hinge[1] + DOOR)
        else:
            hi = min(hi, leaf.hinge[1] - DOOR)
    if model.button is not None:
        hi = min(hi, w / 2 - STRIP * w)
    return lo, hi


def _handle_z(piece: Furniture, h: float) -> float:
    """Handle height in the furniture frame: about 1 m above the floor, within the door."""
    world_z = min(1.0, piece.center[2] + h / 2 - 0.12)
    world_z = max(world_z, piece.center[2] - h / 2 + 0.12)
    return world_z - piece.center[2]


def _sink(piece: Furniture, d: float, w: float, h: float) -> FurnitureModel:
    """A cabinet whose top holds a basin (low-y side, ``inside``) and a drainboard (``on``).

    The basin is ``BASIN_DEPTH`` deep at most, as kitchen sinks are (18-25 cm): the class's
    interior would make it 40 cm, deeper than a hand reaching down from above gets with its
    wrist still over the rim. It is open at the top only, so hands go in from above
    (``FurnitureModel.open_top``)."""
    bottom, _top, _ = _levels(piece, h)
    bottom = max(bottom, h / 2 - BASIN_DEPTH)
    basin_w = 0.6 * w
    split = -w / 2 + basin_w
    rim = 0.03
    parts = [
        box(d, w, bottom + h / 2, at=(0, 0, (-h / 2 + bottom) / 2), color=WOOD),
        box(d, w / 2 - split, h / 2 - bottom,
            at=(0, (split + w / 2) / 2, (bottom + h / 2) / 2), color=STEEL),  # drainboard
        box(rim, basin_w, h / 2 - bottom, at=(-d / 2 + rim / 2, -w / 2 + basin_w / 2,
                                              (bottom + h / 2) / 2), color=STEEL, role="basin"),
        box(rim, basin_w, h / 2 - bottom, at=(d / 2 - rim / 2, -w / 2 + basin_w / 2,
                                              (bottom + h / 2) / 2), color=STEEL, role="basin"),
        box(d - 2 * rim, rim, h / 2 - bottom, at=(0, -w / 2 + rim / 2, (bottom + h / 2) / 2),
            color=STEEL, role="basin"),
        cylinder(0.012, 0.25, at=(-d / 2 + 0.05, split - 0.06, h / 2 + 0.125), color=STEEL),
    ]
    m = SURFACE_MARGIN
    drain_w = w / 2 - split
    regions = (
        Region("inside", 0, (0.0, -w / 2 + basin_w / 2 + rim / 2, bottom),
               (d / 2 - rim - 0.01, basin_w / 2 - rim / 2 - 0.01), h / 2 - bottom + 0.3),
        Region("on", 0, (0.0, split + drain_w / 2, h / 2),
               (d / 2 - m, drain_w / 2 - m / 2), 1.0),
    )
    return FurnitureModel(piece, tuple(parts), (), regions, None)
