"""Matterport3D ``.house`` files (ASCII 1.1), parsed fully: H, L levels, R regions, P portals, S surfaces,
V vertices, P panoramas, I images, C categories, O objects (oriented boxes), E segments.

Fields are whitespace separated; the trailing ``0`` fields are ignored (a line may omit them). Two record kinds
share the letter ``P``: a panorama's field 1 is its name, a portal's field 4 its label, which tells them apart
whatever the H counts say; only a line where both read as numbers goes by position (portals come first, before
the S/V lines, up to the H line's portal count). Category names use ``#`` for spaces.
Every problem raises :class:`~ltrrie.core.errors.InputError` with the file and line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.core.records import Floor, OrientedBox


@dataclass
class Level:
    index: int
    num_regions: int
    label: str
    position: tuple
    bbox: tuple  # (xlo, ylo, zlo, xhi, yhi, zhi)
    line: int


@dataclass
class Region:
    index: int
    level_index: int
    label: str
    position: tuple
    bbox: tuple
    height: float
    line: int


@dataclass
class Portal:
    index: int
    region0: int
    region1: int
    label: str
    bbox: tuple
    line: int


@dataclass
class Surface:
    index: int
    region_index: int
    label: str
    position: tuple
    normal: tuple
    bbox: tuple
    line: int


@dataclass
class Vertex:
    index: int
    surface_index: int
    label: str
    position: tuple
    normal: tuple
    line: int


@dataclass
class Panorama:
    name: str
    index: int
    region_index: int
    position: tuple
    line: int


@dataclass
class HouseImage:
    index: int
    panorama_index: int
    name: str
    camera_index: int
    yaw_index: int
    extrinsics: np.ndarray  # 4x4, row-major as written (e00..e33)
    intrinsics: np.ndarray  # 3x3 (i00..i22)
    width: int
    height: int
    position: tuple
    line: int


@dataclass
class Category:
    index: int
    mapping_index: int
    mapping_name: str  # '#' replaced by spaces
    mpcat40_index: int
    mpcat40_name: str
    line: int


@dataclass
class HouseObject:
    index: int
    region_index: int
    category_index: int
    center: tuple
    a0: tuple
    a1: tuple
    radii: tuple
    line: int

    @property
    def axes(self) -> np.ndarray:
        a0, a1 = np.asarray(self.a0, float), np.asarray(self.a1, float)
        return np.stack([a0, a1, np.cross(a0, a1)])

    def aabb(self) -> np.ndarray:
        half = np.abs(self.axes).T @ np.asarray(self.radii, float)
        c = np.asarray(self.center, float)
        return np.stack([c - half, c + half])

    def obb(self) -> OrientedBox:
        return OrientedBox(center=[float(x) for x in self.center], axes=self.axes.tolist(),
                           half_extents=[float(x) for x in self.radii])


@dataclass
class Segment:
    index: int
    object_index: int
    id: int
    area: float
    position: tuple
    bbox: tuple
    line: int


@dataclass
class House:
    path: Path
    name: str = ""
    label: str = ""
    counts: dict = field(default_factory=dict)
    bbox: tuple = ()
    levels: list = field(default_factory=list)
    regions: list = field(default_factory=list)
    portals: list = field(default_factory=list)
    surfaces: list = field(default_factory=list)
    vertices: list = field(default_factory=list)
    panoramas: list = field(default_factory=list)
    images: list = field(default_factory=list)
    categories: list = field(default_factory=list)
    objects: list = field(default_factory=list)
    segments: list = field(default_factory=list)
    warnings: list = field(default_factory=list)

    def category_name(self, category_index: int) -> Optional[str]:
        if 0 <= category_index < len(self.categories):
            return self.categories[category_index].mapping_name
        return None

    def object_level(self, obj: HouseObject) -> Optional[int]:
        if 0 <= obj.region_index < len(self.regions):
            return self.regions[obj.region_index].level_index
        return None

    def floors(self) -> list[Floor]:
        """One Floor per L line (the levels are the storeys), ordered by height; height = the level's pz."""
        levels = sorted(self.levels, key=lambda lv: lv.position[2])
        return [Floor(index=k, height=float(lv.position[2]), z_min=float(lv.bbox[2]), z_max=float(lv.bbox[5]),
                      source="house", label=None if lv.label in ("-", "") else lv.label)
                for k, lv in enumerate(levels)]

    def segment_to_object(self) -> dict[int, int]:
        """Segment id (the ``id`` field, as in face_segment of the segmentation PLY) -> object index."""
        return {s.id: s.object_index for s in self.segments}


