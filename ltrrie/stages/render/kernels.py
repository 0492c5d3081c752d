"""Compiled per-pixel kernels of the raycast renderer (numba, parallel over image rows, cached on disk).

One pass per view and output replaces a dozen numpy passes: the pinhole rays; RGB and depth (per hit pixel the
face's texture coordinate, interpolated from its corners with the hit's barycentrics, wrapped (the texture's glTF
sampler modes per axis: REPEAT, CLAMP_TO_EDGE or MIRRORED_REPEAT), then a
bilinear texel of the mip level that fits the pixel's footprint, or the face's vertex / flat colour); ids (the
nearest texel of level 0, or the face's label). Texture coordinates are in texel units with texel centres
at integers (x = u * W - 0.5, y = (1 - v) * H - 0.5, row 0 the top of the image, see
:class:`ltrrie.stages.render.textures.TextureAtlas`). A missed pixel (``t_hit`` infinite) gets depth 0, the background
colour and id 0. The compiled code is cached next to this file (or in numba's user cache when that is read-only), so
only the first process on a machine pays the compile (a few seconds).
"""
from __future__ import annotations

import math
import os

# OpenMP threads that wait passively: spinning after a kernel would take the cores from the next view's ray cast
# (open3d's own TBB threads). Read when libgomp loads, so set before numba's OpenMP layer starts.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numba  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit, prange  # noqa: E402

# OpenMP first: thread-safe (two Python threads may render at once), and the TBB numba finds beside open3d is too
# old for it (it would warn and fall back anyway); numba's own workqueue last
numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]

# colour of a face without a texture: see ``shade_rgb``'s ``colour_mode``
GREY, FACE_COLOURS, VERTEX_COLOURS = 0, 1, 2


@njit(parallel=True, cache=True, nogil=True)
def pinhole_rays(fx, fy, cx, cy, T, out):  # pragma: no cover - compiled
    """Rays through the pixel centres (u + 0.5, v + 0.5) of an (H, W) image into ``out`` (H, W, 6) float32:
    origin = the camera centre, direction = R @ ((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1), i.e. camera-frame
    z = 1, so a hit distance is the depth. ``T``: camera-to-world 4x4 (OpenCV camera axes)."""
    H, W = out.shape[0], out.shape[1]
    for r in prange(H):
        yc = (r + 0.5 - cy) / fy
        for c in range(W):
            xc = (c + 0.5 - cx) / fx
            for k in range(3):
                out[r, c, k] = T[k, 3]
                out[r, c, 3 + k] = T[k, 0] * xc + T[k, 1] * yc + T[k, 2]
    return out


@njit(inline="always")
def _texel_xy(faces, f, b1, b2):
    """The hit's texel coordinate (level 0) from face f's record (x0, x1 - x0, x2 - x0, y0, y1 - y0, y2 - y0, ...)
    and its barycentrics."""
    return (faces[f, 0] + faces[f, 1] * b1 + faces[f, 2] * b2,
            faces[f, 3] + faces[f, 4] * b1 + faces[f, 5] * b2)


# wrap modes: compile-time constants here
from ltrrie.sources.base import WRAP_CLAMP as CLAMP, WRAP_MIRROR as MIRROR, WRAP_REPEAT as REPEAT  # noqa: E402


@njit(inline="always")
def _wrap(i, n, mode):
    """A texel index wrapped into 0..n-1."""
    if 0 <= i < n:  # the common case: no integer division
        return i
    if mode == CLAMP:
        return 0 if i < 0 else n - 1
    if mode == MIRROR:
        m = i % (2 * n)  # numba follows Python: the result has the sign of the divisor
        return m if m < n else 2 * n - 1 - m
    return i % n


