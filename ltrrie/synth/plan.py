"""Floor plans of the demo homes: storeys, rooms, walls with doors, windows, stairs, and where the furniture and
the small objects on and in it go (what they are: :mod:`ltrrie.synth.catalogue`; their geometry:
:mod:`ltrrie.synth.furniture`). Geometry goes into a :class:`~ltrrie.synth.mesh.MeshBuilder`, identity into a list
of :class:`Instance` (the rows of ``.semantic.txt`` / the O lines of ``.house``).

World frame: Z up, metres; the ground floor's walkable surface is at z = 0, storey k's at k * storey height.
The footprint is [0, W] x [0, D]; walls (``WALL_T`` thick) are centred on the room boundaries.
Furniture is built in a local frame (x width, y depth with the back at +y, z up, origin at the bottom centre)
and turned by multiples of 90 degrees, so every object's oriented box is also its axis-aligned box.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ltrrie.synth.catalogue import (BATHROOM_SHELF, FURNITURE, LARGE_EXTRA, ROOM_FURNITURE, STANDING_BOOK, TARGETS,
                                    TARGETS_FOR)
from ltrrie.synth.categories import ROOM_LABELS, raw_name
from ltrrie.synth.furniture import Obj, Rect, Surface
from ltrrie.synth.mesh import MeshBuilder, Placement, yaw_matrix
from ltrrie.synth.textures import WINDOW_CELL, atlas_cell_uv

WALL_T = 0.12
DOOR_W = 0.9
DOOR_H = 2.05
HALL_W = 2.3
MIN_ROOM = 2.8
TREAD = 0.25

@dataclass
class Instance:
    """One annotated object. ``kind``: structure | receptacle | target | other (the generator's intent; the
    vocabulary decides the class). ``relation``: ("on" | "in", receptacle instance id) for placed targets."""

    id: int
    key: str
    name: str
    kind: str
    region: int
    level: int
    relation: Optional[tuple[str, int]] = None
    obb: Optional[tuple[np.ndarray, np.ndarray, np.ndarray]] = None  # centre, axes (rows), half extents


@dataclass
class Room:
    region: int
    level: int
    kind: str
    rect: Rect
    z: float
    ceiling: float

    @property
    def label(self) -> str:
        return ROOM_LABELS[self.kind]

    def inner(self, margin: float = WALL_T / 2 + 0.03) -> Rect:
        x0, y0, x1, y1 = self.rect
        return x0 + margin, y0 + margin, x1 - margin, y1 - margin


@dataclass
class Door:
    level: int
    rooms: tuple[int, int]  # region ids
    box: tuple[float, float, float, float, float, float]  # opening: xlo ylo zlo xhi yhi zhi


@dataclass
class Plan:
    source: str
    size: str
    footprint: tuple[float, float]
    storey_height: float
    ceiling_height: float
    num_floors: int
    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    instances: list[Instance] = field(default_factory=list)
    stairs: Optional[Rect] = None

    @property
    def stair_steps(self) -> int:
        return math.ceil(self.storey_height / 0.2)  # risers of at most 20 cm

    @property
    def floor_heights(self) -> list[float]:
        return [round(k * self.storey_height, 6) for k in range(self.num_floors)]


def _overlap(a: Rect, b: Rect, margin: float = 0.0) -> bool:
    return a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin


def _inside(a: Rect, b: Rect) -> bool:
    return a[0] >= b[0] - 1e-9 and a[1] >= b[1] - 1e-9 and a[2] <= b[2] + 1e-9 and a[3] <= b[3] + 1e-9


def rect_minus(r: Rect, hole: Rect) -> list[Rect]:
    """``r`` without the part covered by ``hole``, as up to four rectangles."""
    if not _overlap(r, hole):
        return [r]
    x0, y0, x1, y1 = r
    hx0, hy0, hx1, hy1 = max(hole[0], x0), max(hole[1], y0), min(hole[2], x1), min(hole[3], y1)
    out = [(x0, y0, x1, hy0), (x0, hy1, x1, y1), (x0, hy0, hx0, hy1), (hx1, hy0, x1, hy1)]
    return [q for q in out if q[2] - q[0] > 1e-6 and q[3] - q[1] > 1e-6]


# ------------------------------------------------------------------------------------------------------------
class HomeBuilder:
    """Builds one home: call :meth:`build`; then ``mb`` holds the geometry and ``plan`` the identity."""

    def __init__(self, rng: np.random.Generator, source: str, size: str, num_floors: int):
        self.rng = rng
        self.mb = MeshBuilder(rng)
        large = size == "large"
        self.large = large
        W = float(np.round(rng.uniform(14.0, 17.0) if large else rng.uniform(9.5, 11.5), 2))
        D = float(np.round(rng.uniform(10.0, 12.0) if large else rng.uniform(7.5, 9.0), 2))
        H = float(np.round(rng.uniform(2.9, 3.2), 2))
        ch = float(np.round(rng.uniform(2.6, 2.75), 2))
        self.plan = Plan(source, size, (W, D), H, ch, num_floors)
        # per level and room: items along each side ("S","E","N","W") as (a0, a1, z0, z1), and floor keep-outs
        self.side_items: dict[tuple[int, str], list] = {}
        self.keepout: dict[int, list[Rect]] = {}  # door clearances and stairs, per level
        self.stair_keepout: dict[int, list[Rect]] = {}

    # --- identity ---
    def new_instance(self, key: str, kind: str, region: int, level: int, relation=None) -> Instance:
        inst = Instance(len(self.plan.instances) + 1, key, raw_name(key, self.plan.source), kind, region, level, relation)
        self.plan.instances.append(inst)
        return inst

    # --- plan ---
    def _bsp(self, rect: Rect, n: int, splits: list) -> list[Rect]:
        x0, y0, x1, y1 = rect
        w, d = x1 - x0, y1 - y0
        if n <= 1:
            return [rect]
        horizontal = w >= d  # split across the longer side
        length = w if horizontal else d
        n1 = n // 2
        frac = n1 / n * self.rng.uniform(0.85, 1.15)
        cut = float(np.clip(length * frac, MIN_ROOM * n1, length - MIN_ROOM * (n - n1)))
        if cut < MIN_ROOM or length - cut < MIN_ROOM:
            return [rect]
        cut = round(cut, 2)
        if horizontal:
            a, b = (x0, y0, x0 + cut, y1), (x0 + cut, y0, x1, y1)
        else:
            a, b = (x0, y0, x1, y0 + cut), (x0, y0 + cut, x1, y1)
        left, right = self._bsp(a, n1, splits), self._bsp(b, n - n1, splits)
        splits.append(("x" if horizontal else "y", (x0 + cut) if horizontal else (y0 + cut), rect, left, right, False))
        return left + right

    def build(self) -> Plan:
        rng, plan = self.rng, self.plan
        W, D = plan.footprint
        two = plan.num_floors > 1
        hall = two or rng.random() < 0.5
        n_rooms = int(rng.integers(5, 8) if self.large else rng.integers(3, 5))
        splits: list = []
        area = (0.0, 0.0, W, D - HALL_W) if hall else (0.0, 0.0, W, D)
        rects = self._bsp(area, n_rooms, splits)
        if hall:
            hall_rect = (0.0, D - HALL_W, W, D)
            splits.append(("y", D - HALL_W, (0.0, 0.0, W, D), rects, [hall_rect], True))  # a door to every room
            rects = rects + [hall_rect]
        kinds_by_level = self._room_kinds(rects, hall)
        for level in range(plan.num_floors):
            z = level * plan.storey_height
            for r, kind in zip(rects, kinds_by_level[level]):
                plan.rooms.append(Room(len(plan.rooms), level, kind, r, z, z + plan.ceiling_height))
        if two:
            run = plan.stair_steps * TREAD
            sx0 = 1.2
            plan.stairs = (sx0, D - WALL_T / 2 - 1.0, sx0 + run, D)  # footprint, reaching under the north wall
        for level in range(plan.num_floors):
            rooms = [r for r in plan.rooms if r.level == level]
            self.stair_keepout[level] = []
            if plan.stairs:
                x0, y0, x1, y1 = plan.stairs
                # the flight and its landings (bottom on the ground floor, top upstairs)
                self.stair_keepout[level].append((x0 - (1.0 if level == 0 else 0.2), y0 - 0.3, x1 + (0.2 if level == 0 else 1.0), y1))
            self.keepout[level] = list(self.stair_keepout[level])
            self._walls(level, rooms, splits)
        if plan.stairs:
            self._stairs()
        for room in plan.rooms:
            self._floor_ceiling(room)
        for room in plan.rooms:
            self._windows(room)
        for room in plan.rooms:
            self._furnish(room)
        for room in plan.rooms:
            self._pictures(room)
        return plan

    def _room_kinds(self, rects: list[Rect], hall: bool) -> list[list[str]]:
        plan = self.plan
        n = len(rects) - (1 if hall else 0)
        order = sorted(range(n), key=lambda i: -(rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1]))
        levels = []
        for level in range(plan.num_floors):
            if plan.num_floors == 1:
                seq = ["living room", "kitchen", "bedroom", "dining room", "office", "bedroom", "bedroom"]
            elif level == 0:
                seq = ["living room", "kitchen", "dining room", "office", "dining room", "office", "office"]
            else:
                seq = ["bedroom", "bedroom", "office", "bedroom", "bedroom", "office", "bedroom"]
            kinds = [""] * n
            for rank, i in enumerate(order[:-1] if n > 2 else order):
                kinds[i] = seq[rank]
            if n > 2:
                kinds[order[-1]] = "bathroom"  # the smallest room
            if hall:
                kinds.append("hallway")
            levels.append(kinds)
        return levels

    # --- structure ---
    def _side_of(self, room: Room, axis: str, c: float) -> Optional[str]:
        x0, y0, x1, y1 = room.rect
        if axis == "y":
            return "S" if abs(c - y0) < 1e-6 else "N" if abs(c - y1) < 1e-6 else None
        return "W" if abs(c - x0) < 1e-6 else "E" if abs(c - x1) < 1e-6 else None

    def _walls(self, level: int, rooms: list[Room], splits: list) -> None:
        plan, rng = self.plan, self.rng
        W, D = plan.footprint
        z0 = level * plan.storey_height
        z1 = z0 + plan.ceiling_height
        by_rect = {r.rect: r for r in rooms}
        t = WALL_T
        # (axis, c, a, b, openings, region) ; axis "y": the wall runs along x at y = c
        walls = [("y", 0.0, -t / 2, W + t / 2, [], None), ("y", D, -t / 2, W + t / 2, [], None),
                 ("x", 0.0, t / 2, D - t / 2, [], None), ("x", W, t / 2, D - t / 2, [], None)]
        for axis, c, parent, left, right, door_each in splits:
            a, b = (parent[1], parent[3]) if axis == "x" else (parent[0], parent[2])
            openings = []
            pairs = []
            lo_i, hi_i = (1, 3) if axis == "x" else (0, 2)
            for ra in left:
                for rb in right:
                    o0, o1 = max(ra[lo_i], rb[lo_i]), min(ra[hi_i], rb[hi_i])
                    touching = abs((ra[2] if axis == "x" else ra[3]) - c) < 1e-6 and abs((rb[0] if axis == "x" else rb[1]) - c) < 1e-6
                    if touching and o1 - o0 >= DOOR_W + 0.5:
                        pairs.append((o1 - o0, ra, rb, o0, o1))
            pairs.sort(key=lambda p: -p[0])
            chosen = pairs if door_each else pairs[:1]
            for _, ra, rb, o0, o1 in chosen:
                for _ in range(20):
                    margin = min(0.45, (o1 - o0 - DOOR_W) / 2)
                    d0 = round(float(rng.uniform(o0 + margin, o1 - margin - DOOR_W)), 2)
                    d1 = d0 + DOOR_W
                    clear = (c - 0.8, d0, c + 0.8, d1) if axis == "x" else (d0, c - 0.8, d1, c + 0.8)
                    if not any(_overlap(clear, k) for k in self.stair_keepout[level]):
                        break
                else:
                    continue
                openings.append((d0, d1))
                room_a, room_b = by_rect[ra], by_rect[rb]
                box = (c - t / 2, d0, z0, c + t / 2, d1, z0 + DOOR_H) if axis == "x" else (d0, c - t / 2, z0, d1, c + t / 2, z0 + DOOR_H)
                plan.doors.append(Door(level, (room_a.region, room_b.region), box))
                for room in (room_a, room_b):
                    self.side_items.setdefault((room.region, self._side_of(room, axis, c)), []).append((d0, d1, 0.0, DOOR_H))
                    self.keepout[level].append(clear)
                self._door_frame(axis, c, d0, d1, z0, room_a)
            region = by_rect[left[0]].region if left else None
            walls.append((axis, c, a + t / 2, b - t / 2, openings, region))
        for axis, c, a, b, openings, region in walls:
            if region is None:  # exterior: the first room touching it
                touching = [r for r in rooms if self._side_of(r, axis, c)]
                region = touching[0].region
            inst = self.new_instance("wall", "structure", region, level)
            o = Obj(self.mb, inst, Placement())
            cuts = sorted(openings)
            edges = [a] + [v for d0, d1 in cuts for v in (d0, d1)] + [b]
            # upper storeys' walls reach down to the ceiling below, closing the floor slab's edge
            zb = z0 - (plan.storey_height - plan.ceiling_height) if level else z0
            for k in range(0, len(edges), 2):
                self._wall_box(o, axis, c, edges[k], edges[k + 1], zb, z1)
            for d0, d1 in cuts:
                self._wall_box(o, axis, c, d0, d1, z0 + DOOR_H, z1)
                if zb < z0:
                    self._wall_box(o, axis, c, d0, d1, zb, z0)
            o.finish()

    def _wall_box(self, o: Obj, axis, c, a, b, z0, z1):
        if b - a <= 1e-6:
            return
        t = WALL_T / 2
        # no top and bottom faces: hidden in the ceiling and floor, and they would be walkable-looking surfaces
        # at ceiling height; a lintel keeps its underside (the top of the door opening)
        skip = ("+z",) if z0 > 0 and any(abs(z0 - (k * self.plan.storey_height + DOOR_H)) < 1e-6
                                         for k in range(self.plan.num_floors)) else ("+z", "-z")
        if axis == "x":
            o.box((c - t, a, z0), (c + t, b, z1), "plaster", skip=skip)
        else:
            o.box((a, c - t, z0), (b, c + t, z1), "plaster", skip=skip)

    def _door_frame(self, axis, c, d0, d1, z0, room: Room):
        inst = self.new_instance("door frame", "structure", room.region, room.level)
        o = Obj(self.mb, inst, Placement())
        t, f = WALL_T / 2 + 0.015, 0.06
        for lo, hi in (((d0 - f, z0), (d0, z0 + DOOR_H + f)), ((d1, z0), (d1 + f, z0 + DOOR_H + f)),
                       ((d0, z0 + DOOR_H), (d1, z0 + DOOR_H + f))):
            if axis == "x":
                o.box((c - t, lo[0], lo[1]), (c + t, hi[0], hi[1]), "wood")
            else:
                o.box((lo[0], c - t, lo[1]), (hi[0], c + t, hi[1]), "wood")
        o.finish()

    def _stairs(self):
        plan = self.plan
        x0, y0, x1, y1 = plan.stairs
        y1 = plan.footprint[1] - WALL_T / 2
        n = plan.stair_steps
        rise = plan.storey_height / n
        hall = next(r for r in plan.rooms if r.level == 0 and r.kind == "hallway")
        inst = self.new_instance("stairs", "structure", hall.region, 0)
        o = Obj(self.mb, inst, Placement())
        for k in range(n):
            o.box((x0 + k * TREAD, y0, 0.0), (x0 + (k + 1) * TREAD, y1, (k + 1) * rise), "wood")
        o.finish()
        self.side_items.setdefault((hall.region, "N"), []).append((x0, x1, 0.0, 9.0))
        # a railing upstairs along the open side of the stairwell
        up = next(r for r in plan.rooms if r.level == 1 and r.kind == "hallway")
        inst = self.new_instance("railing", "structure", up.region, 1)
        o = Obj(self.mb, inst, Placement())
        z = plan.storey_height
        ry = y0 - 0.03
        o.box((x0, ry - 0.03, z + 0.9), (x1 - TREAD, ry + 0.03, z + 0.95), "wood")
        for x in np.linspace(x0, x1 - TREAD - 0.04, 6):
            o.box((x, ry - 0.02, z), (x + 0.04, ry + 0.02, z + 0.9), "wood")
        o.finish()

    def _floor_ceiling(self, room: Room):
        plan = self.plan
        mat = {"kitchen": "tiles", "bathroom": "tiles", "bedroom": "carpet"}.get(room.kind, "wood_floor")
        hole_below = plan.stairs if (plan.stairs and room.level == 1) else None
        hole_above = plan.stairs if (plan.stairs and room.level == 0) else None
        inst = self.new_instance("floor", "structure", room.region, room.level)
        o = Obj(self.mb, inst, Placement())
        pieces = rect_minus(room.rect, hole_below) if hole_below else [room.rect]
        for x0, y0, x1, y1 in pieces:
            o.rect((x0, y0, room.z), (x1 - x0, 0, 0), (0, y1 - y0, 0), mat)
        if hole_below and _overlap(room.rect, hole_below):
            hx0, hy0, hx1, hy1 = hole_below
            zb = room.z - (plan.storey_height - plan.ceiling_height)
            # the slab's faces inside the stairwell: west end and the south side (east end is the stairs' top)
            o.rect((hx0, hy0, zb), (0, hy1 - hy0, 0), (0, 0, room.z - zb), "plaster_white")
            o.rect((hx1, hy0, zb), (hx0 - hx1, 0, 0), (0, 0, room.z - zb), "plaster_white")
        o.finish()
        inst = self.new_instance("ceiling", "structure", room.region, room.level)
        o = Obj(self.mb, inst, Placement())
        pieces = rect_minus(room.rect, hole_above) if hole_above else [room.rect]
        for x0, y0, x1, y1 in pieces:
            o.rect((x0, y1, room.ceiling), (x1 - x0, 0, 0), (0, y0 - y1, 0), "plaster_white")
        o.finish()
        # a ceiling light, left unannotated (instance 0: HM3D "unknown", MP3D object_id -1)
        cx, cy = (room.rect[0] + room.rect[2]) / 2, (room.rect[1] + room.rect[3]) / 2
        lamp = (cx - 0.15, cy - 0.15, cx + 0.15, cy + 0.15)
        if not (hole_above and _overlap(lamp, hole_above, 0.1)):
            self.mb.box((lamp[0], lamp[1], room.ceiling - 0.06), (lamp[2], lamp[3], room.ceiling), "plaster_white", 0)

    # --- things on the walls ---
    def _side_geometry(self, room: Room, side: str):
        """(axis, wall-face coordinate, span a0..a1 along the side, inward normal sign)"""
        x0, y0, x1, y1 = room.inner(WALL_T / 2)
        return {"S": ("y", y0, x0, x1, 1), "N": ("y", y1, x0, x1, -1),
                "W": ("x", x0, y0, y1, 1), "E": ("x", x1, y0, y1, -1)}[side]

    def _free_on_side(self, room, side, a0, a1, z0, z1, margin=0.1):
        for b0, b1, c0, c1 in self.side_items.get((room.region, side), []):
            if a0 < b1 + margin and b0 < a1 + margin and z0 < c1 and c0 < z1:
                return False
        return True

    def _exterior_sides(self, room: Room):
        W, D = self.plan.footprint
        x0, y0, x1, y1 = room.rect
        return [s for s, ok in (("S", y0 == 0.0), ("N", y1 == D), ("W", x0 == 0.0), ("E", x1 == W)) if ok]

    def _mounted(self, room: Room, side: str, a0, a1, z0, z1, depth, cell, key):
        """A thin box on the inner face of a wall; z0, z1 above the room's floor."""
        self.side_items.setdefault((room.region, side), []).append((a0, a1, z0, z1))
        z0, z1 = z0 + room.z, z1 + room.z
        axis, c, _, _, sign = self._side_geometry(room, side)
        inst = self.new_instance(key, "structure" if key == "window" else "other", room.region, room.level)
        o = Obj(self.mb, inst, Placement())
        lo_c, hi_c = (c, c + depth) if sign > 0 else (c - depth, c)
        if axis == "y":
            o.box((a0, lo_c, z0), (a1, hi_c, z1), "paintings", cell)
        else:
            o.box((lo_c, a0, z0), (hi_c, a1, z1), "paintings", cell)
        o.finish()

    def _windows(self, room: Room):
        rng = self.rng
        for side in self._exterior_sides(room):
            _, _, s0, s1, _ = self._side_geometry(room, side)
            if s1 - s0 < 1.6:
                continue
            for _ in range(1 + int(self.large and s1 - s0 > 4.0)):
                w = float(rng.uniform(0.9, min(1.6, s1 - s0 - 0.6)))
                for _ in range(10):
                    a0 = float(rng.uniform(s0 + 0.3, s1 - 0.3 - w))
                    z0, z1 = 1.05, min(2.2, self.plan.ceiling_height - 0.3)
                    if self._free_on_side(room, side, a0, a0 + w, 0.0, self.plan.ceiling_height):
                        self._mounted(room, side, a0, a0 + w, z0, z1, 0.03, atlas_cell_uv(WINDOW_CELL), "window")
                        break

    def _pictures(self, room: Room):
        rng = self.rng
        n = int(rng.integers(1, 4 if self.large else 3))
        for _ in range(n):
            side = "SNWE"[int(rng.integers(4))]
            _, _, s0, s1, _ = self._side_geometry(room, side)
            w, h = float(rng.uniform(0.4, 0.9)), float(rng.uniform(0.35, 0.7))
            if s1 - s0 < w + 0.4:
                continue
            for _ in range(10):
                a0 = float(rng.uniform(s0 + 0.2, s1 - 0.2 - w))
                z0 = float(rng.uniform(1.35, 1.5))
                if self._free_on_side(room, side, a0, a0 + w, 1.25, z0 + h + 0.05):
                    self._mounted(room, side, a0, a0 + w, z0, z0 + h, 0.025,
                                  atlas_cell_uv(int(rng.integers(WINDOW_CELL))), "picture")
                    break

    # --- furniture and small objects ---
    def _furnish(self, room: Room):
        rng = self.rng
        placed: list[Rect] = []
        plan = list(ROOM_FURNITURE[room.kind]) + (LARGE_EXTRA.get(room.kind, []) if self.large else [])
        for key, mode, p in plan:
            if rng.random() >= p:
                continue
            build, wr, dr, hr, kind = FURNITURE[key]
            w, d, h = (round(float(rng.uniform(*r)), 2) for r in (wr, dr, hr))
            spot = self._find_spot(room, mode, w, d, h, placed)
            if spot is None:
                continue
            at, foot, side, (a0, a1) = spot
            inst = self.new_instance(key, kind, room.region, room.level)
            o = Obj(self.mb, inst, at)
            surfaces = build(o, rng, w, d, h)
            o.finish()
            placed.append(foot)
            if side:
                self.side_items.setdefault((room.region, side), []).append((a0, a1, 0.0, h))
            for s in surfaces:
                self._fill(room, inst, key, at, s)

    def _find_spot(self, room: Room, mode: str, w, d, h, placed: list[Rect]):
        rng = self.rng
        ix0, iy0, ix1, iy1 = room.inner()
        inner = room.inner()
        keepout = self.keepout[room.level]
        for _ in range(30):
            if mode == "wall":
                side = "SNWE"[int(rng.integers(4))]
                quarter = {"N": 0, "W": 1, "S": 2, "E": 3}[side]
                fw, fd = (w, d) if quarter % 2 == 0 else (d, w)  # world extents along x, y
                if side in "SN":
                    if ix1 - ix0 < fw:
                        continue
                    x = float(rng.uniform(ix0 + fw / 2, ix1 - fw / 2))
                    y = iy1 - fd / 2 if side == "N" else iy0 + fd / 2
                    a0, a1 = x - fw / 2, x + fw / 2
                else:
                    if iy1 - iy0 < fd:
                        continue
                    y = float(rng.uniform(iy0 + fd / 2, iy1 - fd / 2))
                    x = ix1 - fw / 2 if side == "E" else ix0 + fw / 2
                    a0, a1 = y - fd / 2, y + fd / 2
                if not self._free_on_side(room, side, a0, a1, 0.0, h + 0.02, margin=0.02):
                    continue
            else:
                side, a0, a1 = None, 0.0, 0.0
                quarter = int(rng.integers(2)) * 2 + (1 if (iy1 - iy0) > (ix1 - ix0) else 0)
                fw, fd = (w, d) if quarter % 2 == 0 else (d, w)
                if ix1 - ix0 < fw + 1.4 or iy1 - iy0 < fd + 1.4:
                    continue
                x = float(rng.uniform(ix0 + fw / 2 + 0.7, ix1 - fw / 2 - 0.7))
                y = float(rng.uniform(iy0 + fd / 2 + 0.7, iy1 - fd / 2 - 0.7))
            x, y = round(x, 3), round(y, 3)
            foot = (x - fw / 2, y - fd / 2, x + fw / 2, y + fd / 2)
            if not _inside(foot, inner):
                continue
            gap = 0.6 if mode == "centre" else 0.05
            if any(_overlap(foot, q, gap) for q in placed) or any(_overlap(foot, k) for k in keepout):
                continue
            at = Placement(yaw_matrix(quarter), np.array([x, y, room.z]))
            return at, foot, side, (a0, a1)
        return None

    def _fill(self, room: Room, recv: Instance, key: str, at: Placement, s: Surface):
        """Put small objects on / in one surface of a receptacle (rejection sampling in the surface rectangle)."""
        rng = self.rng
        x0, y0, x1, y1 = s.rect
        sw, sd = x1 - x0, y1 - y0
        choices = BATHROOM_SHELF if (room.kind == "bathroom" and key == "shelf") else TARGETS_FOR.get(key)
        if not choices or s.clearance < 0.05:
            return
        density = (2.5 if self.large else 1.2) * (1.4 if s.relation == "in" else 1.0)
        count = int(rng.poisson(max(0.6, density * sw * sd / 0.25)))
        count = min(count, 12 if self.large else 5)
        if s.relation == "in" and count == 0:
            count = 1
        used: list[Rect] = []
        for _ in range(count):
            tkey = choices[int(rng.integers(len(choices)))]
            (w, d, h), build = TARGETS[tkey]
            if tkey == "book" and s.relation == "in" and rng.random() < 0.7:
                (w, d, h), build = STANDING_BOOK
            if h > s.clearance:
                continue
            quarter = int(rng.integers(4))
            fw, fd = (w, d) if quarter % 2 == 0 else (d, w)
            if fw > sw - 1e-6 or fd > sd - 1e-6:
                continue
            for _ in range(8):
                px = float(rng.uniform(x0 + fw / 2, x1 - fw / 2))
                py = float(rng.uniform(y0 + fd / 2, y1 - fd / 2))
                foot = (px - fw / 2, py - fd / 2, px + fw / 2, py + fd / 2)
                if not any(_overlap(foot, u, 0.01) for u in used):
                    break
            else:
                continue
            used.append(foot)
            local = Placement(yaw_matrix(quarter), np.array([px, py, s.z]))
            world = Placement(at.R @ local.R, at.point(local.t))
            inst = self.new_instance(tkey, "target", room.region, room.level, (s.relation, recv.id))
            o = Obj(self.mb, inst, world)
            build(o, rng)
            o.finish()
