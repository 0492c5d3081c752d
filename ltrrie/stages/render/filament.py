"""Second-opinion renderer: open3d's Filament ``OffscreenRenderer`` (a rasteriser), RGB and depth, no instance ids.

Headless on the CPU: with no X display open3d falls back to headless mode and Filament picks its Vulkan backend on
mesa's software driver (llvmpipe, Debian packages ``libvulkan1 mesa-vulkan-drivers``); nothing needs setting on a
machine that has those. Where several Vulkan drivers are installed, ``VK_ICD_FILENAMES`` can point at
``/usr/share/vulkan/icd.d/lvp_icd.x86_64.json`` to force llvmpipe.

The engine runs in a child process of its own (``python -m ltrrie.stages.render.filament``: none of the parent's threads,
OpenMP pools or locks are in it, and no main module is imported again), one per backend, its output (Filament's
banner, driver messages) in a log that an error message quotes. Filament allows one engine per process, and its
first frame sometimes never ends (on llvmpipe, 2 cores: 2 of 15 fresh engines waited forever in
``FilamentRenderer::BeginFrame``; CI once timed out after 300 s there), so no wait is unbounded: the scene upload
is given ``start_timeout_s``, each view ``timeout_s``; an engine that does not answer in time, or dies, is killed
and a fresh one asked again, up to ``attempts`` engines, then the view fails with a clear error. A different image size
starts a fresh engine. Triangles longer than ``max_edge_m`` are split before the upload (see ``_split_large``: the
slow first frames came from a few huge triangles; gdb showed llvmpipe's threads rasterising, not a deadlock).
Everything is drawn unlit, as the raycast backend does, with post-processing off; the colour response is undone by a
table (see ``_UNLIT_SCALE``), so the two backends' RGB agree up to filtering and 8-bit rounding in the darks.
"""
from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import Field

from ltrrie.core.frames import K_matrix
from ltrrie.stages.render.base import Backend, BackendOptions, RenderResult


class FilamentTimeout(RuntimeError):
    pass


class FilamentOptions(BackendOptions):
    timeout_s: float = Field(30.0, gt=0, description="seconds an engine is given for a view")
    start_timeout_s: float = Field(300.0, gt=0, description="seconds an engine is given to take the scene")
    attempts: int = Field(3, ge=1, description="engines tried (a fresh one after no answer or a dead one)")
    max_edge_m: float = Field(1.0, ge=0, description="triangles with a longer edge are split in four (again and "
                              "again, at most 8 times) before the upload: llvmpipe's frames stall for tens of seconds "
                              "on a few huge triangles; 0 uploads the mesh as it is")