# record type -> (field names, minimal token count incl. the letter); trailing zero fields are optional
_COUNT_NAMES = ["images", "panoramas", "vertices", "surfaces", "segments", "objects", "categories", "regions",
                "portals", "levels"]
_MIN_TOKENS = {"H": 13, "L": 13, "R": 16, "P_portal": 11, "S": 17, "V": 10, "P_pano": 8, "I": 36, "C": 6,
               "O": 16, "E": 14}
_NAMES = {"H": "header", "L": "level", "R": "region", "P_portal": "portal", "S": "surface", "V": "vertex",
          "P_pano": "panorama", "I": "image", "C": "category", "O": "object", "E": "segment"}


class _Line:
    def __init__(self, path, n, kind, tokens):
        self.path, self.n, self.kind, self.t = path, n, kind, tokens

    def int(self, i: int) -> int:
        try:
            return int(self.t[i])
        except (ValueError, IndexError):
            raise InputError(self.path, f"{_NAMES[self.kind]} line: field {i} should be an integer, "
                                        f"got {self.t[i] if i < len(self.t) else 'nothing'!r}", self.n) from None

    def float(self, i: int) -> float:
        try:
            v = float(self.t[i])
        except (ValueError, IndexError):
            raise InputError(self.path, f"{_NAMES[self.kind]} line: field {i} should be a number, "
                                        f"got {self.t[i] if i < len(self.t) else 'nothing'!r}", self.n) from None
        if not math.isfinite(v):
            raise InputError(self.path, f"{_NAMES[self.kind]} line: field {i} is {self.t[i]!r}", self.n)
        return v

    def floats(self, i: int, k: int) -> tuple:
        return tuple(self.float(j) for j in range(i, i + k))


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _p_kind(t: list, seen_after_portals: bool, portals_left: bool) -> str:
    """Portal (``P index region0 region1 label ...``) or panorama (``P name index region 0 ...``) by content: a
    panorama's field 1 is a name, a portal's field 4 a label; only when both read as numbers does the position
    decide (portals before any S/V/I/C/O/E line and while the H line's portal count is not reached)."""
    if len(t) > 1 and not t[1].lstrip("-").isdigit():
        return "P_pano"
    if len(t) > 4 and not _is_number(t[4]):
        return "P_portal"
    return "P_portal" if (not seen_after_portals and portals_left) else "P_pano"


