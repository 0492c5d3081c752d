"""Geometric segments of a floor: the things standing in the room (furniture, appliances, large objects), found from
the geometry alone, for scenes without object labels. Not the building shell: walls, floor, ceiling, stairs, door
frames and door leaves are left out.

On the floor's raster of the navigable grid (:class:`ltrrie.geometry.navgrid.NavGrid`, 5 cm cells):

1. local ceiling: a ray cast up from every cell of open floor (free for the robot, in a free region of at least
   ``min_open_area_m2``: not the hollow inside of a wardrobe); cells without one take the value of the
   nearest cell that has one, smoothed by a median over ``ceiling_window`` metres (a lamp is not the ceiling);
2. top: a ray cast down from ``start_below_ceiling`` under the local ceiling through every cell that is not open
   floor (obstacles in the robot's height band, cells near them, no floor, the hollow inside of furniture); the
   cell's top is the first upward-facing surface it hits. A wall reaches the ceiling: the ray starts inside it or
   beside a vertical sheet and finds the floor, so a wall cell has no top above the floor; a lamp or a wall cabinet
   over open floor is not looked at (it does not stand there);
3. a cell belongs to a segment when its top is at least ``min_height`` above the floor and at least
   ``ceiling_clearance`` below the local ceiling;
4. segments are the 4-connected regions of those cells, split where neighbouring tops differ by more than
   ``height_jump`` (a bookshelf beside a sofa are two things); a region is dropped when it is smaller than
   ``min_area_m2`` or larger than ``max_area_m2``, thinner than ``min_thickness`` everywhere (a wall-like strip:
   door leaf, railing, a partition), when its tops spread over more than ``max_top_spread`` (a flight of stairs), or
   when it touches the void, cells where the down ray finds nothing (the wall under a window, with nothing but the
   outside beyond it);
5. a dropped strip or small region that touches a kept segment, and whose box reaches at most ``merge_margin``
   beyond that segment's, is part of it (a headboard and its bed, the back and arms of a sofa, the rim of a
   bathtub; not a window over a toilet), so the segment's box reaches up to the strip's top.

Each segment has a 3D box: its cells' extent in x/y, from the floor surface to its highest top in z. Segment ids are
``f<floor>-s<k>``, numbered in raster order (deterministic for the same scene and parameters).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ltrrie.geometry.raycast import Caster


@dataclass
class SegmentParams:
    min_height: float = 0.08  # a top at least this far above the floor (rugs, thresholds, low steps are not things)
    ceiling_clearance: float = 0.3  # a top at least this far below the local ceiling (walls, built-ins reach it)
    start_below_ceiling: float = 0.1  # the down rays start this far below the local ceiling
    max_ceiling: float = 6.0  # an up ray longer than this finds no ceiling (outside, a stairwell)
    min_open_area_m2: float = 1.0  # free regions this large are open floor (their up rays find the ceiling)
    default_ceiling: float = 2.5  # ceiling height above the floor when no cell has one
    ceiling_window: float = 0.5  # metres: median window smoothing the local ceiling
    min_up_normal: float = 0.5  # the top surface's unit normal has z at least this (an upward-facing surface)
    height_jump: float = 0.3  # neighbouring cells whose tops differ by more are in different segments
    min_area_m2: float = 0.06
    max_area_m2: float = 12.0
    min_thickness: float = 0.15  # narrower than this everywhere: a wall-like strip, not a thing
    max_top_spread: float = 0.6  # p90 - p10 of the tops above this: stairs
    merge_margin: float = 0.3  # a strip joins a touching segment when its box reaches at most this far beyond


@dataclass
class Segment:
    segment_id: str
    floor_index: int
    aabb: np.ndarray  # (2, 3): [[xmin, ymin, zmin], [xmax, ymax, zmax]], world frame
    top: float  # median top height of its cells (world z)
    area_m2: float
    thickness: float  # width of its thickest part (m)
    cells: np.ndarray = field(repr=False)  # (n, 2) raster cells (row, col)

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.aabb[0] + self.aabb[1])

    def to_dict(self) -> dict:
        return {"segment_id": self.segment_id, "floor_index": self.floor_index,
                "aabb": [[round(float(v), 4) for v in row] for row in self.aabb], "top": round(float(self.top), 4),
                "area_m2": round(float(self.area_m2), 4), "thickness": round(float(self.thickness), 4),
                "cells": int(len(self.cells))}


def open_floor(grid, p: SegmentParams) -> np.ndarray:
    """Floor cells where the robot could stand, in free regions of at least ``min_open_area_m2``: the hollow inside
    of a closed piece of furniture (a refrigerator, a wardrobe) is floor too, but its ceiling is the furniture's top."""
    from scipy import ndimage

    labels, n = ndimage.label(grid.free)
    if n == 0:
        return grid.free
    sizes = np.bincount(labels.ravel()) * grid.resolution ** 2
    big = sizes >= p.min_open_area_m2
    big[0] = False
    return big[labels]


