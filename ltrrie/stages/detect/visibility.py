"""How much of an instance a view shows, and whether its projection is cut by the image border.

visible fraction = visible pixels (from the instance image) / pixels of the instance's *unoccluded* projection.
The projection is measured in one of two ways, and the detection records which (``Detection.visible_method``):

``mesh``  ray casting against only that instance's own triangles (a small RaycastingScene per instance, built the
          first time the instance is seen), through the pixel centres inside the instance's projected 3D box. The
          image plane is extended past the border (by ``EXTEND`` of the image size on each side), so the pixels that
          the border cuts off count as not visible. Large projections are sampled on a regular pixel grid
          (``max_rays`` rays at most, each standing for stride x stride pixels).
``aabb``  the fallback when the mesh is not available: the projected silhouette of the 3D box (the convex hull of
          its corners clipped at the near plane). The box covers at least the object, so this overestimates the
          projection and the fraction is a lower bound.

Truncation: ``mesh``: the instance's own projection reaches past the image border; ``aabb``: the projected box
corners do (or the box reaches behind the camera).
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Optional

import numpy as np

EXTEND = 0.5  # extra image plane on each side, as a fraction of the image size
_EDGES = [(0, 1), (0, 2), (0, 4), (1, 3), (1, 5), (2, 3), (2, 6), (3, 7), (4, 5), (4, 6), (5, 7), (6, 7)]


@dataclass
class Visibility:
    fraction: Optional[float]
    truncated: Optional[bool]
    method: Optional[str]
    projection_px: Optional[float] = None


_CORNER = np.array([[(i >> 2) & 1, (i >> 1) & 1, i & 1] for i in range(8)]) == 1


def box_corners(aabb) -> np.ndarray:
    lo, hi = np.asarray(aabb, dtype=float)
    return np.where(_CORNER, hi, lo)


_LAST_POSE: list = []  # [(camera_to_world's bytes, its inverse)]: a view's boxes share one inversion


def world_to_camera(camera_to_world) -> np.ndarray:
    """The inverse of a camera-to-world 4x4 (the last one's is kept: a detector asks for it for every box of a
    view)."""
    T = np.asarray(camera_to_world, dtype=float)
    key = T.tobytes()
    last = _LAST_POSE[0] if _LAST_POSE else None
    if last is not None and last[0] == key:
        return last[1]
    w2c = np.linalg.inv(T)
    w2c.setflags(write=False)
    _LAST_POSE[:] = [(key, w2c)]
    return w2c


def to_camera(points_world: np.ndarray, camera_to_world) -> np.ndarray:
    w2c = world_to_camera(camera_to_world)
    return np.asarray(points_world, dtype=float) @ w2c[:3, :3].T + w2c[:3, 3]


def clipped_box_camera(aabb, camera_to_world, near: float) -> tuple[np.ndarray, bool]:
    """Camera-frame vertices of the 3D box cut at the plane z = near (the part in front of the camera), and
    whether anything was cut away."""
    c = to_camera(box_corners(aabb), camera_to_world)
    front = c[:, 2] >= near
    pts = [c[front]]
    cut = not front.all()
    if cut:
        for a, b in _EDGES:
            za, zb = c[a, 2], c[b, 2]
            if (za >= near) != (zb >= near):
                t = (near - za) / (zb - za)
                pts.append((c[a] + t * (c[b] - c[a]))[None])
    return np.concatenate(pts, axis=0), cut


def project_camera(points_cam: np.ndarray, intr) -> np.ndarray:
    z = points_cam[:, 2]
    return np.stack([intr.fx * points_cam[:, 0] / z + intr.cx, intr.fy * points_cam[:, 1] / z + intr.cy], axis=1)


def extended_window(width: int, height: int) -> tuple[int, int, int, int]:
    ex, ey = int(math.ceil(EXTEND * width)), int(math.ceil(EXTEND * height))
    return -ex, -ey, width + ex, height + ey


def box_projection(aabb, view, near: float):
    """(hull points (K, 2) in pixels or None when the box is behind the camera, cut-by-near-plane flag)."""
    pts, cut = clipped_box_camera(aabb, view.camera_to_world, near)
    if len(pts) == 0:
        return None, cut
    return project_camera(pts, view.intrinsics), cut


def pixel_window(uv: np.ndarray, width: int, height: int) -> tuple[tuple[int, int, int, int], bool]:
    """Integer pixel rectangle [x0, y0, x1, y1) covering ``uv``, limited to the extended image plane; and whether
    that limit cut it."""
    wx0, wy0, wx1, wy1 = extended_window(width, height)
    x0, y0 = np.floor(uv.min(axis=0)).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
    limited = x0 < wx0 or y0 < wy0 or x1 > wx1 or y1 > wy1
    return (max(x0, wx0), max(y0, wy0), min(x1, wx1), min(y1, wy1)), limited


def outside_image(uv: np.ndarray, width: int, height: int, tol: float = 1e-6) -> bool:
    return bool((uv[:, 0] < -tol).any() or (uv[:, 1] < -tol).any() or (uv[:, 0] > width + tol).any()
                or (uv[:, 1] > height + tol).any())


def sample_grid(window: tuple[int, int, int, int], max_samples: int):
    """Pixel columns and rows of a regular grid over ``window`` with at most about ``max_samples`` points, and the
    number of pixels each sample stands for."""
    x0, y0, x1, y1 = window
    stride = max(1, int(math.ceil(math.sqrt((x1 - x0) * (y1 - y0) / max(1, max_samples)))))
    cc, rr = np.meshgrid(np.arange(x0, x1, stride), np.arange(y0, y1, stride))
    return cc, rr, float(stride * stride)


def inside_convex(points: np.ndarray, hull: np.ndarray) -> np.ndarray:
    """Which of ``points`` (..., 2) lie inside the convex polygon ``hull`` (K, 2, counter-clockwise)."""
    inside = np.ones(points.shape[:-1], dtype=bool)
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        e = b - a
        inside &= (e[0] * (points[..., 1] - a[1]) - e[1] * (points[..., 0] - a[0])) >= 0
    return inside


def convex_hull(uv: np.ndarray) -> np.ndarray:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return uv[ConvexHull(uv).vertices]  # counter-clockwise for 2-D input
    except (QhullError, ValueError):  # degenerate (a box seen edge-on): no area
        return uv[:0]


def silhouette_pixels(uv: np.ndarray, window: tuple[int, int, int, int], max_samples: int) -> float:
    """Pixels whose centre lies inside the convex hull of ``uv`` within ``window`` (sampled like the rays)."""
    x0, y0, x1, y1 = window
    hull = convex_hull(uv)
    if x1 <= x0 or y1 <= y0 or len(hull) < 3:
        return 0.0
    cc, rr, weight = sample_grid(window, max_samples)
    return float(inside_convex(np.stack([cc + 0.5, rr + 0.5], axis=-1), hull).sum()) * weight


def aabb_visibility(aabb, view, visible_px: int, max_samples: int = 10000, near: float = 0.01) -> Visibility:
    W, H = int(view.width), int(view.height)
    uv, cut = box_projection(aabb, view, near)
    if uv is None:
        return Visibility(None, None, None)
    truncated = cut or outside_image(uv, W, H)
    window, _ = pixel_window(uv, W, H)
    total = silhouette_pixels(uv, window, max_samples)
    if total <= 0:
        return Visibility(None, truncated, None)
    return Visibility(min(1.0, visible_px / total), truncated, "aabb", float(total))


class InstanceMeshes:
    """Per-instance triangle sets of a scene's semantic layer, each with its own ray caster built on first use.
    Safe to share between threads (the semantic detector's views run on several): an instance is placed and its
    caster built under a lock, and what is placed is never changed after (the arrays only grow, by copies that keep
    it), so a thread reading them sees every instance it placed."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, face_instance: np.ndarray):
        self.vertices = np.asarray(vertices, dtype=np.float32)
        self.faces = np.asarray(faces)
        face_instance = np.asarray(face_instance)
        top = int(face_instance.max()) if len(face_instance) else 0
        if face_instance.dtype.kind in "iu" and top <= 4 * len(face_instance) + (1 << 20):
            from ltrrie.stages.detect.kernels import faces_by_instance

            # ids 1..top counted into place: the faces of each id in face order, as the stable sort lists them
            order, starts = faces_by_instance(face_instance.astype(np.int64, copy=False), max(top, 0))
            ids = np.nonzero(starts[2:] > starts[1:-1])[0] + 1
            self._faces_of = {int(i): order[starts[i]:starts[i + 1]] for i in ids}
        else:  # ids too large to count into place (or not integers): sorted
            order = np.argsort(face_instance, kind="stable")
            ids, starts = np.unique(face_instance[order], return_index=True)
            ends = np.append(starts[1:], len(order))
            self._faces_of = {int(i): order[s:e] for i, s, e in zip(ids, starts, ends) if i > 0}
        self._casters: dict = {}
        # the instances' own vertices (float64) and faces (indices into them) once asked for, one after another in
        # two growing arrays (a view's instances are read from there by the kernel, not copied together)
        self._span: dict = {}  # instance id -> (first vertex, end, first face, end) in the arrays below
        # room for every face from the start (the instances' faces are disjoint) and about as many vertices as the
        # mesh has (an instance's vertices are its own but for those shared with a neighbour): untouched memory
        # costs nothing, and growing the arrays would copy them
        self._pool_v = np.empty((len(self.vertices) + 1024, 3), dtype=np.float64)
        self._pool_f = np.empty((len(self.faces), 3), dtype=np.int64)
        self._nv = self._nf = 0
        self._mark: Optional[np.ndarray] = None
        self._lock = threading.Lock()

    @classmethod
    def from_loaded_scene(cls, loaded) -> Optional["InstanceMeshes"]:
        sem = getattr(loaded, "semantic", None)
        if sem is None or sem.mesh is None:
            return None
        fi = face_instances(sem)
        if fi is None:
            return None
        return cls(sem.mesh.vertices, sem.mesh.faces, fi)

    def has(self, instance_id: int) -> bool:
        return int(instance_id) in self._faces_of

    def caster(self, instance_id: int):
        iid = int(instance_id)
        caster = self._casters.get(iid)
        if caster is None:
            from ltrrie.geometry.raycast import Caster

            lv, lf = self.local_mesh(iid)
            with self._lock:
                caster = self._casters.get(iid)
                if caster is None:
                    caster = Caster(nthreads=1)
                    caster.add(lv, lf)  # as float32 (the vertices' own values) and uint32
                    self._casters[iid] = caster
        return caster

    def visibility(self, instance_id: int, aabb, view, visible_px: int, max_rays: int = 10000,
                   near: float = 0.01) -> Visibility:
        W, H = int(view.width), int(view.height)
        uv, cut = box_projection(aabb, view, near)
        if uv is None:
            return Visibility(None, None, None)
        (x0, y0, x1, y1), limited = pixel_window(uv, W, H)
        if x1 <= x0 or y1 <= y0:
            return Visibility(None, None, None)
        cc, rr, weight = sample_grid((x0, y0, x1, y1), max_rays)
        u, v = cc + 0.5, rr + 0.5
        intr = view.intrinsics
        d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
        T = np.asarray(view.camera_to_world, dtype=float)
        d = d @ T[:3, :3].T  # not normalised: t is then depth along the optical axis; only hits matter here
        hit = self.caster(instance_id).cast(T[:3, 3][None, None, :], d).hit
        inside = (cc >= 0) & (cc < W) & (rr >= 0) & (rr < H)
        total = float(hit.sum()) * weight
        if total <= 0:
            return Visibility(None, bool(cut or outside_image(uv, W, H)), None)
        truncated = bool((hit & ~inside).any() or (limited and hit.any()))
        return Visibility(min(1.0, visible_px / total), truncated, "mesh", total)

    def _place(self, instance_id: int) -> tuple[int, int, int, int]:
        """Where the instance's own vertices and faces are in the growing arrays (put there on first use)."""
        iid = int(instance_id)
        span = self._span.get(iid)
        if span is None:
            with self._lock:
                span = self._span.get(iid) or self._place_new(iid)
        return span

    def _place_new(self, iid: int) -> tuple[int, int, int, int]:
        """:meth:`_place` for an instance not placed yet (the caller holds the lock)."""
        from ltrrie.stages.detect.kernels import local_faces

        if self._mark is None:
            self._mark = np.full(len(self.vertices), -1, dtype=np.int64)
        used, local = local_faces(self.faces, self._faces_of[iid], self._mark)
        nv, nf = self._nv + len(used), self._nf + len(local)
        if nv > len(self._pool_v):
            self._pool_v = _grown(self._pool_v, nv, self._nv)
        if nf > len(self._pool_f):
            self._pool_f = _grown(self._pool_f, nf, self._nf)
        self._pool_v[self._nv:nv] = self.vertices[used]
        self._pool_f[self._nf:nf] = local
        span = self._span[iid] = (self._nv, nv, self._nf, nf)
        self._nv, self._nf = nv, nf
        return span

    def local_mesh(self, instance_id: int) -> tuple[np.ndarray, np.ndarray]:
        """The instance's own vertices (float64 values of the float32 ones its ray caster gets) and its faces as
        indices into them (int64): the sorted vertices its faces use, as ``np.unique`` with its inverse gives."""
        vs, ve, fs, fe = self._place(instance_id)
        return self._pool_v[vs:ve], self._pool_f[fs:fe]

    def visibilities(self, instance_ids, aabbs, view, visible_px, max_rays: int = 10000,
                     near: float = 0.01) -> list[Visibility]:
        """:meth:`visibility` of several instances seen in one view (same results, bit for bit): the boxes are
        projected together, and a compiled kernel decides most samples from the instances' projected triangles, so
        that only the samples near a triangle edge are ray cast (:mod:`ltrrie.stages.detect.kernels`)."""
        n = len(instance_ids)
        if n == 0:
            return []
        W, H = int(view.width), int(view.height)
        intr = view.intrinsics
        T = np.asarray(view.camera_to_world, dtype=float)
        w2c = world_to_camera(T)
        boxes = np.asarray(aabbs, dtype=float).reshape(n, 2, 3)
        corners = np.where(_CORNER[None], boxes[:, 1:2, :], boxes[:, 0:1, :])  # = box_corners, per box
        cam = corners @ w2c[:3, :3].T + w2c[:3, 3]  # one 8x3 product per box, as in to_camera
        z = cam[..., 2]
        cut = ~(z >= near).all(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv_all = np.stack([intr.fx * cam[..., 0] / z + intr.cx, intr.fy * cam[..., 1] / z + intr.cy], axis=-1)
        out: list = [None] * n
        # pixel_window and the sample grid's stride and size of every box at once (the same arithmetic: floor / ceil
        # of the corners' extremes, the stride from the window's area); the boxes the near plane cuts one at a time
        wx0, wy0, wx1, wy1 = extended_window(W, H)
        front = np.nonzero(~cut)[0]
        win = np.zeros((n, 4), dtype=np.int64)
        limited = np.zeros(n, dtype=bool)
        if len(front):
            uvf = uv_all[front]
            lo = np.floor(uvf.min(axis=1)).astype(np.int64)
            hi = np.ceil(uvf.max(axis=1)).astype(np.int64)
            limited[front] = (lo[:, 0] < wx0) | (lo[:, 1] < wy0) | (hi[:, 0] > wx1) | (hi[:, 1] > wy1)
            win[front] = np.stack([np.maximum(lo[:, 0], wx0), np.maximum(lo[:, 1], wy0), np.minimum(hi[:, 0], wx1),
                                   np.minimum(hi[:, 1], wy1)], axis=1)
        uvs: dict = {}  # the projections of the cut boxes (clipped at the near plane)
        for i in np.nonzero(cut)[0].tolist():
            uv, _ = box_projection(aabbs[i], view, near)
            if uv is None:
                out[i] = Visibility(None, None, None)
                win[i] = 0  # no window: passed over below
                continue
            uvs[i] = uv
            (x0, y0, x1, y1), limited[i] = pixel_window(uv, W, H)
            win[i] = (x0, y0, x1, y1)
        x0, y0, x1, y1 = win.T
        ok = (x1 > x0) & (y1 > y0)
        area = np.where(ok, (x1 - x0) * (y1 - y0), 0)
        stride = np.maximum(1, np.ceil(np.sqrt(area / max(1, max_rays))).astype(np.int64))
        ncols = np.where(ok, (x1 - x0 + stride - 1) // stride, 0)
        nrows = np.where(ok, (y1 - y0 + stride - 1) // stride, 0)
        for i in np.nonzero(~ok)[0].tolist():
            if out[i] is None:
                out[i] = Visibility(None, None, None)
        for i in np.nonzero(ok & (ncols < 2))[0].tolist():
            # numpy's product of a one-column grid takes another path: keep it
            out[i] = self.visibility(instance_ids[i], aabbs[i], view, visible_px[i], max_rays, near)
        sel = np.nonzero(ok & (ncols >= 2))[0]
        if not len(sel):
            return out
        from ltrrie.stages.detect.kernels import classify_spans

        m = len(sel)
        spans = np.array([self._place(instance_ids[i]) for i in sel.tolist()], dtype=np.int64).reshape(m, 4)
        gx0, gy0, st, nc, nr = (np.ascontiguousarray(a[sel]) for a in (x0, y0, stride, ncols, nrows))
        sizes = nc * nr
        off = np.zeros(m, dtype=np.int64)
        np.cumsum(sizes[:-1], out=off[1:])
        total_n = int(sizes.sum())
        state = np.zeros(total_n, dtype=np.int8)
        unsure = np.empty(total_n, dtype=np.int64)
        n_sure = np.empty(m, dtype=np.int64)
        n_unsure = np.empty(m, dtype=np.int64)
        sure_out = np.empty(m, dtype=np.bool_)
        fallback = np.empty(m, dtype=np.bool_)
        org32 = T[:3, 3].astype(np.float32)
        # give_up False: an instance reaching the camera plane keeps its other triangles' sure hits, the rest of its
        # samples are cast (fallback stays False; visibility() would cast every one)
        classify_spans(self._pool_v, self._pool_f, np.ascontiguousarray(spans[:, 0]),
                       np.ascontiguousarray(spans[:, 1]), np.ascontiguousarray(spans[:, 2]),
                       np.ascontiguousarray(spans[:, 3]), gx0, gy0, st, nc, nr, off,
                       np.ascontiguousarray(w2c[:3, :3]), org32.astype(np.float64), float(intr.fx), float(intr.fy),
                       float(intr.cx), float(intr.cy), W, H, state, n_sure, sure_out, fallback, unsure, n_unsure,
                       False)
        # the unsure samples of all instances: their rays, computed as visibility() computes them
        parts = [unsure[off[k]:off[k] + n_unsure[k]] for k in range(m) if not fallback[k]]
        idx = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        owner = np.repeat(np.arange(m), np.where(fallback, 0, n_unsure))
        cc = gx0[owner] + (idx % nc[owner]) * st[owner]
        rr = gy0[owner] + (idx // nc[owner]) * st[owner]
        k_all = len(idx)
        if k_all:
            u, v = cc + 0.5, rr + 0.5
            d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
            if k_all == 1:  # a one-row product would take numpy's matrix-vector path
                d = np.concatenate([d, d])
            d = (d @ T[:3, :3].T)[:k_all]
            inside = (cc >= 0) & (cc < W) & (rr >= 0) & (rr < H)
            rays = np.empty((k_all, 6), dtype=np.float32)
            rays[:, :3] = org32
            rays[:, 3:] = d
        start = 0
        for k, i in enumerate(sel.tolist()):
            if fallback[k]:
                out[i] = self.visibility(instance_ids[i], aabbs[i], view, visible_px[i], max_rays, near)
                continue
            ku = int(n_unsure[k])
            hits = int(n_sure[k])
            hit_out = bool(sure_out[k])
            if ku:
                h = _occluded(self.caster(instance_ids[i]), rays[start:start + ku])
                hits += int(np.count_nonzero(h))
                hit_out = hit_out or bool((h & ~inside[start:start + ku]).any())
                start += ku
            s_k = int(st[k])
            total = float(hits) * float(s_k * s_k)
            if total <= 0:
                uv = uvs[i] if i in uvs else uv_all[i]
                out[i] = Visibility(None, bool(cut[i] or outside_image(uv, W, H)), None)
                continue
            truncated = bool(hit_out or (limited[i] and hits > 0))
            out[i] = Visibility(min(1.0, visible_px[i] / total), truncated, "mesh", total)
        return out


def _occluded(caster, rays: np.ndarray) -> np.ndarray:
    """Whether each ray (float32 (N, 6), C order) hits the caster's triangles at all: Embree's occlusion query,
    which runs the same triangle test as the closest-hit query that ``isfinite(cast_rays(...)["t_hit"])`` asks
    (the same rays: the same hits) but stops at any hit and returns one array instead of five (a third of the time
    of a view's few rays per instance)."""
    import open3d as o3d

    return caster.scene.test_occlusions(o3d.core.Tensor.from_numpy(rays), nthreads=caster.nthreads).numpy() != 0


def _grown(a: np.ndarray, need: int, used: int) -> np.ndarray:
    """``a`` with room for ``need`` rows at least (twice its size, not to copy it at every instance), its first
    ``used`` rows kept."""
    out = np.empty((max(need, 2 * len(a), 1024),) + a.shape[1:], dtype=a.dtype)
    out[:used] = a[:used]
    return out


def face_instances(semantic) -> Optional[np.ndarray]:
    """Per-face instance ids of a SemanticLayer: given directly (MP3D, generic labels), or for HM3D's id textures
    the loader's estimate (the id texel under each face's UV centroid, :func:`ltrrie.sources.hm3d.estimate_face_ids`)."""
    if semantic.face_instance is not None:
        return np.asarray(semantic.face_instance, dtype=np.int64)
    estimate = getattr(semantic, "face_instance_estimate", None)
    if estimate is None and semantic.id_textures:
        from ltrrie.sources.hm3d import estimate_face_ids

        estimate = estimate_face_ids(semantic.mesh, semantic.id_textures)
    return None if estimate is None else np.asarray(estimate, dtype=np.int64)