def parse_house(path) -> House:
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as e:
        raise InputError(path, f"not ASCII text (byte {e.start})") from None
    lines = text.splitlines()
    if not lines or not lines[0].strip().startswith("ASCII"):
        raise InputError(path, "line 1 should be 'ASCII 1.1' (a Matterport3D .house file)", 1)
    h = House(path=path)
    seen_after_portals = False  # any S/V/I/C/O/E line seen: later P lines are panoramas
    for n, raw in enumerate(lines[1:], 2):
        t = raw.split()
        if not t:
            continue
        kind = t[0]
        if kind == "P":
            kind = _p_kind(t, seen_after_portals, len(h.portals) < h.counts.get("portals", 1 << 30))
        elif kind in ("S", "V", "I", "C", "O", "E"):
            seen_after_portals = True
        if kind not in _MIN_TOKENS:
            raise InputError(path, f"unknown record type {t[0]!r} (expected one of H L R P S V I C O E)", n)
        if len(t) < _MIN_TOKENS[kind]:
            raise InputError(path, f"{_NAMES[kind]} line has {len(t)} fields, expected at least {_MIN_TOKENS[kind]}", n)
        ln = _Line(path, n, kind, t)
        if kind == "H":
            if h.counts:
                raise InputError(path, "a second H line", n)
            h.name, h.label = t[1], t[2]
            h.counts = {k: ln.int(3 + i) for i, k in enumerate(_COUNT_NAMES)}
            h.bbox = ln.floats(18, 6) if len(t) >= 24 else ()
        elif kind == "L":
            h.levels.append(Level(ln.int(1), ln.int(2), t[3], ln.floats(4, 3), ln.floats(7, 6), n))
        elif kind == "R":
            h.regions.append(Region(ln.int(1), ln.int(2), t[5], ln.floats(6, 3), ln.floats(9, 6),
                                    ln.float(15), n))
        elif kind == "P_portal":
            h.portals.append(Portal(ln.int(1), ln.int(2), ln.int(3), t[4], ln.floats(5, 6), n))
        elif kind == "S":
            h.surfaces.append(Surface(ln.int(1), ln.int(2), t[4], ln.floats(5, 3), ln.floats(8, 3),
                                      ln.floats(11, 6), n))
        elif kind == "V":
            h.vertices.append(Vertex(ln.int(1), ln.int(2), t[3], ln.floats(4, 3), ln.floats(7, 3), n))
        elif kind == "P_pano":
            h.panoramas.append(Panorama(t[1], ln.int(2), ln.int(3), ln.floats(5, 3), n))
        elif kind == "I":
            h.images.append(HouseImage(ln.int(1), ln.int(2), t[3], ln.int(4), ln.int(5),
                                       np.array(ln.floats(6, 16)).reshape(4, 4), np.array(ln.floats(22, 9)).reshape(3, 3),
                                       ln.int(31), ln.int(32), ln.floats(33, 3), n))
        elif kind == "C":
            h.categories.append(Category(ln.int(1), ln.int(2), t[3].replace("#", " "), ln.int(4),
                                         t[5].replace("#", " "), n))
        elif kind == "O":
            h.objects.append(HouseObject(ln.int(1), ln.int(2), ln.int(3), ln.floats(4, 3), ln.floats(7, 3),
                                         ln.floats(10, 3), ln.floats(13, 3), n))
        elif kind == "E":
            h.segments.append(Segment(ln.int(1), ln.int(2), ln.int(3), ln.float(4), ln.floats(5, 3),
                                      ln.floats(8, 6), n))
    if not h.counts:
        raise InputError(path, "no H line")
    _check_refs(h)
    return h


def _check_refs(h: House) -> None:
    for name, items in (("levels", h.levels), ("regions", h.regions), ("portals", h.portals),
                        ("surfaces", h.surfaces), ("vertices", h.vertices), ("panoramas", h.panoramas),
                        ("images", h.images), ("categories", h.categories), ("objects", h.objects),
                        ("segments", h.segments)):
        for k, it in enumerate(items):
            if getattr(it, "index", k) != k:
                raise InputError(h.path, f"{name[:-1]} index {it.index}, expected {k} (lines must be in index order)",
                                 it.line)
        want = h.counts.get(name)
        if want is not None and want != len(items):
            h.warnings.append(f"{h.path.name}: the H line says {want} {name}, the file has {len(items)}")
    for o in h.objects:
        if not (o.category_index == -1 or 0 <= o.category_index < len(h.categories)):
            raise InputError(h.path, f"object {o.index}: category_index {o.category_index} is not a C line "
                                     f"(0..{len(h.categories) - 1}, or -1)", o.line)
        if not all(r >= 0 for r in o.radii):
            raise InputError(h.path, f"object {o.index}: negative half-extent {o.radii}", o.line)
        a0, a1 = np.asarray(o.a0), np.asarray(o.a1)
        if np.linalg.norm(a0) < 1e-6 or np.linalg.norm(a1) < 1e-6:
            raise InputError(h.path, f"object {o.index}: a zero box axis", o.line)
    for s in h.segments:
        if not (s.object_index == -1 or 0 <= s.object_index < len(h.objects)):
            raise InputError(h.path, f"segment {s.index}: object_index {s.object_index} is not an O line", s.line)
    for r in h.regions:
        if not (r.level_index == -1 or 0 <= r.level_index < len(h.levels)):
            raise InputError(h.path, f"region {r.index}: level_index {r.level_index} is not an L line", r.line)
