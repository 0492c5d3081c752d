"""The compiled cube-map lookup of the ``skybox`` renderer (numba, parallel over image rows, cached on disk).

One pass per view: per pixel the ray through the pixel centre, turned into the panorama frame by one 3x3 matrix
(panorama-from-camera), the face whose look axis is nearest (the ray's largest component; on a tie x before y
before z), the texel coordinate u = N/2 (c_x / c_z + 1) - 0.5, v = N/2 (c_y / c_z + 1) - 0.5 in that face's axes,
clamped inside the face (no seamless cube maps: a face never samples its neighbour), and one bilinear sample,
rounded to the nearest grey level. :func:`ltrrie.stages.render.skybox_lookup.lookup_numpy` is the same formula in
plain numpy.
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit, prange  # noqa: E402


@njit(parallel=True, cache=True, nogil=True, error_model="numpy",
      fastmath={"nsz", "arcp", "contract", "afn", "reassoc"})
def cube_lookup(faces, M, fx, fy, cx, cy, axes, face_of, out):  # pragma: no cover - compiled
    """Colours (H, W, C) uint8 into ``out`` from ``faces`` (6, N, N, C) uint8.

    ``M`` (3, 3) float64: panorama-frame direction of a camera-frame ray (R_pose^T R_camera_to_world).
    ``fx, fy, cx, cy``: the view's intrinsics (pixel centres at +0.5). ``axes`` (6, 3, 3): per face the rows
    look, image right, image down in the panorama frame; ``face_of`` (6,): the face looking along +x, -x, +y, -y,
    +z, -z."""
    H, W, C = out.shape[0], out.shape[1], out.shape[2]
    N = faces.shape[1]
    half = 0.5 * N
    top = N - 1.0
    flat = faces.reshape(-1)
    for r in prange(H):
        y = (r + 0.5 - cy) / fy
        b0 = M[0, 1] * y + M[0, 2]
        b1 = M[1, 1] * y + M[1, 2]
        b2 = M[2, 1] * y + M[2, 2]
        for c in range(W):
            x = (c + 0.5 - cx) / fx
            d0 = M[0, 0] * x + b0
            d1 = M[1, 0] * x + b1
            d2 = M[2, 0] * x + b2
            a0, a1, a2 = abs(d0), abs(d1), abs(d2)
            if a0 >= a1 and a0 >= a2:
                f = face_of[0] if d0 >= 0 else face_of[1]
                rz = a0
            elif a1 >= a2:
                f = face_of[2] if d1 >= 0 else face_of[3]
                rz = a1
            else:
                f = face_of[4] if d2 >= 0 else face_of[5]
                rz = a2
            rx = axes[f, 1, 0] * d0 + axes[f, 1, 1] * d1 + axes[f, 1, 2] * d2
            ry = axes[f, 2, 0] * d0 + axes[f, 2, 1] * d1 + axes[f, 2, 2] * d2
            s = half / rz
            u = min(max(rx * s + (half - 0.5), 0.0), top)
            v = min(max(ry * s + (half - 0.5), 0.0), top)
            u0 = int(u)  # u, v >= 0: truncation is the floor
            v0 = int(v)
            au = u - u0
            av = v - v0
            du = np.uintp(C if u0 + 1 < N else 0)
            dv = np.uintp(N * C if v0 + 1 < N else 0)
            p00 = np.uintp(((f * N + v0) * N + u0) * C)  # unsigned: no negative-index wraparound test per load
            w00 = (1.0 - au) * (1.0 - av)
            w01 = au * (1.0 - av)
            w10 = (1.0 - au) * av
            w11 = au * av
            for k in range(C):
                p = p00 + np.uintp(k)
                val = (w00 * flat[p] + w01 * flat[p + du] + w10 * flat[p + dv] + w11 * flat[p + dv + du] + 0.5)
                out[r, c, k] = np.uint8(min(val, 255.0))
    return out


def set_threads(n: int) -> None:
    """Threads of the kernel for the calling thread: n, or every core numba knows for 0."""
    top = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(top if n <= 0 else min(int(n), top))


ROW_CHUNK = 16  # rows a thread takes at a time: on a busy machine a thread that falls behind leaves rows to the others


def row_chunks():
    """Dynamic scheduling of the kernel's rows in chunks of ``ROW_CHUNK`` (numba's default splits the rows into one
    static block per thread, which waits for the slowest thread when other processes share the cores)."""
    return numba.parallel_chunksize(ROW_CHUNK)