class FilamentBackend(Backend):
    name = "filament"
    renders_instances = False
    Options = FilamentOptions

    def setup(self) -> None:
        self.timeout_s, self.start_timeout_s = self.options.timeout_s, self.options.start_timeout_s
        self.attempts = self.options.attempts
        self._parts = None
        self._proc = self._conn = None
        self._log = None
        self._size = None
        self._last_log = ""  # the end of the last engine given up on's log
        self.restarts = 0  # engines given up on (no answer in time, or died)

    # -- the child process -------------------------------------------------------------------------------------
    def _start(self, W: int, H: int) -> tuple[Optional[tuple], Optional[str]]:
        """Start an engine of this size with the scene: ``_ask``'s (answer, why not)."""
        self._stop()
        if self._parts is None:
            self._parts = [_split_large(p, self.options.max_edge_m) for p in _parts(self.loaded)]
        fd, self._log = tempfile.mkstemp(prefix="ltrrie-filament-", suffix=".log")
        ours, theirs = socket.socketpair()
        with ours, theirs, os.fdopen(fd, "wb") as log:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "ltrrie.stages.render.filament", str(theirs.fileno()), str(W), str(H)],
                pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
            self._conn = Connection(os.dup(ours.fileno()))
        self._size = (W, H)
        return self._ask(("scene", self._parts), self.start_timeout_s, "ready")

    def _stop(self) -> None:
        if self._proc is not None:
            with contextlib.suppress(OSError, EOFError, ValueError):
                self._conn.send(("close",))
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=5)
            self._conn.close()
        self._proc = self._conn = None
        self._size = None
        if self._log:
            with contextlib.suppress(OSError):
                os.unlink(self._log)
            self._log = None

    def _log_tail(self, n: int = 1500) -> str:
        """The end of what the engine printed (Filament, open3d, the Vulkan driver), for an error message."""
        try:
            text = Path(self._log).read_text(errors="replace").strip()
        except (OSError, TypeError):
            return ""
        return f"; the engine printed: ...{text[-n:]}" if text else ""

    def _ask(self, msg, timeout: float, expect: str) -> tuple[Optional[tuple], Optional[str]]:
        """Send one request and wait for its answer: (the answer, None) when it is ``expect``ed; (None, why not) when
        the engine gave none in time or died (it is then killed and gone, the end of its log kept in
        ``_last_log``); an engine that answered an error is stopped and the error raised."""
        try:
            self._conn.send(msg)
            if self._conn.poll(timeout):
                answer = self._conn.recv()
                if answer[0] == expect:
                    return answer, None
                why = f"filament renderer failed: {answer[1]}{self._log_tail()}"
                self._stop()
                raise RuntimeError(why)  # the engine itself failed (no Vulkan/EGL driver, say): no point in retrying
        except (OSError, EOFError):
            pass
        dead = self._proc.poll()
        self._proc.kill()
        self._last_log = self._log_tail()
        self._stop()
        return None, f"gave no answer in {timeout:g} s" if dead is None else f"died (exit code {dead})"

    def render(self, intrinsics: dict, camera_to_world) -> RenderResult:
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        K = K_matrix(intrinsics)
        extrinsic = np.linalg.inv(np.asarray(camera_to_world, dtype=np.float64))  # world -> camera (OpenCV axes)
        for attempt in range(self.attempts):
            why = None
            if self._proc is None or self._size != (W, H) or self._proc.poll() is not None:
                _, why = self._start(W, H)
            if why is None:
                answer, why = self._ask(("render", K, extrinsic), self.timeout_s, "ok")
            if why is None:
                break
            self.restarts += 1
            if attempt + 1 < self.attempts:
                print(f"filament renderer {why}: starting a fresh engine ({attempt + 2} of {self.attempts})",
                      file=sys.stderr)
        else:
            raise FilamentTimeout(f"filament renderer {why} ({self.attempts} engines tried): is mesa's Vulkan "
                                  f"driver (llvmpipe) working here?{self._last_log}")
        _, raw, depth = answer
        rgb = _OUTPUT_LUT[raw]
        miss = ~np.isfinite(depth)
        depth[miss] = 0.0
        rgb[miss] = 0
        return RenderResult(rgb=rgb, depth=depth, instances=None, no_hit_pixels=int(miss.sum()))

    def close(self) -> None:
        self._stop()

    def __del__(self):  # pragma: no cover - interpreter shutdown
        try:
            self._stop()
        except Exception:
            pass


def _parts(loaded) -> list[dict]:
    """The scene as plain arrays, one part per texture (unshared corners carry the uvs) and one for the untextured
    faces (vertex or face colours, grey otherwise)."""
    m = loaded.color
    V = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int64)
    tex_of_face = (np.asarray(m.face_texture) if m.face_texture is not None and m.uv is not None
                   else np.full(len(F), -1))
    out = []
    for t in np.unique(tex_of_face):
        sel = np.flatnonzero(tex_of_face == t)
        corners = F[sel]
        part = {"name": f"part{int(t)}", "vertices": V[corners].reshape(-1, 3)}
        if 0 <= t < len(m.textures):
            part["uv"] = np.asarray(m.uv, dtype=np.float64)[corners].reshape(-1, 2)
            part["texture"] = _rgba(m.textures[t])
        else:
            if m.vertex_colors is not None:
                c = np.asarray(m.vertex_colors)[:, :3][corners].reshape(-1, 3) / 255.0
            elif m.face_colors is not None:
                c = np.repeat(np.asarray(m.face_colors)[sel, :3], 3, axis=0) / 255.0
            else:
                c = np.full((3 * len(sel), 3), 128 / 255.0)
            part["colors"] = _UNLIT_SCALE * srgb_to_linear(c)
        out.append(part)
    return out


