"""The default renderer: open3d's Embree ``RaycastingScene`` on the CPU, one ray per pixel centre, no display.

Per view: one ``cast_rays`` call against the colour mesh (the scene is built once per environment); the hit
distance is the depth directly (ray directions have camera-frame z = 1); the per-pixel texture coordinate is
interpolated from the hit triangle's corner UVs with the hit's barycentrics; RGB is sampled bilinearly (cv2.remap,
glTF REPEAT wrapping) from the face's texture, or interpolated from vertex colours, or the face colour. Instance ids
come from the semantic layer: per-face labels, or the id texture sampled with nearest-texel lookup at the pixel's
own UV on the semantic mesh. When the semantic mesh has the colour mesh's triangles (HM3D's ``.semantic.glb``, the
generic source) the colour hits are reused; otherwise (MP3D's ``_semantic.ply``) a second cast is made against it.
Pixels with no hit: depth 0, id 0, black, counted.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..geometry.raycast import Caster
from ..scenes.base import texel_index
from .base import Backend, PixelDirections, RenderResult

UNTEXTURED_GREY = 128


def corner_table(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(M, 6) float32 per face: corner-0 uv, then (corner 1 - corner 0) and (corner 2 - corner 0) uv edges, so a
    hit's uv is ``t[:, 0:2] + b1 * t[:, 2:4] + b2 * t[:, 4:6]`` (b1, b2: barycentric weights of corners 1 and 2)."""
    c = np.asarray(uv, dtype=np.float64)[np.asarray(faces)]
    return np.concatenate([c[:, 0], c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]], axis=1).astype(np.float32)


def interpolate_uv(table: np.ndarray, prim: np.ndarray, bary: np.ndarray) -> np.ndarray:
    t = table[prim]
    b1 = bary[:, 0:1]
    b2 = bary[:, 1:2]
    return t[:, 0:2] + b1 * t[:, 2:4] + b2 * t[:, 4:6]


def group_by_texture(tex: np.ndarray, n_textures: int):
    """[(texture index or -1, pixel indices or None for all)] for an int16 per-pixel texture index."""
    counts = np.bincount(tex.astype(np.int64) + 1, minlength=n_textures + 1)
    present = np.flatnonzero(counts)
    if len(present) == 1:
        return [(int(present[0]) - 1, None)]
    order = np.argsort(tex, kind="stable")  # radix sort for int16
    ends = np.cumsum(counts)
    return [(int(k) - 1, order[ends[k] - counts[k]:ends[k]]) for k in present]


