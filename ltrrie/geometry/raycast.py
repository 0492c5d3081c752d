"""Ray casting against scene meshes with open3d's Embree-backed ``RaycastingScene`` (CPU, no display).

One :class:`Caster` is built per environment and reused by floor detection, the navigable grid, the viewpoint
line-of-sight checks and the ``raycast`` renderer. Several meshes can share one caster (e.g. HM3D's colour mesh and
its separate semantic mesh); each hit says which one by its geometry id.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Optional

import numpy as np


def default_threads() -> int:
    try:
        return max(0, int(os.environ.get("LTRRIE_THREADS", "0")))
    except ValueError:
        return 0


def thread_count() -> int:
    """:func:`default_threads` with 0 (all cores) resolved to the cores this process may run on."""
    n = default_threads()
    if n:
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class Hits:
    """First hits of a batch of rays (numpy views of open3d's buffers, shaped like the rays less the last axis)."""

    t: np.ndarray  # float32, inf where nothing was hit; in units of the direction's length
    geometry: np.ndarray  # uint32, Caster.INVALID where nothing was hit
    primitive: np.ndarray  # uint32 triangle index within its geometry
    uv: np.ndarray  # float32 (..., 2) barycentric coordinates (weights of vertex 1 and vertex 2)
    normal: np.ndarray  # float32 (..., 3) normal of the hit triangle (from its winding)

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.t)


class Caster:
    INVALID = 0xFFFFFFFF

    def __init__(self, *meshes, nthreads: Optional[int] = None):
        """``meshes``: objects with ``vertices`` (N, 3) and ``faces`` (M, 3) (TexturedMesh, trimesh.Trimesh, ...);
        geometry id i is the i-th mesh. ``nthreads``: 0 = all cores; default ``$LTRRIE_THREADS`` (set by the build
        runner per worker) or 0."""
        import open3d as o3d

        self._o3d = o3d
        self.nthreads = default_threads() if nthreads is None else int(nthreads)
        self.scene = o3d.t.geometry.RaycastingScene(nthreads=self.nthreads)
        self.triangles = 0
        self.geometry_ids: list[int] = []
        for m in meshes:
            self.geometry_ids.append(self.add(m.vertices, m.faces))

    def add(self, vertices, faces) -> int:
        o3d = self._o3d
        v = np.ascontiguousarray(np.asarray(vertices, dtype=np.float32).reshape(-1, 3))
        f = np.ascontiguousarray(np.asarray(faces, dtype=np.uint32).reshape(-1, 3))
        self.triangles += len(f)
        return int(self.scene.add_triangles(o3d.core.Tensor.from_numpy(v), o3d.core.Tensor.from_numpy(f)))

    def cast_rays(self, rays: np.ndarray) -> dict:
        """Raw open3d result for a float32 (..., 6) ray array (origin, direction); values stay open3d tensors."""
        rays = np.ascontiguousarray(rays, dtype=np.float32)
        return self.scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays), nthreads=self.nthreads)

    def cast(self, origins, directions) -> Hits:
        origins = np.asarray(origins, dtype=np.float32)
        directions = np.asarray(directions, dtype=np.float32)
        shape = np.broadcast_shapes(origins.shape, directions.shape)
        rays = np.empty(shape[:-1] + (6,), dtype=np.float32)
        rays[..., :3] = origins
        rays[..., 3:] = directions
        r = self.cast_rays(rays)
        return Hits(
            t=r["t_hit"].numpy(),
            geometry=r["geometry_ids"].numpy(),
            primitive=r["primitive_ids"].numpy(),
            uv=r["primitive_uvs"].numpy(),
            normal=r["primitive_normals"].numpy(),
        )


_SHARED: list = []  # [(weakref to the mesh, nthreads, Caster)]: the last mesh asked for


def shared_caster(mesh, nthreads: Optional[int] = None) -> Caster:
    """One :class:`Caster` of ``mesh`` alone for everyone who asks while that mesh object lives (the floors, the
    navigable grid, the viewpoints and the renderer of an environment share its ray-casting scene, whose
    acceleration structure is built once, at the first cast). Only the last mesh's caster is kept."""
    import weakref

    nthreads = default_threads() if nthreads is None else int(nthreads)
    if _SHARED:
        ref, n, caster = _SHARED[0]
        if ref() is mesh and n == nthreads:
            return caster
    _SHARED.clear()  # the old one's memory goes before the new one is built
    caster = Caster(mesh, nthreads=nthreads)
    def _gone(r) -> None:
        if _SHARED and _SHARED[0][0] is r:
            _SHARED.clear()

    try:
        ref = weakref.ref(mesh, _gone)
    except TypeError:  # not weak-referenceable: not shared
        return caster
    _SHARED.append((ref, nthreads, caster))
    return caster


def face_normals_areas(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (from the winding, zero for degenerate faces) and areas of the faces, vectorised."""
    cross, norm = face_cross_norm(vertices, faces)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(norm[:, None] > 0, cross / norm[:, None], 0.0)
    return n, 0.5 * norm


def face_cross_norm(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) float64 cross products (v1 - v0) x (v2 - v0) of the faces and their (M,) norms: np.cross's and
    np.linalg.norm's arithmetic, a column at a time (np.cross works on strided views, ~3x slower)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    v0 = v[f[:, 0]]
    a = v[f[:, 1]] - v0
    b = v[f[:, 2]] - v0
    cross = np.empty_like(a)
    for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):  # as np.cross: a_i * b_j - a_j * b_i
        np.multiply(a[:, i], b[:, j], out=cross[:, k])
        cross[:, k] -= a[:, j] * b[:, i]
    return cross, np.linalg.norm(cross, axis=1)
