"""Floors of a scene, found from its geometry (or taken from a ``.house`` file's levels where there is one).

Walkable floors are upward-facing surfaces. Candidate heights are the peaks of an area-weighted histogram of the
heights of the upward-facing faces; each candidate is then checked on an XY raster made by casting rays down just
above that height: a floor has one connected walkable region of at least ``min_area_m2`` (tables, beds, counters
and stair treads are smaller or broken up), most of it has something above it within a storey's height (a flat roof
does not), and storeys are at least ``min_storey_height`` apart (a bed or a sofa seat is not a storey).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ltrrie.core.arrays import column_bounds, compiled, kernel
from ltrrie.core.records import Floor
from ltrrie.geometry.raycast import Caster, face_normals_areas, shared_caster

FLOOR_BAND_BELOW = 0.3  # a storey's band starts this far below its floor surface (objects on the floor, uneven scans)


@dataclass
class FloorParams:
    normal_z_min: float = 0.9  # faces whose unit normal has z above this are "upward-facing"
    bin_size: float = 0.05  # histogram bin (m)
    merge_dist: float = 0.3  # heights closer than this are one floor (noisy scans, small steps)
    min_area_m2: float = 5.0  # the largest connected walkable region of a floor is at least this big
    min_storey_height: float = 1.8  # two floors are at least this far apart
    cell: float = 0.2  # raster cell (m) of the ray-cast checks
    probe_above: float = 0.15  # rays start this far above a candidate height
    tolerance: float = 0.12  # a hit within this of the candidate height belongs to it
    max_ceiling: float = 6.0  # something above within this distance covers a floor cell
    min_covered: float = 0.5  # fraction of a floor's cells that must have something above


@dataclass
class FloorMap:
    """Raster of where a floor surface is (for one candidate height)."""

    height: float
    origin: np.ndarray  # xy of cell (0, 0)'s centre
    cell: float
    mask: np.ndarray  # (ny, nx) bool: walkable floor surface at this height
    z: np.ndarray  # (ny, nx) float32 hit height (nan elsewhere)
    largest: np.ndarray  # (ny, nx) bool: the largest 8-connected region of mask

    @property
    def area_m2(self) -> float:
        return float(self.mask.sum()) * self.cell**2

    @property
    def largest_area_m2(self) -> float:
        return float(self.largest.sum()) * self.cell**2


def _xy_grid(bounds: np.ndarray, cell: float):
    lo = bounds[0, :2]
    n = np.maximum(np.ceil((bounds[1, :2] - lo) / cell).astype(int), 1)
    xs = lo[0] + (np.arange(n[0]) + 0.5) * cell
    ys = lo[1] + (np.arange(n[1]) + 0.5) * cell
    return lo + 0.5 * cell, np.meshgrid(xs, ys)  # (ny, nx) each


def floor_map(caster: Caster, bounds: np.ndarray, height: float, p: FloorParams = FloorParams()) -> FloorMap:
    """Cast down from just above ``height`` on an XY raster; cells whose first hit is an upward-facing surface
    within ``tolerance`` of ``height`` are floor."""
    from scipy import ndimage

    origin, (gx, gy) = _xy_grid(bounds, p.cell)
    z0 = height + p.probe_above
    o = np.stack([gx, gy, np.full_like(gx, z0)], axis=-1)
    hits = caster.cast(o, np.array([0.0, 0.0, -1.0]))
    hz = z0 - hits.t
    mask = hits.hit & (np.abs(hz - height) <= p.tolerance) & (hits.normal[..., 2] > p.normal_z_min)
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    if n:
        sizes = np.bincount(labels.ravel())[1:]
        largest = labels == (1 + int(np.argmax(sizes)))
    else:
        largest = np.zeros_like(mask)
    return FloorMap(height, origin, p.cell, mask, np.where(mask, hz, np.nan).astype(np.float32), largest)


def covered_fraction(caster: Caster, fm: FloorMap, p: FloorParams = FloorParams()) -> float:
    """Fraction of the floor's largest region with something above it within ``max_ceiling`` (a ceiling, a roof,
    the storey above, furniture)."""
    iy, ix = np.nonzero(fm.largest)
    if len(ix) == 0:
        return 0.0
    o = np.stack([fm.origin[0] + ix * fm.cell, fm.origin[1] + iy * fm.cell, fm.z[iy, ix] + 0.05], axis=-1)
    hits = caster.cast(o, np.array([0.0, 0.0, 1.0]))
    return float(np.mean(hits.t <= p.max_ceiling))


def height_candidates(vertices, faces, p: FloorParams = FloorParams(),
                      chunk: int = 1 << 16) -> list[tuple[float, float]]:
    """(height, area) of the peaks of the area-weighted histogram of upward-facing face heights, merged within
    ``merge_dist``, largest first. Heights are the area-weighted median of the faces near the peak. The upward
    faces' heights and areas come from one compiled pass over the faces (:func:`_upward_faces`: the same numbers,
    ~10x faster than numpy on the large demo home, and no temporaries); faces that are not an (M, 3) integer
    array go through numpy ``chunk`` faces at a time."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if len(f) == 0:
        return []
    if (f.ndim == 2 and f.shape[1] == 3 and f.dtype.kind in "iu" and v.ndim == 2 and v.shape[1] == 3
            and f.min() >= 0 and f.max() < len(v)):  # (an index out of range: numpy's IndexError, below)
        z, a = _upward_faces(v, f, p.normal_z_min)
    else:
        z_parts, a_parts = [], []
        for s0 in range(0, len(f), chunk):
            fc = f[s0:s0 + chunk]
            n, area = face_normals_areas(v, fc)
            up = (n[:, 2] > p.normal_z_min) & (area > 0)
            z_parts.append(v[fc[up]].mean(axis=1)[:, 2])
            a_parts.append(area[up])
        z, a = np.concatenate(z_parts), np.concatenate(a_parts)
    if not len(z):
        return []
    lo = z.min() - p.bin_size
    nb = int(np.ceil((z.max() - lo) / p.bin_size)) + 2
    idx = np.clip(((z - lo) / p.bin_size).astype(int), 0, nb - 1)
    hist = np.bincount(idx, weights=a, minlength=nb)
    half = max(1, int(round(p.merge_dist / p.bin_size)))
    remaining = hist.copy()
    out = []
    while True:
        b = int(np.argmax(remaining))
        if remaining[b] <= 0:
            break
        lo_b, hi_b = max(0, b - half), min(nb, b + half + 1)
        cluster_area = float(remaining[lo_b:hi_b].sum())
        remaining[lo_b:hi_b] = 0
        if cluster_area < 0.5 * p.min_area_m2:
            continue
        near = np.abs(idx - b) <= 2
        out.append((_weighted_median(z[near], a[near]), cluster_area))
    return out