def _split_large(part: dict, max_edge: float, levels: int = 8) -> dict:
    """``part`` with every triangle whose longest edge is over ``max_edge`` split in four at its edges' midpoints,
    up to ``levels`` times; the corners' uvs and colours are interpolated (exact: both are linear across a
    triangle), so the picture is the same and only the triangles are smaller. On 2 loaded cores a plain box house
    (walls and floors of 2 triangles) gave frames of 5-66 s, or none in 90 s, in 18 of 125 fresh engines; split, it
    gave none over 5 s in 80."""
    if max_edge <= 0:
        return part
    keys = [k for k in ("vertices", "uv", "colors") if k in part]
    tri = {k: np.asarray(part[k], dtype=np.float64).reshape(-1, 3, np.shape(part[k])[-1]) for k in keys}
    for _ in range(levels):
        v = tri["vertices"]
        longest = np.linalg.norm(v - np.roll(v, -1, axis=1), axis=2).max(axis=1)
        big = longest > max_edge
        if not big.any():
            break
        for k in keys:
            t = tri[k][big]
            a, b, c = t[:, 0], t[:, 1], t[:, 2]
            ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
            four = np.stack([np.stack(x, axis=1) for x in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))],
                            axis=1).reshape(-1, 3, t.shape[-1])
            tri[k] = np.concatenate([tri[k][~big], four])
    return {**part, **{k: tri[k].reshape(-1, tri[k].shape[-1]) for k in keys}}


def _serve(fd: int, W: int, H: int) -> None:  # pragma: no cover - runs in the child process
    """The child (``python -m ltrrie.stages.render.filament FD W H``, its output to a log): build the renderer and the
    scene, say ready, then answer render requests on the connection ``fd`` until told to close."""
    _die_with_parent()
    conn = Connection(fd)
    renderer = None
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "close":
            return
        try:
            if msg[0] == "scene":
                import open3d.visualization.rendering as rendering

                renderer = rendering.OffscreenRenderer(W, H)
                renderer.scene.set_background([0.0, 0.0, 0.0, 1.0])
                renderer.scene.view.set_post_processing(False)
                for part in msg[1]:
                    renderer.scene.add_geometry(part["name"], *_geometry(part, rendering))
                conn.send(("ready",))
                continue
            _, K, extrinsic = msg
            renderer.setup_camera(K, extrinsic, W, H)
            raw = np.asarray(renderer.render_to_image())[..., :3].copy()
            depth = np.asarray(renderer.render_to_depth_image(z_in_view_space=True)).astype(np.float32)
            conn.send(("ok", raw, depth))
        except Exception as e:
            conn.send(("error", f"{type(e).__name__}: {e}"))


def _die_with_parent() -> None:  # pragma: no cover - runs in the child process
    """Linux: the kernel kills this process when its parent dies, so an engine hung in a frame is never left behind
    by a parent that was killed."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before that took effect
        os._exit(1)


def _geometry(part: dict, rendering):
    """A legacy open3d mesh and its unlit material for one part."""
    import open3d as o3d

    n = len(part["vertices"])
    g = o3d.geometry.TriangleMesh()
    g.vertices = o3d.utility.Vector3dVector(part["vertices"])
    g.triangles = o3d.utility.Vector3iVector(np.arange(n, dtype=np.int32).reshape(-1, 3))
    mat = rendering.MaterialRecord()
    mat.shader = "defaultUnlit"
    if "texture" in part:
        g.triangle_uvs = o3d.utility.Vector2dVector(part["uv"])  # open3d takes GL-style uv (v up), as TexturedMesh
        g.triangle_material_ids = o3d.utility.IntVector(np.zeros(n // 3, dtype=np.int32))
        mat.albedo_img = o3d.geometry.Image(part["texture"])
    else:
        g.vertex_colors = o3d.utility.Vector3dVector(part["colors"])
    return g, mat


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


if __name__ == "__main__":  # pragma: no cover - the engine's child process
    _serve(int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]))
