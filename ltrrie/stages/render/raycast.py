"""The default renderer: open3d's Embree ``RaycastingScene`` on the CPU, one ray per pixel centre, no display.

Per view: the rays (a compiled kernel, into a buffer reused across views), one ``cast_rays`` call against the
colour mesh (the scene is built once per environment), then one compiled pass over the pixels per output
(:mod:`ltrrie.stages.render.kernels`): the hit distance is the depth directly (ray directions have camera-frame z = 1);
the per-pixel texture coordinate is interpolated from the hit triangle's corner UVs with the hit's barycentrics and
RGB sampled bilinearly in the mip level that fits the pixel's footprint (wrapped as the glTF sampler says:
:mod:`ltrrie.stages.render.textures`) from the face's texture, or interpolated from vertex colours, or the face colour. Instance ids come from the semantic layer: per-face labels,
or the id texture sampled with nearest-texel lookup at the pixel's own UV on the semantic mesh. When the semantic
mesh has the colour mesh's triangles (HM3D's ``.semantic.glb``, the generic source) the colour hits are reused;
otherwise (MP3D's ``_semantic.ply``) a second cast is made against it. Pixels with no hit: depth 0, id 0, black,
counted. The cast and the kernels use every core (``LTRRIE_THREADS`` where set); the cast holds the GIL, so Python threads
cannot overlap it.
"""
from __future__ import annotations

from typing import Literal, Optional

import numpy as np
from pydantic import Field

from ltrrie.stages.render import kernels
from ltrrie.geometry.raycast import Caster, shared_caster
from ltrrie.stages.render.base import Backend, BackendOptions, RenderResult
from ltrrie.stages.render.textures import TextureAtlas


class RaycastOptions(BackendOptions):
    texture_filter: Literal["mipmap", "bilinear"] = Field(
        "mipmap", description="colour sampling: bilinear in the mip level that fits each pixel's footprint "
        "(GPU-style bilinear filtering), or bilinear in the full-size texture everywhere (aliases far away)")