def _upward_faces(v: np.ndarray, f: np.ndarray, normal_z_min: float) -> tuple[np.ndarray, np.ndarray]:
    """(z, area) of the upward-facing faces, in face order, by one compiled pass over the faces: the numbers of
    the numpy code above (face_normals_areas' cross product, its norm ``sqrt((x * x + y * y) + z * z)``, the
    area ``0.5 * norm``, ``normal z = cross z / norm``; the vertices' mean z ``((0 + z0 + z1) + z2) / 3``, as
    numpy's sum starts at 0), without its (faces, 3) temporaries."""
    z = np.empty(len(f), np.float64)
    a = np.empty(len(f), np.float64)
    n = compiled(_upward_faces_kernel)(np.ascontiguousarray(v), np.ascontiguousarray(f, dtype=np.int64),
                                        float(normal_z_min), z, a)
    return z[:n].copy(), a[:n].copy()


@kernel
def _upward_faces_kernel(v, f, normal_z_min, z_out, a_out):  # pragma: no cover - compiled
    """:func:`_upward_faces`' loop; returns how many faces it wrote."""
    n = 0
    for t in range(f.shape[0]):
        i0, i1, i2 = f[t, 0], f[t, 1], f[t, 2]
        x0, y0, z0 = v[i0, 0], v[i0, 1], v[i0, 2]
        a0, a1, a2 = v[i1, 0] - x0, v[i1, 1] - y0, v[i1, 2] - z0
        b0, b1, b2 = v[i2, 0] - x0, v[i2, 1] - y0, v[i2, 2] - z0
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        norm = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        area = 0.5 * norm
        if norm > 0 and c2 / norm > normal_z_min and area > 0:
            s = 0.0
            s += z0
            s += v[i1, 2]
            s += v[i2, 2]
            z_out[n] = s / 3.0
            a_out[n] = area
            n += 1
    return n




def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(x)
    cw = np.cumsum(w[o])
    return float(x[o][np.searchsorted(cw, 0.5 * cw[-1])])


def detect_floors(scene, params: Optional[FloorParams] = None, caster: Optional[Caster] = None,
                  use_house: bool = True, **overrides) -> list[Floor]:
    """Floors of a :class:`ltrrie.sources.base.LoadedScene`, lowest first, indexed from 0.

    Uses the ``.house`` levels when the scene carries a parsed house (``extras["house"]``) with levels; otherwise
    the geometry. ``overrides`` set :class:`FloorParams` fields (e.g. ``min_area_m2=3``). A caster built for the
    scene's colour mesh can be passed in to save building one.
    """
    p = params or FloorParams()
    if overrides:
        p = FloorParams(**{**p.__dict__, **overrides})
    mesh = scene.color
    if mesh is None or len(mesh.faces) == 0:
        return []
    bounds = nan_bounds(mesh.vertices)
    if use_house:
        levels = house_levels(getattr(scene, "extras", {}) or {})
        if levels:
            return floors_from_levels(levels, mesh, bounds, p)
    caster = caster or shared_caster(mesh)
    accepted: list[tuple[float, FloorMap]] = []
    for h, _ in sorted(height_candidates(mesh.vertices, mesh.faces, p)):
        fm = floor_map(caster, bounds, h, p)
        if fm.largest_area_m2 < p.min_area_m2:
            continue
        if covered_fraction(caster, fm, p) < p.min_covered:
            continue
        if accepted and h - accepted[-1][0] < p.min_storey_height:
            if fm.largest_area_m2 > accepted[-1][1].largest_area_m2:
                accepted[-1] = (h, fm)
            continue
        accepted.append((h, fm))
    heights = [h for h, _ in accepted]
    areas = [fm.area_m2 for _, fm in accepted]
    return _with_bands(heights, areas, bounds, "geometry")