@njit(inline="always")
def _wrap_coord(x, fn, mode):
    """A texel coordinate (centres at integers) on an axis of fn texels, for bilinear sampling: REPEAT maps it into
    [0, fn) (the right neighbour of the last texel is the first); CLAMP and MIRROR into [0, fn - 1] (the last
    texel's right neighbour is itself)."""
    if mode == REPEAT:
        if x < 0 or x >= fn:
            x -= fn * math.floor(x / fn)
        return x
    if mode == MIRROR and (x < -0.5 or x >= fn - 0.5):
        p = x + 0.5
        p -= 2.0 * fn * math.floor(p / (2.0 * fn))
        if p >= fn:
            p = 2.0 * fn - p
        x = p - 0.5
    return min(max(x, 0.0), fn - 1.0)


# fast-math without the no-NaN / no-infinity assumptions: a missed pixel is an infinite hit distance
FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}


@njit(parallel=True, cache=True, nogil=True, error_model="numpy", fastmath=FAST)
def shade_rgb(t_hit, prim, bary, normals, rays, faces, inv_f, texels, lvl_off, lvl_w, lvl_h, lvl_scale,
              n_levels, wrap_mode, colour_mode, face_colours, vc_table, background, out):  # pragma: no cover
    """RGB (H, W, 3) uint8 into ``out`` and depth in place (``t_hit`` (H, W), infinite -> 0, ``background``);
    returns the number of missed pixels.

    ``faces`` (F, 8) float32 per face, one record so that a new face costs one cache line: x0, x1 - x0, x2 - x0,
    y0, y1 - y0, y2 - y0 (texel units of level 0: the hit's texel coordinate), the texel density (texels per
    metre on the face) and the texture index (-1: none). Textured faces: the mip level is round(log2(texels per
    pixel)) with texels per pixel = density * depth * ``inv_f`` (1 / focal length in pixels), divided (where it
    exceeds 1) by the square root of |cos| between the hit's ``normals`` (H, W, 3) and the ray direction (``rays``
    (H, W, 6), the cast's input) (at most a factor 4), clamped to the texture's ``n_levels``; bilinear within that level, texel coordinates wrapped by
    ``wrap_mode[k]`` (u, v: REPEAT, CLAMP or MIRROR). Texture k level L is
    at ``lvl_off[k, L]`` in the flat uint8 ``texels``, (lvl_h, lvl_w, 3) row-major, its coordinate scale to level 0
    ``lvl_scale[k, L]``. Untextured faces: ``colour_mode`` GREY (128), FACE_COLOURS
    (``face_colours`` (F, 3) uint8) or VERTEX_COLOURS (``vc_table`` (F, 9) float32: c0, c1 - c0, c2 - c0)."""
    H, W = t_hit.shape[0], t_hit.shape[1]
    misses = 0
    for r in prange(H):
        for c in range(W):
            z = t_hit[r, c]
            if not math.isfinite(z):
                t_hit[r, c] = 0.0
                misses += 1
                for k in range(3):
                    out[r, c, k] = background[k]
                continue
            f = prim[r, c]
            b1 = bary[r, c, 0]
            b2 = bary[r, c, 1]
            t = np.int64(faces[f, 7])
            if t < 0:
                if colour_mode == VERTEX_COLOURS:
                    for k in range(3):
                        v = vc_table[f, k] + b1 * vc_table[f, 3 + k] + b2 * vc_table[f, 6 + k] + 0.5
                        out[r, c, k] = np.uint8(min(max(v, 0.0), 255.0))
                elif colour_mode == FACE_COLOURS:
                    for k in range(3):
                        out[r, c, k] = face_colours[f, k]
                else:
                    for k in range(3):
                        out[r, c, k] = 128
                continue
            x, y = _texel_xy(faces, f, b1, b2)
            footprint = faces[f, 6] * z * inv_f
            if footprint > 1.0:  # a surface seen at a slant: the footprint's geometric mean grows by 1/sqrt(cos)
                dx, dy, dz = rays[r, c, 3], rays[r, c, 4], rays[r, c, 5]
                cos = abs(normals[r, c, 0] * dx + normals[r, c, 1] * dy + normals[r, c, 2] * dz) \
                    / math.sqrt(dx * dx + dy * dy + dz * dz)
                footprint /= math.sqrt(max(cos, 0.0625))
            L = 0
            top = n_levels[t] - 1
            while footprint > 1.4142135 and L < top:  # level round(log2(footprint)), without a log per pixel
                footprint *= 0.5
                L += 1
            w, h = lvl_w[t, L], lvl_h[t, L]
            if L:
                sx, sy = lvl_scale[t, L, 0], lvl_scale[t, L, 1]
                x = (x + 0.5) * sx - 0.5
                y = (y + 0.5) * sy - 0.5
            mu, mv = wrap_mode[t, 0], wrap_mode[t, 1]
            x = _wrap_coord(x, np.float32(w), mu)
            y = _wrap_coord(y, np.float32(h), mv)
            fx0 = math.floor(x)
            fy0 = math.floor(y)
            ax = x - fx0
            ay = y - fy0
            x0 = min(max(np.int64(fx0), 0), w - 1)
            y0 = min(max(np.int64(fy0), 0), h - 1)
            x1 = x0 + 1 if x0 + 1 < w else (0 if mu == REPEAT else w - 1)
            y1 = y0 + 1 if y0 + 1 < h else (0 if mv == REPEAT else h - 1)
            base = lvl_off[t, L]
            p00 = base + (y0 * w + x0) * 3
            p10 = base + (y0 * w + x1) * 3
            p01 = base + (y1 * w + x0) * 3
            p11 = base + (y1 * w + x1) * 3
            w00 = (1.0 - ax) * (1.0 - ay)
            w10 = ax * (1.0 - ay)
            w01 = (1.0 - ax) * ay
            w11 = ax * ay
            for k in range(3):
                v = (w00 * texels[p00 + k] + w10 * texels[p10 + k] + w01 * texels[p01 + k]
                     + w11 * texels[p11 + k] + 0.5)
                out[r, c, k] = np.uint8(min(v, 255.0))
    return misses