def local_ceiling(caster: Caster, grid, p: SegmentParams) -> np.ndarray:
    """(ny, nx) world height of the ceiling over every cell of the grid's raster (see the module doc, step 1)."""
    from scipy import ndimage

    shape = grid.floor_mask.shape
    probe = open_floor(grid, p)
    rr, cc = np.nonzero(probe)
    ceiling = np.full(shape, np.nan)
    if len(rr):
        z0 = grid.z[rr, cc].astype(np.float64) + 0.05
        o = np.stack([grid.origin[0] + cc * grid.resolution, grid.origin[1] + rr * grid.resolution, z0], axis=-1)
        t = caster.cast(o, np.array([0.0, 0.0, 1.0])).t
        ok = t <= p.max_ceiling
        ceiling[rr[ok], cc[ok]] = z0[ok] + t[ok]
    known = np.isfinite(ceiling)
    if not known.any():
        return np.full(shape, grid.floor.height + p.default_ceiling)
    _, (ir, ic) = ndimage.distance_transform_edt(~known, return_indices=True)
    filled = ceiling[ir, ic]
    k = max(1, int(round(p.ceiling_window / grid.resolution)) | 1)
    return ndimage.median_filter(filled, size=k, mode="nearest") if k > 1 else filled


def floor_base(grid) -> np.ndarray:
    """(ny, nx) height of the floor under every cell: the surface height of the nearest free floor cell (in a
    bathtub or under a box the floor ray stops on the object, not on the floor)."""
    from scipy import ndimage

    known = grid.free & np.isfinite(grid.z)
    if not known.any():
        return np.full(grid.floor_mask.shape, float(grid.floor.height))
    _, (ir, ic) = ndimage.distance_transform_edt(~known, return_indices=True)
    return grid.z[ir, ic].astype(np.float64)


def top_heights(caster: Caster, grid, ceiling: np.ndarray, p: SegmentParams) -> tuple[np.ndarray, np.ndarray]:
    """(ny, nx) world height of the highest upward-facing surface under the local ceiling over each cell that is not
    open floor (nan elsewhere, and where the ray finds nothing facing up); and the void: cells whose ray finds
    nothing at all (outside the scanned building)."""
    rr, cc = np.nonzero(~open_floor(grid, p))
    top = np.full(grid.occupied.shape, np.nan)
    if len(rr) == 0:
        return top
    z0 = ceiling[rr, cc] - p.start_below_ceiling
    o = np.stack([grid.origin[0] + cc * grid.resolution, grid.origin[1] + rr * grid.resolution, z0], axis=-1)
    hits = caster.cast(o, np.array([0.0, 0.0, -1.0]))
    ok = hits.hit & (hits.normal[:, 2] >= p.min_up_normal)
    top[rr[ok], cc[ok]] = z0[ok] - hits.t[ok]
    void = np.zeros(grid.occupied.shape, bool)
    void[rr[~hits.hit], cc[~hits.hit]] = True
    return top, void


