"""The default renderer: open3d's Embree ``RaycastingScene`` on the CPU, one ray per pixel centre, no display.

Per view: one ``cast_rays`` call against the colour mesh (the scene is built once per environment); the hit
distance is the depth directly (ray directions have camera-frame z = 1); the per-pixel texture coordinate is
interpolated from the hit triangle's corner UVs with the hit's barycentrics; RGB is sampled bilinearly (cv2.remap on
a texture atlas, glTF REPEAT wrapping: :mod:`ltrrie.render.textures`) from the face's texture, or interpolated from
vertex colours, or the face colour. Instance ids
come from the semantic layer: per-face labels, or the id texture sampled with nearest-texel lookup at the pixel's
own UV on the semantic mesh. When the semantic mesh has the colour mesh's triangles (HM3D's ``.semantic.glb``, the
generic source) the colour hits are reused; otherwise (MP3D's ``_semantic.ply``) a second cast is made against it.
Pixels with no hit: depth 0, id 0, black, counted. After the cast (which holds the GIL and uses every core), the
shading runs on row bands in parallel threads (numpy and cv2 release the GIL).
"""
from __future__ import annotations

import os
from typing import Optional

import numpy as np

from ..geometry.raycast import Caster
from .base import Backend, PixelDirections, RenderResult
from .textures import TextureAtlas

UNTEXTURED_GREY = 128


