"""Navigable grid points of each floor, for a cylindrical robot (default radius 0.25 m, height 1.35 m), no habitat-sim.

Per floor, on a fine XY raster (``resolution``, default 5 cm) over the scene's extent:

1. floor surface: a ray cast down from just above the floor height hits an upward-facing surface at that height;
2. inside the building: a ray cast up from the floor surface hits something within ``max_ceiling`` (a ceiling,
   the storey above, a roof); terraces and the ground outside have nothing above;
3. obstacles: every triangle is sampled densely (spacing <= resolution / 2) and the samples between
   ``floor + clearance_bottom`` and ``floor + robot_height`` mark their cells occupied; a cell is free when no
   occupied cell is closer than the robot radius (Euclidean distance transform, cell quantisation added);
4. reachability: the largest 8-connected region of free floor cells; islands (inside closed furniture, walled off
   corners, rooms reached only through doors narrower than the robot) are dropped.

Grid points are the cells of a regular lattice (``spacing``, default 0.5 m) that pass all four, at the height of the
floor surface under them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from ltrrie.core.arrays import compiled, kernel
from ltrrie.core.records import Floor
from ltrrie.geometry.floors import FloorParams, floor_map, nan_bounds
from ltrrie.geometry.raycast import Caster, shared_caster


@dataclass
class NavParams:
    spacing: float = 0.5
    robot_radius: float = 0.25
    robot_height: float = 1.35
    clearance_bottom: float = 0.05  # geometry lower than this above the floor (rugs, thresholds) is not an obstacle
    resolution: float = 0.05
    max_ceiling: float = 6.0
    floor_tolerance: float = 0.12


@dataclass
class NavGrid:
    floor: Floor
    origin: np.ndarray  # xy of fine cell (0, 0)'s centre
    resolution: float
    floor_mask: np.ndarray  # (ny, nx) floor surface at this floor's height
    indoor: np.ndarray  # floor cells with something above
    occupied: np.ndarray  # cells with geometry in the robot's height band
    free: np.ndarray  # floor & indoor & no obstacle within the robot radius
    region: np.ndarray  # the largest connected region of free
    z: np.ndarray  # floor surface height per cell (nan off the floor)
    points: np.ndarray  # (K, 3) grid points (world), on the floor surface
    cells: np.ndarray  # (K, 2) their fine cells (row, col)
    lattice: np.ndarray  # (K, 2) their lattice indices (i along x, j along y)

    def world_of_cells(self, rows, cols) -> np.ndarray:
        return np.stack([self.origin[0] + np.asarray(cols) * self.resolution,
                         self.origin[1] + np.asarray(rows) * self.resolution], axis=-1)


def sample_triangles(vertices: np.ndarray, faces: np.ndarray, step: float, chunk: int = 200_000):
    """Yield (n, 3) points covering each triangle with a barycentric lattice of spacing <= ``step`` (vertices,
    edges and interior), triangles grouped by lattice size so everything stays vectorised."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if len(f) == 0:
        return
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    longest = np.maximum(np.maximum(np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1)),
                         np.linalg.norm(a - c, axis=1))
    k = np.maximum(1, np.ceil(longest / step).astype(np.int64))
    for kk in np.unique(k):
        sel = np.nonzero(k == kk)[0]
        i, j = np.meshgrid(np.arange(kk + 1), np.arange(kk + 1), indexing="ij")
        keep = (i + j) <= kk
        wb, wc = (i[keep] / kk), (j[keep] / kk)
        wa = 1.0 - wb - wc
        per = max(1, chunk // len(wa))
        for s in range(0, len(sel), per):
            t = sel[s:s + per]
            yield (wa[None, :, None] * a[t, None, :] + wb[None, :, None] * b[t, None, :]
                   + wc[None, :, None] * c[t, None, :]).reshape(-1, 3)


def occupancy(vertices, faces, origin, shape, resolution: float, z_lo: float, z_hi: float) -> np.ndarray:
    """Cells of an XY raster holding any surface point with z in [z_lo, z_hi]: the points of
    :func:`sample_triangles` (spacing ``resolution / 2``) of the triangles reaching into the band, computed and
    binned one triangle at a time by a compiled loop (the same float64 arithmetic, no (n, k, 3) point arrays)."""
    v = np.asarray(vertices)
    f = np.asarray(faces)
    occ = np.zeros(shape, dtype=bool)
    if len(f) == 0:
        return occ
    compiled(_occupancy_kernel)(np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(f, dtype=np.int64),
                                 float(origin[0]), float(origin[1]), float(resolution), float(resolution) / 2.0,
                                 float(z_lo), float(z_hi), occ)
    return occ


@kernel
def _occupancy_kernel(v, f, ox, oy, res, step, z_lo, z_hi, occ):  # pragma: no cover - compiled
    """:func:`occupancy`'s loop: per triangle whose z extent meets [z_lo, z_hi] (none with a nan z) the lattice of
    :func:`sample_triangles` (k = ceil(longest edge / step), weights (i / k, j / k), point = wa * a + wb * b +
    wc * c), each point in the band marking its cell."""
    ny, nx = occ.shape
    for t in range(f.shape[0]):
        za, zb, zc = v[f[t, 0], 2], v[f[t, 1], 2], v[f[t, 2], 2]
        if np.isnan(za) or np.isnan(zb) or np.isnan(zc):
            continue
        if max(max(za, zb), zc) < z_lo or min(min(za, zb), zc) > z_hi:
            continue
        a0, a1, a2 = v[f[t, 0], 0], v[f[t, 0], 1], v[f[t, 0], 2]
        b0, b1, b2 = v[f[t, 1], 0], v[f[t, 1], 1], v[f[t, 1], 2]
        c0, c1, c2 = v[f[t, 2], 0], v[f[t, 2], 1], v[f[t, 2], 2]
        # np.linalg.norm of each edge: sqrt((dx * dx + dy * dy) + dz * dz)
        e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
        lab = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        e0, e1, e2 = c0 - b0, c1 - b1, c2 - b2
        lbc = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        e0, e1, e2 = a0 - c0, a1 - c1, a2 - c2
        lca = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        longest = max(max(lab, lbc), lca) if not (np.isnan(lab) or np.isnan(lbc) or np.isnan(lca)) else np.nan
        kf = np.ceil(longest / step)
        k = int(kf) if kf >= 1.0 and kf < 1e15 else 1  # np.maximum(1, ...) of the int cast (nan: 1)
        for i in range(k + 1):
            wb = i / k
            for j in range(k + 1 - i):
                wc = j / k
                wa = 1.0 - wb - wc
                z = wa * a2 + wb * b2 + wc * c2
                if not (z >= z_lo and z <= z_hi):
                    continue
                col = np.floor(((wa * a0 + wb * b0 + wc * c0) - ox) / res + 0.5)
                row = np.floor(((wa * a1 + wb * b1 + wc * c1) - oy) / res + 0.5)
                if row >= 0 and row < ny and col >= 0 and col < nx:
                    occ[int(row), int(col)] = True




def navigable_grid(scene, floor: Floor, params: Optional[NavParams] = None, caster: Optional[Caster] = None) -> NavGrid:
    """The navigable grid of one floor of a LoadedScene (see the module doc)."""
    from scipy import ndimage

    p = params or NavParams()
    mesh = scene.color
    caster = caster or shared_caster(mesh)
    bounds = nan_bounds(mesh.vertices)
    bounds[0, :2] -= p.resolution
    bounds[1, :2] += p.resolution
    fm = floor_map(caster, bounds, floor.height, FloorParams(cell=p.resolution, tolerance=p.floor_tolerance))
    origin, shape = fm.origin, fm.mask.shape
    z = fm.z
    indoor = np.zeros(shape, bool)
    rr, cc = np.nonzero(fm.mask)
    if len(rr):
        o = np.stack([origin[0] + cc * p.resolution, origin[1] + rr * p.resolution, z[rr, cc] + 0.05], axis=-1)
        indoor[rr, cc] = caster.cast(o, np.array([0.0, 0.0, 1.0])).t <= p.max_ceiling
    occ = occupancy(mesh.vertices, mesh.faces, origin, shape, p.resolution,
                    floor.height + p.clearance_bottom, floor.height + p.robot_height)
    if occ.any():
        dist = ndimage.distance_transform_edt(~occ) * p.resolution
        clear = dist > p.robot_radius + 0.5 * p.resolution  # an obstacle sample may sit up to half a cell closer
    else:
        clear = np.ones(shape, bool)
    free = fm.mask & indoor & clear
    labels, n = ndimage.label(free, structure=np.ones((3, 3), bool))
    if n:
        region = labels == (1 + int(np.argmax(np.bincount(labels.ravel())[1:])))
    else:
        region = np.zeros(shape, bool)
    step = max(1, int(round(p.spacing / p.resolution)))
    r0 = (shape[0] - 1 - step * ((shape[0] - 1) // step)) // 2
    c0 = (shape[1] - 1 - step * ((shape[1] - 1) // step)) // 2
    lat_r = np.arange(r0, shape[0], step)
    lat_c = np.arange(c0, shape[1], step)
    R, C = np.meshgrid(lat_r, lat_c, indexing="ij")
    ok = region[R, C]
    rows, cols = R[ok], C[ok]
    xy = np.stack([origin[0] + cols * p.resolution, origin[1] + rows * p.resolution], axis=-1)
    points = np.concatenate([xy, z[rows, cols][:, None].astype(np.float64)], axis=1)
    lattice = np.stack([(cols - c0) // step, (rows - r0) // step], axis=-1)
    return NavGrid(floor=floor, origin=origin, resolution=p.resolution, floor_mask=fm.mask, indoor=indoor,
                   occupied=occ, free=free, region=region, z=z, points=points,
                   cells=np.stack([rows, cols], axis=-1), lattice=lattice)


def sample_points(grid: NavGrid, rng: np.random.Generator, count: Optional[int] = None,
                  fraction: Optional[float] = None) -> np.ndarray:
    """Indices into ``grid.points`` of a seeded sample (``count`` points, or ``fraction`` of them; all when neither),
    in grid order."""
    n = len(grid.points)
    if count is None and fraction is None:
        return np.arange(n)
    k = n if count is None else min(int(count), n)
    if fraction is not None:
        k = min(k, int(round(n * float(fraction))))
    return np.sort(rng.choice(n, size=k, replace=False)) if k < n else np.arange(n)