def _split_by_height(mask: np.ndarray, top: np.ndarray, jump: float) -> tuple[np.ndarray, int]:
    """Labels (0 = none, 1..n) of the 4-connected regions of ``mask`` whose neighbouring tops differ by <= jump."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    idx = np.full(mask.shape, -1, np.int64)
    rr, cc = np.nonzero(mask)
    idx[rr, cc] = np.arange(len(rr))
    rows, cols = [], []
    for a, b, ta, tb in ((idx[:, :-1], idx[:, 1:], top[:, :-1], top[:, 1:]),
                         (idx[:-1, :], idx[1:, :], top[:-1, :], top[1:, :])):
        ok = (a >= 0) & (b >= 0)
        ok[ok] &= np.abs(ta[ok] - tb[ok]) <= jump
        rows.append(a[ok])
        cols.append(b[ok])
    n = len(rr)
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
    count, comp = connected_components(graph, directed=False)
    # number the regions in raster order of their first cell, so ids do not depend on the solver's numbering
    first = np.full(count, n, np.int64)
    np.minimum.at(first, comp, np.arange(n))
    order = np.argsort(first, kind="stable")
    rank = np.empty(count, np.int64)
    rank[order] = np.arange(count)
    labels = np.zeros(mask.shape, np.int64)
    labels[rr, cc] = rank[comp] + 1
    return labels, count


def floor_segments(caster: Caster, grid, params: Optional[SegmentParams] = None) -> list[Segment]:
    """The standing things of one floor (see the module doc), from its navigable grid and the scene's caster."""
    from scipy import ndimage

    p = params or SegmentParams()
    res = grid.resolution
    ceiling = local_ceiling(caster, grid, p)
    top, void = top_heights(caster, grid, ceiling, p)
    near_void = ndimage.binary_dilation(void, structure=np.ones((3, 3), bool))
    base = floor_base(grid)
    with np.errstate(invalid="ignore"):
        mask = np.isfinite(top) & (top >= base + p.min_height) & (top <= ceiling - p.ceiling_clearance)
    labels, n = _split_by_height(mask, top, p.height_jump)
    if n == 0:
        return []
    slices = ndimage.find_objects(labels)
    kind = np.zeros(n + 1, np.int8)  # 0 dropped for good, 1 kept, 2 a strip or small part that may join a neighbour
    for k, sl in enumerate(slices, start=1):
        sub = labels[sl] == k
        area = float(sub.sum()) * res * res
        tops = top[sl][sub]
        p10, p90 = np.percentile(tops, [10, 90])
        if area > p.max_area_m2 or p90 - p10 > p.max_top_spread or near_void[sl][sub].any():
            continue
        thick = _thickness(sub, res)
        kind[k] = 2 if (area < p.min_area_m2 or thick < p.min_thickness) else 1
    labels = _merge_parts(labels, kind, slices, int(round(p.merge_margin / res)))
    out: list[Segment] = []
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None or kind[k] != 1:
            continue
        sub = labels[sl] == k
        rr, cc = np.nonzero(sub)
        rr, cc = rr + sl[0].start, cc + sl[1].start
        tops = top[rr, cc]
        xy = grid.world_of_cells(rr, cc)
        z0 = float(np.median(base[rr, cc]))
        lo = np.array([xy[:, 0].min() - res / 2, xy[:, 1].min() - res / 2, z0])
        hi = np.array([xy[:, 0].max() + res / 2, xy[:, 1].max() + res / 2, float(np.percentile(tops, 98))])
        out.append(Segment(segment_id="", floor_index=grid.floor.index, aabb=np.stack([lo, hi]),
                           top=float(np.median(tops)), area_m2=len(rr) * res * res, thickness=_thickness(sub, res),
                           cells=np.stack([rr, cc], axis=-1)))
    for i, s in enumerate(out):
        s.segment_id = f"f{grid.floor.index}-s{i:03d}"
    return out


def _thickness(mask: np.ndarray, res: float) -> float:
    """Width (m) of the thickest part of a region: twice its largest inscribed radius, in cells."""
    from scipy import ndimage

    return (2.0 * float(ndimage.distance_transform_edt(np.pad(mask, 1)).max()) - 1.0) * res


def _merge_parts(labels: np.ndarray, kind: np.ndarray, slices, margin: int) -> np.ndarray:
    """Relabel every part (kind 2) that touches kept regions (kind 1) as the kept region it shares the most
    4-neighbour cell pairs with (the lowest label on a tie), when the part's bounding box reaches at most ``margin``
    cells beyond that region's (a headboard, not a window over a toilet); other parts keep their label."""
    out = labels.copy()
    pairs = []
    for a, b in ((labels[:, :-1], labels[:, 1:]), (labels[:-1, :], labels[1:, :])):
        for x, y in ((a, b), (b, a)):
            sel = (x > 0) & (y > 0) & (kind[x] == 2) & (kind[y] == 1)
            pairs.append(np.stack([x[sel], y[sel]], axis=-1))
    pairs = np.concatenate(pairs)
    if len(pairs) == 0:
        return out
    keys, counts = np.unique(pairs, axis=0, return_counts=True)

    def fits(part: int, region: int) -> bool:
        a, b = slices[part - 1], slices[region - 1]
        return all(sa.start >= sb.start - margin and sa.stop <= sb.stop + margin for sa, sb in zip(a, b))

    ok = np.array([fits(int(a), int(b)) for a, b in keys], bool)
    keys, counts = keys[ok], counts[ok]
    if len(keys) == 0:
        return out
    order = np.lexsort((keys[:, 1], -counts, keys[:, 0]))  # per part: most shared cells first, then lowest label
    keys = keys[order]
    first = np.ones(len(keys), bool)
    first[1:] = keys[1:, 0] != keys[:-1, 0]
    remap = np.arange(len(kind))
    remap[keys[first, 0]] = keys[first, 1]
    return remap[out]
