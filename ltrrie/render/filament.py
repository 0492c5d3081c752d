"""Second-opinion renderer: open3d's Filament ``OffscreenRenderer`` (a rasteriser), RGB and depth, no instance ids.

Headless on the CPU: with no X display open3d falls back to headless mode and Filament picks its Vulkan backend on
mesa's software driver (llvmpipe, Debian packages ``libvulkan1 mesa-vulkan-drivers``); nothing needs setting on a
machine that has those. Where several Vulkan drivers are installed, ``VK_ICD_FILENAMES`` can point at
``/usr/share/vulkan/icd.d/lvp_icd.x86_64.json`` to force llvmpipe. One renderer per process (Filament's engine is a
singleton); it is built on the first view of a size and reused. Everything is drawn unlit, as the raycast backend
does, with post-processing off; the colour response is undone by a table (see ``_UNLIT_SCALE``), so the two
backends' RGB agree up to filtering and 8-bit rounding in the darks.
"""
from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from ..geometry.frames import K_matrix
from .base import Backend, RenderResult


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send what native code writes to file descriptor 1 to descriptor 2 for a while."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # pragma: no cover - no real stdout
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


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
            with _stdout_to_stderr():  # Filament logs to stdout, where a `--json` command's output goes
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
                g.triangle_uvs = o3d.utility.Vector2dVector(uv)  # open3d takes GL-style uv (v up), as TexturedMesh
                g.triangle_material_ids = o3d.utility.IntVector(np.zeros(len(sel), dtype=np.int32))
                mat.albedo_img = o3d.geometry.Image(_rgba(m.textures[t]))
            else:
                if m.vertex_colors is not None:
                    c = np.asarray(m.vertex_colors)[:, :3][corners].reshape(-1, 3) / 255.0
                elif m.face_colors is not None:
                    c = np.repeat(np.asarray(m.face_colors)[sel, :3], 3, axis=0) / 255.0
                else:
                    c = np.full((3 * len(sel), 3), 128 / 255.0)
                g.vertex_colors = o3d.utility.Vector3dVector(_UNLIT_SCALE * srgb_to_linear(c))
            out.append((f"part{int(t)}", g, mat))
        return out

    def render(self, intrinsics: dict, camera_to_world) -> RenderResult:
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        r = self._ensure(W, H)
        K = K_matrix(intrinsics)
        extrinsic = np.linalg.inv(np.asarray(camera_to_world, dtype=np.float64))  # world -> camera (OpenCV axes)
        r.setup_camera(K, extrinsic, W, H)
        with _stdout_to_stderr():
            rgb = _OUTPUT_LUT[np.asarray(r.render_to_image())[..., :3]]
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


# Without post-processing, Filament's unlit output here is 0.5 x the linear value of an sRGB texture, written
# without sRGB encoding (measured on llvmpipe: texel 255 -> 128, 128 -> 28). Vertex colours are passed through as
# given, so they are given the same form (0.5 x linear), and the output is mapped back to sRGB by one table.
_UNLIT_SCALE = 0.5


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


_OUTPUT_LUT = np.rint(255 * linear_to_srgb(np.arange(256) / 255.0 / _UNLIT_SCALE)).astype(np.uint8)


def _rgba(texture) -> np.ndarray:
    t = np.asarray(texture, dtype=np.uint8)
    out = np.full(t.shape[:2] + (4,), 255, np.uint8)
    out[..., :3] = t[..., :3]
    return out
