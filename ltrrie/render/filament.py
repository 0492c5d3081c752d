"""Second-opinion renderer: open3d's Filament ``OffscreenRenderer`` (a rasteriser), RGB and depth, no instance ids.

Headless on the CPU: with no X display open3d falls back to headless mode and Filament picks its Vulkan backend on
mesa's software driver (llvmpipe, Debian packages ``libvulkan1 mesa-vulkan-drivers``); nothing needs setting on a
machine that has those. Where several Vulkan drivers are installed, ``VK_ICD_FILENAMES`` can point at
``/usr/share/vulkan/icd.d/lvp_icd.x86_64.json`` to force llvmpipe. One renderer per process (Filament's engine is a
singleton); it is built on the first view of a size and reused. Textures are drawn unlit (what the raycast backend
does), so the two backends' RGB agree up to filtering.
"""
from __future__ import annotations

import numpy as np

from .base import Backend, RenderResult


class FilamentBackend(Backend):
    name = "filament"
    renders_instances = False
    _renderer = None  # process-wide (Filament allows one engine)
    _size = None

    def __init__(self, loaded, **_):
        self.loaded = loaded
        self._scene_added = False

    def _ensure(self, W: int, H: int):
        import open3d.visualization.rendering as rendering

        cls = type(self)
        if cls._renderer is None or cls._size != (W, H):
            if cls._renderer is not None:
                cls._renderer.scene.clear_geometry()
                del cls._renderer
                cls._renderer = None
            cls._renderer = rendering.OffscreenRenderer(W, H)
            cls._size = (W, H)
            self._scene_added = False
        r = cls._renderer
        if not self._scene_added:
            r.scene.clear_geometry()
            r.scene.set_background([0.0, 0.0, 0.0, 1.0])
            r.scene.view.set_post_processing(False)
            for name, geom, mat in self._geometries(rendering):
                r.scene.add_geometry(name, geom, mat)
            self._scene_added = True
        return r

    def _geometries(self, rendering):
        """Legacy open3d meshes, one per texture (unshared corners carry the uvs) and one for the untextured faces
        (vertex or face colours, grey otherwise), each with an unlit material."""
        import open3d as o3d

        m = self.loaded.color
        V = np.asarray(m.vertices, dtype=np.float64)
        F = np.asarray(m.faces, dtype=np.int64)
        tex_of_face = (np.asarray(m.face_texture) if m.face_texture is not None and m.uv is not None
                       else np.full(len(F), -1))
        out = []
        for t in np.unique(tex_of_face):
            sel = np.flatnonzero(tex_of_face == t)
            corners = F[sel]
            g = o3d.geometry.TriangleMesh()
            g.vertices = o3d.utility.Vector3dVector(V[corners].reshape(-1, 3))
            g.triangles = o3d.utility.Vector3iVector(np.arange(3 * len(sel), dtype=np.int32).reshape(-1, 3))
            mat = rendering.MaterialRecord()
            mat.shader = "defaultUnlit"
            if t >= 0 and t < len(m.textures):
                uv = np.asarray(m.uv, dtype=np.float64)[corners].reshape(-1, 2)
                # open3d/Filament sample with v measured from the top row (image convention): flip the GL-style v
                g.triangle_uvs = o3d.utility.Vector2dVector(np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1))
                g.triangle_material_ids = o3d.utility.IntVector(np.zeros(len(sel), dtype=np.int32))
                mat.albedo_img = o3d.geometry.Image(np.ascontiguousarray(m.textures[t][..., :3], dtype=np.uint8))
            else:
                if m.vertex_colors is not None:
                    c = np.asarray(m.vertex_colors)[:, :3][corners].reshape(-1, 3) / 255.0
                elif m.face_colors is not None:
                    c = np.repeat(np.asarray(m.face_colors)[sel, :3], 3, axis=0) / 255.0
                else:
                    c = np.full((3 * len(sel), 3), 128 / 255.0)
                g.vertex_colors = o3d.utility.Vector3dVector(c)
            out.append((f"part{int(t)}", g, mat))
        return out

    def render(self, intrinsics: dict, camera_to_world) -> RenderResult:
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        r = self._ensure(W, H)
        K = np.array([[intrinsics["fx"], 0, intrinsics["cx"]], [0, intrinsics["fy"], intrinsics["cy"]], [0, 0, 1.0]])
        extrinsic = np.linalg.inv(np.asarray(camera_to_world, dtype=np.float64))  # world -> camera (OpenCV axes)
        r.setup_camera(K, extrinsic, W, H)
        rgb = np.asarray(r.render_to_image())[..., :3].copy()
        depth = np.asarray(r.render_to_depth_image(z_in_view_space=True)).astype(np.float32)
        miss = ~np.isfinite(depth)
        depth[miss] = 0.0
        rgb[miss] = 0
        return RenderResult(rgb=rgb, depth=depth, instances=None, no_hit_pixels=int(miss.sum()))

    def close(self) -> None:
        # keep the process-wide renderer (building another engine in the same process is unreliable)
        if type(self)._renderer is not None:
            type(self)._renderer.scene.clear_geometry()
        self._scene_added = False