class RaycastBackend(Backend):
    name = "raycast"
    renders_instances = True

    def __init__(self, loaded, nthreads: Optional[int] = None, background=(0, 0, 0)):
        self.loaded = loaded
        color = loaded.color
        self.mesh = color
        self.caster = Caster(color, nthreads=nthreads)
        self.nthreads = self.caster.nthreads
        self.background = np.asarray(background, np.uint8)
        self.directions = PixelDirections()
        self._rays: Optional[np.ndarray] = None
        self._pool = None
        self.post_threads = self.nthreads or os.cpu_count() or 1  # threads shading row bands after each cast
        textures = [np.ascontiguousarray(t[..., :3], dtype=np.uint8) for t in (color.textures or [])]
        self.atlas = None
        if color.uv is not None and color.face_texture is not None and textures:
            self.atlas = TextureAtlas(textures, color.uv, color.faces, color.face_texture)
        self.vertex_colors = None if color.vertex_colors is None else np.asarray(color.vertex_colors)[:, :3]
        self.face_colors = None if color.face_colors is None else np.asarray(color.face_colors, np.uint8)[:, :3]
        if self.vertex_colors is not None:
            vc = self.vertex_colors.astype(np.float32)[np.asarray(color.faces)]
            self.vc_table = np.concatenate([vc[:, 0], vc[:, 1] - vc[:, 0], vc[:, 2] - vc[:, 0]], axis=1)
        self._init_semantic(loaded.semantic)

    # -- semantics ------------------------------------------------------------------------------------------------
    def _init_semantic(self, sem) -> None:
        self.sem = sem
        self.sem_caster = None
        self.sem_face_instance = None
        self.sem_atlas = None
        if sem is None:
            self.renders_instances = False
            return
        m = sem.mesh
        self.sem_shares_hits = same_triangles(self.mesh, m)
        if not self.sem_shares_hits:
            self.sem_caster = Caster(m, nthreads=self.nthreads)
        if sem.face_instance is not None:
            self.sem_face_instance = np.asarray(sem.face_instance, dtype=np.int32)
        elif sem.id_textures is not None:
            face_texture = m.face_texture if m.face_texture is not None else np.zeros(len(m.faces), np.int16)
            id_textures = [np.ascontiguousarray(t, dtype=np.int32) for t in sem.id_textures]
            self.sem_atlas = TextureAtlas(id_textures, m.uv, m.faces, face_texture)
            self.sem_face_constant = self.sem_atlas.face_constants(id_textures)
        else:
            self.renders_instances = False

    def _instances(self, miss: Optional[np.ndarray], prim: np.ndarray, bary: np.ndarray, shape) -> np.ndarray:
        import cv2

        if self.sem_face_instance is not None:
            ids = np.take(self.sem_face_instance, prim, mode="clip")
        else:
            # faces inside one texel have one id; the others are looked up pixel by pixel at the pixel's uv
            ids = np.take(self.sem_face_constant, prim, mode="clip")
            per_pixel = np.flatnonzero(ids < 0)
            if len(per_pixel) == len(ids):
                ids, _ = self.sem_atlas.sample(prim, bary, cv2.INTER_NEAREST, shape, fill=0)
            elif len(per_pixel):
                ids[per_pixel], _ = self.sem_atlas.sample(prim[per_pixel], bary[per_pixel], cv2.INTER_NEAREST,
                                                          fill=0)
        if miss is not None:
            ids[miss] = 0
        return ids

    # -- colour ---------------------------------------------------------------------------------------------------
    def _rgb(self, prim: np.ndarray, bary: np.ndarray, shape) -> np.ndarray:
        import cv2

        if self.atlas is not None:
            rgb, untextured = self.atlas.sample(prim, bary, cv2.INTER_LINEAR, shape)
            if untextured is None:
                return rgb
        else:
            rgb, untextured = np.empty((len(prim), 3), np.uint8), slice(None)
        p = prim[untextured]
        if self.vertex_colors is not None:
            b = bary[untextured]
            tt = np.take(self.vc_table, p, axis=0, mode="clip")
            vals = np.clip(tt[:, 0:3] + b[:, 0:1] * tt[:, 3:6] + b[:, 1:2] * tt[:, 6:9] + 0.5, 0, 255)
            rgb[untextured] = vals.astype(np.uint8)
        elif self.face_colors is not None:
            rgb[untextured] = np.take(self.face_colors, p, axis=0, mode="clip")
        else:
            rgb[untextured] = UNTEXTURED_GREY
        return rgb

    # -- a view ---------------------------------------------------------------------------------------------------
    def rays(self, intrinsics: dict, camera_to_world) -> np.ndarray:
        self._rays = self.directions.rays(intrinsics, camera_to_world, self._rays)
        return self._rays

    def cast(self, intrinsics: dict, camera_to_world):
        return self.caster.cast_rays(self.rays(intrinsics, camera_to_world))

    def render(self, intrinsics: dict, camera_to_world, rgb: bool = True, instances: bool = True) -> RenderResult:
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        r = self.cast(intrinsics, camera_to_world)
        depth = r["t_hit"].numpy()  # the hit distance is the depth (directions have camera z = 1)
        prim = r["primitive_ids"].numpy()  # INVALID where missed: np.take(..., mode="clip") keeps it in range
        bary = r["primitive_uvs"].numpy()
        miss = np.isinf(depth)
        n_miss = int(np.count_nonzero(miss))
        if n_miss:
            depth[miss] = 0.0
        want_ids = instances and self.renders_instances
        sem = None
        if want_ids and not self.sem_shares_hits:
            rs = self.sem_caster.cast_rays(self._rays)
            sem_miss = np.isinf(rs["t_hit"].numpy())
            sem = (sem_miss | miss, rs["primitive_ids"].numpy(), rs["primitive_uvs"].numpy())
        out_rgb = np.empty((H * W, 3), np.uint8) if rgb else None
        ids = np.empty(H * W, np.int32) if want_ids else None

        def band(r0: int, r1: int) -> None:  # numpy and cv2 release the GIL: bands run in parallel
            a, b = r0 * W, r1 * W
            p, bc = prim[a:b], bary[a:b]
            if rgb:
                out_rgb[a:b] = self._rgb(p, bc, (r1 - r0, W))
                if n_miss:
                    out_rgb[a:b][miss[a:b]] = self.background
            if want_ids:
                if sem is None:
                    ids[a:b] = self._instances(miss[a:b] if n_miss else None, p, bc, (r1 - r0, W))
                else:
                    ids[a:b] = self._instances(sem[0][a:b], sem[1][a:b], sem[2][a:b], (r1 - r0, W))

        self._run_bands(band, H)
        return RenderResult(rgb=None if out_rgb is None else out_rgb.reshape(H, W, 3), depth=depth.reshape(H, W),
                            instances=None if ids is None else ids.reshape(H, W), no_hit_pixels=n_miss)

    def _run_bands(self, band, H: int) -> None:
        n = self.post_threads
        if n <= 1 or H < 2 * n:
            band(0, H)
            return
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="ltrrie-raycast")
        edges = np.linspace(0, H, n + 1).astype(int)
        for f in [self._pool.submit(band, int(edges[i]), int(edges[i + 1])) for i in range(n)]:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


def same_triangles(a, b, atol: float = 1e-5, chunk: int = 1 << 18) -> bool:
    """True when meshes a and b hold the same triangles in the same order (so one cast serves both)."""
    if a is b:
        return True
    fa, fb = np.asarray(a.faces), np.asarray(b.faces)
    if fa.shape != fb.shape:
        return False
    va, vb = np.asarray(a.vertices), np.asarray(b.vertices)
    if va is vb and (fa is fb or np.array_equal(fa, fb)):
        return True
    for s in range(0, len(fa), chunk):
        if not np.allclose(va[fa[s:s + chunk]], vb[fb[s:s + chunk]], atol=atol):
            return False
    return True