@njit(parallel=True, cache=True, nogil=True, error_model="numpy")
def shade_ids(t_hit, prim, bary, face_value, faces, texels, tex_off, tex_w, tex_h, wrap_mode,
              out):  # pragma: no cover - compiled
    """Instance ids (H, W) int32 into ``out``: 0 where ``t_hit`` is infinite; else ``face_value[f]`` when >= 0
    (per-face labels, or a face inside one texel), else the nearest texel of the face's id texture at the pixel's
    uv (texel floor(u * W), floor((1 - v) * H), wrapped by ``wrap_mode``), 0 for a face without one. ``faces``: the per-face record
    of ``shade_rgb``; ``texels`` flat int32, texture k at ``tex_off[k]``, (tex_h[k], tex_w[k])."""
    H, W = t_hit.shape[0], t_hit.shape[1]
    for r in prange(H):
        for c in range(W):
            if not math.isfinite(t_hit[r, c]):
                out[r, c] = 0
                continue
            f = prim[r, c]
            v = face_value[f]
            if v >= 0:
                out[r, c] = v
                continue
            t = np.int64(faces[f, 7])
            if t < 0:
                out[r, c] = 0
                continue
            x, y = _texel_xy(faces, f, bary[r, c, 0], bary[r, c, 1])
            w, h = tex_w[t], tex_h[t]
            ix = _wrap(np.int64(math.floor(x + 0.5)), w, wrap_mode[t, 0])
            iy = _wrap(np.int64(math.floor(y + 0.5)), h, wrap_mode[t, 1])
            out[r, c] = texels[tex_off[t] + iy * w + ix]
    return out


def set_threads(n: int) -> None:
    """Threads of the kernels for the calling thread: n, or every core numba knows for 0."""
    top = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(top if n <= 0 else min(int(n), top))
