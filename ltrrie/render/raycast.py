"""The default renderer: open3d's Embree ``RaycastingScene`` on the CPU, one ray per pixel centre, no display.

Per view: one ``cast_rays`` call against the colour mesh (the scene is built once per environment); the hit
distance is the depth directly (ray directions have camera-frame z = 1); the per-pixel texture coordinate is
interpolated from the hit triangle's corner UVs with the hit's barycentrics; RGB is sampled bilinearly (cv2.remap on
a texture atlas, glTF REPEAT wrapping: :mod:`ltrrie.render.textures`) from the face's texture, or interpolated from
vertex colours, or the face colour. Instance ids
come from the semantic layer: per-face labels, or the id texture sampled with nearest-texel lookup at the pixel's
own UV on the semantic mesh. When the semantic mesh has the colour mesh's triangles (HM3D's ``.semantic.glb``, the
generic source) the colour hits are reused; otherwise (MP3D's ``_semantic.ply``) a second cast is made against it.
Pixels with no hit: depth 0, id 0, black, counted. The rays come from open3d (C++); the cast uses every core
(open3d's threads; it holds the GIL, so Python threads cannot overlap it); cv2.remap samples with its own threads.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..geometry.frames import K_matrix
from ..geometry.raycast import Caster
from .base import Backend, RenderResult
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
        self._rays = None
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
            self.sem_all_constant = bool((self.sem_face_constant >= 0).all())
        else:
            self.renders_instances = False

    def _instances(self, miss: Optional[np.ndarray], prim: np.ndarray, bary: np.ndarray, shape) -> np.ndarray:
        import cv2

        if self.sem_face_instance is not None:
            ids = np.take(self.sem_face_instance, prim, mode="clip")
        else:
            # faces inside one texel have one id; the others are looked up pixel by pixel at the pixel's uv
            ids = np.take(self.sem_face_constant, prim, mode="clip")
            per_pixel = () if self.sem_all_constant else np.flatnonzero(ids < 0)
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
    def rays(self, intrinsics: dict, camera_to_world):
        """(H, W, 6) rays through the pixel centres as an open3d tensor: origin, direction with camera-frame z = 1
        (so a hit distance is the depth), made by open3d in C++ (pixel centres at +0.5, as
        :func:`ltrrie.geometry.frames.pixel_rays`)."""
        import open3d as o3d

        K = K_matrix(intrinsics)
        extrinsic = np.linalg.inv(np.asarray(camera_to_world, dtype=np.float64))
        return o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            o3d.core.Tensor(K), o3d.core.Tensor(extrinsic), int(intrinsics["width"]), int(intrinsics["height"]))

    def cast(self, intrinsics: dict, camera_to_world):
        self._rays = self.rays(intrinsics, camera_to_world)
        return self.caster.scene.cast_rays(self._rays, nthreads=self.nthreads)

    def render(self, intrinsics: dict, camera_to_world, rgb: bool = True, instances: bool = True) -> RenderResult:
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        r = self.cast(intrinsics, camera_to_world)
        depth = r["t_hit"].numpy().reshape(-1)  # the hit distance is the depth (directions have camera z = 1)
        prim = r["primitive_ids"].numpy().reshape(-1)  # INVALID where missed: np.take(mode="clip") keeps it in range
        bary = r["primitive_uvs"].numpy().reshape(-1, 2)
        miss = np.isinf(depth)
        n_miss = int(np.count_nonzero(miss))
        if n_miss:
            depth[miss] = 0.0
        else:
            miss = None
        out_rgb = None
        if rgb:
            out_rgb = self._rgb(prim, bary, (H, W))
            if n_miss:
                out_rgb[miss] = self.background
            out_rgb = out_rgb.reshape(H, W, 3)
        ids = None
        if instances and self.renders_instances:
            if self.sem_shares_hits:
                ids = self._instances(miss, prim, bary, (H, W))
            else:
                rs = self.sem_caster.scene.cast_rays(self._rays, nthreads=self.nthreads)
                sem_miss = np.isinf(rs["t_hit"].numpy().reshape(-1))
                if n_miss:
                    sem_miss |= miss
                ids = self._instances(sem_miss, rs["primitive_ids"].numpy().reshape(-1),
                                      rs["primitive_uvs"].numpy().reshape(-1, 2), (H, W))
            ids = ids.reshape(H, W)
        return RenderResult(rgb=out_rgb, depth=depth.reshape(H, W), instances=ids, no_hit_pixels=n_miss)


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