def nan_bounds(vertices) -> np.ndarray:
    """``np.stack([np.nanmin(v, axis=0), np.nanmax(v, axis=0)])`` of (N, 3) vertices (:func:`column_bounds`)."""
    return column_bounds(vertices, ignore_nan=True)


def _with_bands(heights, areas, bounds, source: str, bands=None, labels=None) -> list[Floor]:
    floors = []
    for i, h in enumerate(heights):
        if bands is not None:
            z_min, z_max = bands[i]
        else:
            z_min = min(float(bounds[0, 2]), h - FLOOR_BAND_BELOW) if i == 0 else heights[i] - FLOOR_BAND_BELOW
            z_max = heights[i + 1] - FLOOR_BAND_BELOW if i + 1 < len(heights) else max(float(bounds[1, 2]), h) + 0.01
        floors.append(Floor(index=i, height=round(float(h), 4), z_min=round(float(z_min), 4),
                            z_max=round(float(z_max), 4), source=source,
                            area_m2=None if areas[i] is None else round(float(areas[i]), 3),
                            label=None if labels is None else labels[i]))
    return floors


def house_levels(extras: dict) -> list[dict]:
    """Levels of a parsed ``.house`` in ``extras["house"]`` as dicts ``{"zlo", "zhi", "z", "label"}``, lowest first
    (``z``: the level's position height when given, else its box bottom).

    Accepts a house object or dict whose ``levels`` items have a ``bbox``/``box`` (``[[xlo,ylo,zlo],[xhi,yhi,zhi]]``
    or six numbers) or ``zlo``/``zhi`` fields, and optionally ``position``, as attributes or keys."""
    house = extras.get("house")
    if house is None:
        return []
    levels = house.get("levels") if isinstance(house, dict) else getattr(house, "levels", None)
    out = []
    for lv in levels or []:
        get = (lambda k: lv.get(k)) if isinstance(lv, dict) else (lambda k: getattr(lv, k, None))
        box = get("bbox") if get("bbox") is not None else get("box")
        if box is not None:
            b = np.asarray(box, dtype=float).reshape(-1)
            zlo, zhi = (b[2], b[5]) if b.size == 6 else (None, None)
        else:
            zlo, zhi = get("zlo"), get("zhi")
        if zlo is None or zhi is None:
            continue
        pos = get("position")
        anchor = float(np.asarray(pos, dtype=float).reshape(-1)[2]) if pos is not None else float(zlo)
        out.append({"zlo": float(zlo), "zhi": float(zhi), "z": anchor, "label": get("label")})
    return sorted(out, key=lambda d: d["zlo"])


def floors_from_levels(levels: list[dict], mesh, bounds, p: FloorParams) -> list[Floor]:
    """One floor per level; its height is the largest upward-facing peak near the level's height (that height when
    the geometry has none there), its band the level's z extent."""
    heights, areas = [], []
    cands = height_candidates(mesh.vertices, mesh.faces, FloorParams(**{**p.__dict__, "min_area_m2": 0.0}))
    for lv in levels:
        near = [(a, h) for h, a in cands if lv["zlo"] - 0.3 <= h <= lv["zhi"] and abs(h - lv["z"]) <= 0.6]
        if near:
            a, h = max(near)
            heights.append(h)
            areas.append(a)
        else:
            heights.append(lv["z"])
            areas.append(None)
    bands = [(lv["zlo"], lv["zhi"]) for lv in levels]
    labels = [None if lv["label"] in (None, "-") else str(lv["label"]) for lv in levels]
    return _with_bands(heights, areas, bounds, "house", bands=bands, labels=labels)


def floor_of_height(floors: list[Floor], z: float) -> Optional[int]:
    """Index of the floor whose band holds height ``z`` (the nearest floor below when bands are missing)."""
    for f in floors:
        if f.z_min is not None and f.z_max is not None and f.z_min <= z < f.z_max:
            return f.index
    below = [f for f in floors if f.height <= z + FLOOR_BAND_BELOW]
    return max(below, key=lambda f: f.height).index if below else (floors[0].index if floors else None)