def remap_linear(texture: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples (n, C) of ``texture`` at continuous texel coordinates (centres at integers), wrapping."""
    import cv2

    n = len(x)
    cols = 1024
    pad = (-n) % cols
    if pad:
        x = np.concatenate([x, np.zeros(pad, np.float32)])
        y = np.concatenate([y, np.zeros(pad, np.float32)])
    out = cv2.remap(texture, x.reshape(-1, cols), y.reshape(-1, cols), cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.reshape(len(x), -1)[:n]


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
        n_faces = len(color.faces)
        self.textures = [np.ascontiguousarray(t[..., :3], dtype=np.uint8) for t in (color.textures or [])]
        if color.uv is not None and color.face_texture is not None and self.textures:
            self.uv_table = corner_table(color.uv, color.faces)
            self.face_texture = np.asarray(color.face_texture, dtype=np.int16)
        else:
            self.uv_table = None
            self.face_texture = np.full(n_faces, -1, np.int16)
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
        self.sem_id_textures = None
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
            self.sem_id_textures = [np.ascontiguousarray(t, dtype=np.int32) for t in sem.id_textures]
            self.sem_uv_table = corner_table(m.uv, m.faces)
            self.sem_face_texture = (np.asarray(m.face_texture, dtype=np.int16) if m.face_texture is not None
                                     else np.zeros(len(m.faces), np.int16))
        else:
            self.renders_instances = False

    def _instances(self, hit: np.ndarray, prim: np.ndarray, bary: np.ndarray) -> np.ndarray:
        if self.sem_face_instance is not None:
            ids = self.sem_face_instance[prim]
        else:
            uv = interpolate_uv(self.sem_uv_table, prim, bary)
            tex = self.sem_face_texture[prim]
            ids = np.zeros(len(prim), np.int32)
            for t, idx in group_by_texture(tex, len(self.sem_id_textures)):
                if t < 0:
                    continue
                img = self.sem_id_textures[t]
                sel = uv if idx is None else uv[idx]
                r, c = texel_index(sel, img.shape[0], img.shape[1])
                if idx is None:
                    ids = img[r, c]
                else:
                    ids[idx] = img[r, c]
        ids[~hit] = 0
        return ids

    # -- colour ---------------------------------------------------------------------------------------------------
    def _rgb(self, prim: np.ndarray, bary: np.ndarray) -> np.ndarray:
        n = len(prim)
        rgb = np.empty((n, 3), np.uint8)
        tex = self.face_texture[prim]
        uv = interpolate_uv(self.uv_table, prim, bary) if self.uv_table is not None else None
        for t, idx in group_by_texture(tex, len(self.textures)):
            if t >= 0:
                img = self.textures[t]
                sel = uv if idx is None else uv[idx]
                x = sel[:, 0] * np.float32(img.shape[1]) - np.float32(0.5)
                y = (np.float32(1.0) - sel[:, 1]) * np.float32(img.shape[0]) - np.float32(0.5)
                vals = remap_linear(img, x, y)
            else:
                p = prim if idx is None else prim[idx]
                if self.vertex_colors is not None:
                    b = bary if idx is None else bary[idx]
                    tt = self.vc_table[p]
                    vals = np.clip(tt[:, 0:3] + b[:, 0:1] * tt[:, 3:6] + b[:, 1:2] * tt[:, 6:9] + 0.5, 0, 255)
                    vals = vals.astype(np.uint8)
                elif self.face_colors is not None:
                    vals = self.face_colors[p]
                else:
                    vals = np.full((len(p), 3), UNTEXTURED_GREY, np.uint8)
            if idx is None:
                rgb[:] = vals
            else:
                rgb[idx] = vals
        return rgb

    # -- a view ---------------------------------------------------------------------------------------------------
    def cast(self, intrinsics: dict, camera_to_world):
        self._rays = self.directions.rays(intrinsics, camera_to_world, self._rays)
        return self.caster.cast_rays(self._rays)

    def render(self, intrinsics: dict, camera_to_world, rgb: bool = True, instances: bool = True) -> RenderResult:
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        r = self.cast(intrinsics, camera_to_world)
        t = r["t_hit"].numpy()
        hit = np.isfinite(t)
        n_hit = int(np.count_nonzero(hit))
        prim = r["primitive_ids"].numpy()
        if n_hit < len(prim):
            prim = np.where(hit, prim, 0)
        bary = r["primitive_uvs"].numpy()
        depth = np.where(hit, t, np.float32(0.0)).astype(np.float32, copy=False)
        out_rgb = None
        if rgb:
            out_rgb = self._rgb(prim, bary)
            if n_hit < len(prim):
                out_rgb[~hit] = self.background
            out_rgb = out_rgb.reshape(H, W, 3)
        ids = None
        if instances and self.renders_instances:
            if self.sem_shares_hits:
                ids = self._instances(hit, prim, bary)
            else:
                rs = self.sem_caster.cast_rays(self._rays)
                hs = np.isfinite(rs["t_hit"].numpy())
                ps = np.where(hs, rs["primitive_ids"].numpy(), 0)
                ids = self._instances(hs & hit, ps, rs["primitive_uvs"].numpy())
            ids = ids.reshape(H, W)
        return RenderResult(rgb=out_rgb, depth=depth.reshape(H, W), instances=ids, no_hit_pixels=len(prim) - n_hit)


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
