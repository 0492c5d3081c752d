"""Geometry of the demo homes' objects: furniture (receptacles and other furniture) and the small objects placed on
and in it, each a build function drawing boxes and cylinders into a :class:`~ltrrie.synth.mesh.MeshBuilder` in
the object's local frame (x width, y depth with the back at +y, z up, origin at the bottom centre). A furniture
builder returns the :class:`Surface` s small objects can go on or in.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ltrrie.synth.mesh import MeshBuilder, Placement
from ltrrie.synth.textures import ATLAS_CELLS, WINDOW_CELL, atlas_cell_uv

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1


# ------------------------------------------------------------------------------------------------------------
# objects: a builder records the local extents so the oriented box comes out exactly
# ------------------------------------------------------------------------------------------------------------
class Obj:
    """One object being built into ``mb`` with its instance id; :meth:`finish` sets ``inst.obb`` (the oriented box
    of everything it drew, in the world frame)."""

    def __init__(self, mb: MeshBuilder, inst, at: Placement):
        self.mb, self.inst, self.at = mb, inst, at
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)

    def _grow(self, lo, hi):
        self.lo = np.minimum(self.lo, lo)
        self.hi = np.maximum(self.hi, hi)

    def box(self, lo, hi, material, cell=None, skip=()):
        self._grow(lo, hi)
        self.mb.box(lo, hi, material, self.inst.id, self.at, cell, skip)

    def rect(self, o, u, v, material):
        o, u, v = (np.asarray(a, np.float64) for a in (o, u, v))
        corners = np.array([o, o + u, o + v, o + u + v])
        self._grow(corners.min(0), corners.max(0))
        self.mb.rect(o, u, v, material, self.inst.id, at=self.at)

    def cyl(self, x, y, z, r, h, material, cell, sides=12):
        self._grow((x - r, y - r, z), (x + r, y + r, z + h))
        self.mb.cylinder((x, y, z), r, h, material, self.inst.id, cell, self.at, sides)

    def finish(self):
        c = self.at.point((self.lo + self.hi) / 2)
        self.inst.obb = (c, self.at.R.T.copy(), (self.hi - self.lo) / 2)


@dataclass
class Surface:
    """Where small objects can go: a local rectangle at height z, "on" top or "in" a compartment."""

    rect: Rect
    z: float
    relation: str
    clearance: float


def _cell(rng) -> tuple:
    return atlas_cell_uv(int(rng.integers(ATLAS_CELLS * ATLAS_CELLS)))


# --- furniture (receptacles and other furniture): (w, d, h) ranges and a build function -------------------------
def _legs(o: Obj, w, d, h, t=0.05, mat="wood"):
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (w / 2 - t / 2 - 0.02), sy * (d / 2 - t / 2 - 0.02)
            o.box((x - t / 2, y - t / 2, 0), (x + t / 2, y + t / 2, h), mat)


def b_table(o, rng, w, d, h):
    o.box((-w / 2, -d / 2, h - 0.04), (w / 2, d / 2, h), "wood")
    _legs(o, w, d, h - 0.04)
    return [Surface((-w / 2 + 0.04, -d / 2 + 0.04, w / 2 - 0.04, d / 2 - 0.04), h, "on", 0.45)]


def b_desk(o, rng, w, d, h):
    s = b_table(o, rng, w, d, h)
    o.box((w / 2 - 0.45, -d / 2 + 0.02, h - 0.2), (w / 2 - 0.05, d / 2 - 0.02, h - 0.04), "wood")
    return s


def b_shelf(o, rng, w, d, h, boards=None, back=True):
    t = 0.02
    boards = boards or max(1, int(round((h - 0.1) / 0.38)))
    o.box((-w / 2, -d / 2, 0), (-w / 2 + t, d / 2, h), "wood")
    o.box((w / 2 - t, -d / 2, 0), (w / 2, d / 2, h), "wood")
    if back:
        o.box((-w / 2 + t, d / 2 - t, 0), (w / 2 - t, d / 2, h), "wood")
    levels = np.linspace(0.06, h, boards + 1)
    out = []
    for k, z in enumerate(levels):
        o.box((-w / 2 + t, -d / 2, z - t if k else 0), (w / 2 - t, d / 2 - (t if back else 0), z), "wood")
        if k < boards:
            gap = levels[k + 1] - t - z
            out.append(Surface((-w / 2 + t + 0.01, -d / 2 + 0.01, w / 2 - t - 0.01, d / 2 - t - 0.01), z, "in", gap - 0.02))
    out.append(Surface((-w / 2 + 0.02, -d / 2 + 0.02, w / 2 - 0.02, d / 2 - 0.02), h, "on", 0.4))
    return out


def b_cabinet(o, rng, w, d, h, top="wood", drawers=None):
    o.box((-w / 2, -d / 2 + 0.02, 0.06), (w / 2, d / 2, h - 0.03), "wood")
    o.box((-w / 2 + 0.03, -d / 2 + 0.04, 0), (w / 2 - 0.03, d / 2 - 0.02, 0.06), "wood")  # plinth
    o.box((-w / 2 - 0.01, -d / 2, h - 0.03), (w / 2 + 0.01, d / 2, h), top)
    n = drawers or max(1, int(round((h - 0.1) / 0.3)))
    zs = np.linspace(0.1, h - 0.07, n + 1)
    for z0, z1 in zip(zs[:-1], zs[1:]):  # drawer fronts and handles: detail on the front face
        o.box((-w / 2 + 0.02, -d / 2 + 0.005, z0 + 0.01), (w / 2 - 0.02, -d / 2 + 0.02, z1 - 0.01), "wood")
        zc = (z0 + z1) / 2
        o.box((-0.06, -d / 2 - 0.01, zc - 0.01), (0.06, -d / 2 + 0.005, zc + 0.01), "stone")
    return [Surface((-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03), h, "on", 0.5)]


def b_counter(o, rng, w, d, h):
    return b_cabinet(o, rng, w, d, h, top="stone", drawers=2)


def b_nightstand(o, rng, w, d, h):
    t = 0.02
    o.box((-w / 2, -d / 2, 0), (w / 2, d / 2, 0.22), "wood")  # drawer block
    o.box((-0.05, -d / 2 - 0.01, 0.1), (0.05, -d / 2, 0.12), "stone")
    o.box((-w / 2, -d / 2, 0.22), (-w / 2 + t, d / 2, h), "wood")
    o.box((w / 2 - t, -d / 2, 0.22), (w / 2, d / 2, h), "wood")
    o.box((-w / 2 + t, d / 2 - t, 0.22), (w / 2 - t, d / 2, h), "wood")
    o.box((-w / 2, -d / 2, h - t), (w / 2, d / 2, h), "wood")
    return [Surface((-w / 2 + t + 0.01, -d / 2 + 0.01, w / 2 - t - 0.01, d / 2 - t - 0.01), 0.22, "in", h - t - 0.24),
            Surface((-w / 2 + 0.02, -d / 2 + 0.02, w / 2 - 0.02, d / 2 - 0.02), h, "on", 0.45)]


def b_tv_stand(o, rng, w, d, h):
    return b_shelf(o, rng, w, d, h, boards=1, back=True)


def b_bed(o, rng, w, d, h):
    o.box((-w / 2, -d / 2, 0), (w / 2, d / 2, 0.3), "wood")
    o.box((-w / 2 + 0.03, -d / 2 + 0.03, 0.3), (w / 2 - 0.03, d / 2 - 0.06, h), "fabric")
    o.box((-w / 2, d / 2 - 0.06, 0), (w / 2, d / 2, h + 0.45), "wood")  # headboard
    return [Surface((-w / 2 + 0.06, -d / 2 + 0.1, w / 2 - 0.06, d / 2 - 0.1), h, "on", 0.5)]


def b_sofa(o, rng, w, d, h):
    arm = 0.18
    o.box((-w / 2 + arm, -d / 2, 0), (w / 2 - arm, d / 2 - 0.22, h), "fabric")
    o.box((-w / 2, d / 2 - 0.22, 0), (w / 2, d / 2, h + 0.45), "fabric")
    for sx in (-1, 1):
        x0 = sx * w / 2
        o.box((min(x0, x0 - sx * arm), -d / 2, 0), (max(x0, x0 - sx * arm), d / 2 - 0.22, h + 0.2), "fabric")
    return [Surface((-w / 2 + arm + 0.02, -d / 2 + 0.05, w / 2 - arm - 0.02, d / 2 - 0.24), h, "on", 0.5)]


def b_chair(o, rng, w, d, h):
    o.box((-w / 2, -d / 2, 0.42), (w / 2, d / 2, 0.46), "wood")
    _legs(o, w, d, 0.42, 0.04)
    o.box((-w / 2, d / 2 - 0.04, 0.46), (w / 2, d / 2, h), "wood")
    return [Surface((-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.06), 0.46, "on", 0.4)]


def b_bench(o, rng, w, d, h):
    o.box((-w / 2, -d / 2, h - 0.05), (w / 2, d / 2, h), "wood")
    for sx in (-1, 1):
        o.box((sx * (w / 2 - 0.04) - 0.03, -d / 2 + 0.02, 0), (sx * (w / 2 - 0.04) + 0.03, d / 2 - 0.02, h - 0.05), "wood")
    return [Surface((-w / 2 + 0.03, -d / 2 + 0.03, w / 2 - 0.03, d / 2 - 0.03), h, "on", 0.45)]


def b_wardrobe(o, rng, w, d, h):
    o.box((-w / 2, -d / 2 + 0.02, 0), (w / 2, d / 2, h), "wood")
    o.box((-0.015, -d / 2, 0.05), (0.015, -d / 2 + 0.02, h - 0.05), "stone")
    for sx in (-1, 1):
        o.box((sx * 0.06 - 0.01, -d / 2 - 0.015, h / 2 - 0.15), (sx * 0.06 + 0.01, -d / 2, h / 2 + 0.15), "stone")
    return []


def b_fridge(o, rng, w, d, h):
    o.box((-w / 2, -d / 2, 0), (w / 2, d / 2, h), "plaster_white")
    o.box((-w / 2 + 0.05, -d / 2 - 0.03, h * 0.55), (-w / 2 + 0.08, -d / 2, h * 0.8), "stone")
    return []


def b_toilet(o, rng, w, d, h):
    o.box((-0.18, -d / 2 + 0.1, 0), (0.18, d / 2 - 0.2, h), "plaster_white")
    o.box((-w / 2, d / 2 - 0.2, 0.3), (w / 2, d / 2, 0.8), "plaster_white")
    return []


def b_bathtub(o, rng, w, d, h):
    t = 0.08
    o.box((-w / 2, -d / 2, 0), (w / 2, d / 2, 0.1), "plaster_white")
    o.box((-w / 2, -d / 2, 0.1), (w / 2, -d / 2 + t, h), "plaster_white")
    o.box((-w / 2, d / 2 - t, 0.1), (w / 2, d / 2, h), "plaster_white")
    o.box((-w / 2, -d / 2 + t, 0.1), (-w / 2 + t, d / 2 - t, h), "plaster_white")
    o.box((w / 2 - t, -d / 2 + t, 0.1), (w / 2, d / 2 - t, h), "plaster_white")
    return []


# --- small objects (targets): (w, d, h) and a build function in the local frame ----------------------------------
def t_cyl(r, h, extra=None):
    def build(o, rng):
        cell = _cell(rng)
        o.cyl(0, 0, 0, r, h, "swatches", cell)
        if extra:
            extra(o, rng, cell)
    return (2 * r, 2 * r, h), build


def mug_handle(o, rng, cell):
    o.box((0.04, -0.006, 0.025), (0.065, 0.006, 0.075), "swatches", cell)


def neck(r, h0, h):
    def f(o, rng, cell):
        o.cyl(0, 0, h0, r, h, "swatches", cell, sides=8)
    return f


def t_box(w, d, h, material="swatches"):
    def build(o, rng):
        o.box((-w / 2, -d / 2, 0), (w / 2, d / 2, h), material, _cell(rng) if material in ("swatches", "paintings") else None)
    return (w, d, h), build


def t_laptop():
    def build(o, rng):
        cell = _cell(rng)
        o.box((-0.165, -0.115, 0), (0.165, 0.115, 0.02), "swatches", cell)
        o.box((-0.165, 0.1, 0.02), (0.165, 0.115, 0.24), "swatches", cell)
    return (0.33, 0.23, 0.24), build


def t_basket():
    def build(o, rng):
        cell = _cell(rng)
        w, d, h, t = 0.3, 0.22, 0.15, 0.01
        o.box((-w / 2, -d / 2, 0), (w / 2, d / 2, t), "swatches", cell)
        o.box((-w / 2, -d / 2, t), (w / 2, -d / 2 + t, h), "swatches", cell)
        o.box((-w / 2, d / 2 - t, t), (w / 2, d / 2, h), "swatches", cell)
        o.box((-w / 2, -d / 2 + t, t), (-w / 2 + t, d / 2 - t, h), "swatches", cell)
        o.box((w / 2 - t, -d / 2 + t, t), (w / 2, d / 2 - t, h), "swatches", cell)
    return (0.3, 0.22, 0.15), build


def t_plant():
    def build(o, rng):
        o.cyl(0, 0, 0, 0.08, 0.14, "swatches", _cell(rng))
        o.box((-0.09, -0.09, 0.14), (0.09, 0.09, 0.38), "swatches", atlas_cell_uv(WINDOW_CELL - 3))
    return (0.18, 0.18, 0.38), build


def t_teddy():
    def build(o, rng):
        cell = _cell(rng)
        o.box((-0.08, -0.06, 0), (0.08, 0.06, 0.16), "swatches", cell)
        o.box((-0.06, -0.05, 0.16), (0.06, 0.05, 0.26), "swatches", cell)
    return (0.16, 0.12, 0.26), build