class RaycastBackend(Backend):
    name = "raycast"
    renders_instances = True
    Options = RaycastOptions

    def setup(self) -> None:
        color = self.loaded.color
        self.mesh = color
        self.caster = shared_caster(color)  # the one the floors and viewpoints cast against
        self.nthreads = self.caster.nthreads
        self.background = np.zeros(3, np.uint8)  # where nothing is hit
        self._rays = None
        self._ray_buf = None
        n_faces = len(color.faces)
        textures = [np.ascontiguousarray(t[..., :3], dtype=np.uint8) for t in (color.textures or [])]
        if color.uv is not None and color.face_texture is not None and textures:
            self.atlas = TextureAtlas(textures, color.uv, color.faces, color.face_texture, color.vertices,
                                      mipmaps=self.options.texture_filter == "mipmap", wrap=color.texture_wrap)
        else:
            self.atlas = TextureAtlas.empty(n_faces)
        self.vc_table = np.zeros((1, 9), np.float32)
        self.face_colors = np.zeros((1, 3), np.uint8)
        if color.vertex_colors is not None:
            vc = np.asarray(color.vertex_colors)[:, :3].astype(np.float32)[np.asarray(color.faces)]
            self.vc_table = np.ascontiguousarray(np.concatenate([vc[:, 0], vc[:, 1] - vc[:, 0], vc[:, 2] - vc[:, 0]],
                                                                axis=1))
            self.colour_mode = kernels.VERTEX_COLOURS
        elif color.face_colors is not None:
            self.face_colors = np.ascontiguousarray(np.asarray(color.face_colors, np.uint8)[:, :3])
            self.colour_mode = kernels.FACE_COLOURS
        else:
            self.colour_mode = kernels.GREY
        self._init_semantic(self.loaded.semantic)

    # -- semantics ------------------------------------------------------------------------------------------------
    def _init_semantic(self, sem) -> None:
        self.sem = sem
        self.sem_caster = None
        if sem is None:
            self.renders_instances = False
            return
        m = sem.mesh
        self.sem_shares_hits = same_triangles(self.mesh, m)
        if not self.sem_shares_hits:
            self.sem_caster = Caster(m, nthreads=self.nthreads)
        if sem.face_instance is not None:  # per-face labels: every face "constant", no texture
            self.sem_face_value = np.ascontiguousarray(sem.face_instance, dtype=np.int32)
            self.sem_atlas = TextureAtlas.empty(len(m.faces), np.int32)
        elif sem.id_textures is not None:
            face_texture = m.face_texture if m.face_texture is not None else np.zeros(len(m.faces), np.int16)
            id_textures = [np.ascontiguousarray(t, dtype=np.int32) for t in sem.id_textures]
            self.sem_atlas = TextureAtlas(id_textures, m.uv, m.faces, face_texture, wrap=m.texture_wrap)
            # faces inside one texel have one id; the others are looked up pixel by pixel at the pixel's uv
            self.sem_face_value = self.sem_atlas.face_constants(id_textures)
        else:
            self.renders_instances = False

    # -- a view ---------------------------------------------------------------------------------------------------
    def rays(self, intrinsics: dict, camera_to_world, out: Optional[np.ndarray] = None):
        """(H, W, 6) rays through the pixel centres as an open3d tensor: origin, direction with camera-frame z = 1
        (so a hit distance is the depth; pixel centres at +0.5, as :func:`ltrrie.core.frames.pixel_rays`),
        written into ``out`` (float32 (H, W, 6)) when given, else into a new array."""
        import open3d as o3d

        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        if out is None:
            out = np.empty((H, W, 6), np.float32)
        kernels.set_threads(self.nthreads)
        kernels.pinhole_rays(float(intrinsics["fx"]), float(intrinsics["fy"]), float(intrinsics["cx"]),
                             float(intrinsics["cy"]), np.asarray(camera_to_world, dtype=np.float64), out)
        return o3d.core.Tensor.from_numpy(out)

    def cast(self, intrinsics: dict, camera_to_world):
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        if self._ray_buf is None or self._ray_buf.shape != (H, W, 6):
            self._ray_buf = np.empty((H, W, 6), np.float32)
        self._rays = self.rays(intrinsics, camera_to_world, self._ray_buf)
        return self.caster.scene.cast_rays(self._rays, nthreads=self.nthreads)

    def render(self, intrinsics: dict, camera_to_world, rgb: bool = True, instances: bool = True) -> RenderResult:
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        r = self.cast(intrinsics, camera_to_world)
        depth = r["t_hit"].numpy().reshape(H, W)  # the hit distance is the depth (directions have camera z = 1)
        prim = r["primitive_ids"].numpy().reshape(H, W)
        bary = r["primitive_uvs"].numpy().reshape(H, W, 2)
        ids = None
        if instances and self.renders_instances:  # before shade_rgb, which zeroes the depth of missed pixels
            if self.sem_shares_hits:
                ids = self._instances(depth, prim, bary)
            else:
                rs = self.sem_caster.scene.cast_rays(self._rays, nthreads=self.nthreads)
                sem_depth = rs["t_hit"].numpy().reshape(H, W)
                sem_depth[np.isinf(depth)] = np.inf
                ids = self._instances(sem_depth, rs["primitive_ids"].numpy().reshape(H, W),
                                      rs["primitive_uvs"].numpy().reshape(H, W, 2))
        out_rgb = np.empty((H, W, 3), np.uint8)
        f = float(np.sqrt(float(intrinsics["fx"]) * float(intrinsics["fy"])))
        normals = r["primitive_normals"].numpy().reshape(H, W, 3)
        n_miss = kernels.shade_rgb(depth, prim, bary, normals, self._ray_buf, self.atlas.faces, np.float32(1.0 / f),
                                   *self.atlas.mip_args(), self.colour_mode, self.face_colors, self.vc_table,
                                   self.background, out_rgb)
        return RenderResult(rgb=out_rgb if rgb else None, depth=depth, instances=ids, no_hit_pixels=int(n_miss))

    def _instances(self, t_hit: np.ndarray, prim: np.ndarray, bary: np.ndarray) -> np.ndarray:
        out = np.empty(t_hit.shape, np.int32)
        return kernels.shade_ids(t_hit, prim, bary, self.sem_face_value, *self.sem_atlas.args(), out)


def same_triangles(a, b, atol: float = 1e-5, chunk: int = 1 << 18) -> bool:
    """True when meshes a and b hold the same triangles in the same order (so one cast serves both)."""
    if a is b:
        return True
    fa, fb = np.asarray(a.faces), np.asarray(b.faces)
    if fa.shape != fb.shape:
        return False
    va, vb = np.asarray(a.vertices), np.asarray(b.vertices)
    # the same arrays, or equal ones (HM3D's .semantic.glb: exactly the colour mesh's): no tolerant per-triangle
    # comparison (equal arrays are close; NaNs are unequal and go on to it)
    if (va is vb or (va.shape == vb.shape and np.array_equal(va, vb))) and (fa is fb or np.array_equal(fa, fb)):
        return True
    for s in range(0, len(fa), chunk):
        if not np.allclose(va[fa[s:s + chunk]], vb[fb[s:s + chunk]], atol=atol):
            return False
    return True
