"""Compiled loops of the HM3D loader (numba, cached on disk; imported at their first use, so importing
:mod:`ltrrie.sources.hm3d` does not import numba).

Each replaces numpy passes over every face of the semantic mesh (a million on the large demo home) with one loop
and no (faces, samples) arrays, and computes the same numbers: the float32 texture-coordinate arithmetic of the
numpy code they stand for, corner 0 first, and :func:`ltrrie.sources.base.texel_index`'s texel (``floor(u * W)``,
``floor((1 - v) * H)`` in float32, numpy's int64 cast, whose out-of-range and nan values are INT64_MIN, then the
wrap mode). tests/test_hm3d_kernels.py checks them against the numpy code.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ltrrie.sources.base import WRAP_CLAMP, WRAP_MIRROR

_INT64_MIN = -(1 << 63)
_TWO63 = float(1 << 63)


@njit(inline="always")
def _wrap(i, n, mode):  # pragma: no cover - compiled
    """:func:`ltrrie.sources.base.wrap_index` of one texel index."""
    if mode == WRAP_CLAMP:
        return min(max(i, 0), n - 1)
    if mode == WRAP_MIRROR:
        m = i % (2 * n)
        return m if m < n else 2 * n - 1 - m
    return i % n


@njit(inline="always")
def _as_int64(x):  # pragma: no cover - compiled
    """numpy's float -> int64 cast of a floored value (x86: INT64_MIN where out of range or nan)."""
    return int(x) if -_TWO63 <= x < _TWO63 else _INT64_MIN


@njit(inline="always")
def _texel_id(ids_img, u, v, wrap_u, wrap_v):  # pragma: no cover - compiled
    """The id texel of float32 ``(u, v)``, as ``ids_img[texel_index(uv, H, W, (wrap_u, wrap_v))]``."""
    height, width = ids_img.shape
    col = _wrap(_as_int64(np.floor(u * np.float32(width))), width, wrap_u)
    row = _wrap(_as_int64(np.floor((np.float32(1.0) - v) * np.float32(height))), height, wrap_v)
    return ids_img[row, col]


@njit(cache=True, nogil=True)
def mixed_faces(faces, sel, us, vs, face_ids, w, ids_img, wrap_u, wrap_v, out):  # pragma: no cover - compiled
    """``out[i]``: face ``sel[i]`` shows, at one of its samples (barycentric weights ``w``, (K, 3) float32), an id
    > 0 other than its own ``face_ids[sel[i]]``: per sample ``u = w[k, 0] * us[a] + w[k, 1] * us[b] + w[k, 2] *
    us[c]`` in float32 (``np.einsum("kc,ncd->nkd", w, uv[f])``), likewise ``v``."""
    for i in range(sel.shape[0]):
        face = sel[i]
        a, b, c = faces[face, 0], faces[face, 1], faces[face, 2]
        own = face_ids[face]
        for k in range(w.shape[0]):
            u = w[k, 0] * us[a]
            u += w[k, 1] * us[b]
            u += w[k, 2] * us[c]
            v = w[k, 0] * vs[a]
            v += w[k, 1] * vs[b]
            v += w[k, 2] * vs[c]
            iid = _texel_id(ids_img, u, v, wrap_u, wrap_v)
            if iid > 0 and iid != own:
                out[i] = True
                break


@njit(cache=True, nogil=True)
def estimate_ids(faces, sel, us, vs, ids_img, wrap_u, wrap_v, out):  # pragma: no cover - compiled
    """``out[sel[i]]``: the id texel under face ``sel[i]``'s uv centroid ``((c0 + c1) + c2) / 3``; where that is 0,
    the first non-zero one at ``0.6 * c_k + 0.4 * centroid`` for k = 0, 1, 2 (float32 throughout, as
    :func:`ltrrie.sources.hm3d.estimate_face_ids` computed it with numpy)."""
    three, near, far = np.float32(3.0), np.float32(0.6), np.float32(0.4)
    for i in range(sel.shape[0]):
        face = sel[i]
        a, b, c = faces[face, 0], faces[face, 1], faces[face, 2]
        cu = (us[a] + us[b] + us[c]) / three
        cv = (vs[a] + vs[b] + vs[c]) / three
        iid = _texel_id(ids_img, cu, cv, wrap_u, wrap_v)
        for k in range(3):
            if iid != 0:
                break
            corner = faces[face, k]
            iid = _texel_id(ids_img, near * us[corner] + far * cu, near * vs[corner] + far * cv, wrap_u, wrap_v)
        out[face] = iid


@njit(cache=True, nogil=True)
def face_boxes(verts, faces, face_ids, lo, hi, seen, zero_signs):  # pragma: no cover - compiled
    """Per id > 0: ``lo[id]``, ``hi[id]`` the minimum and maximum of its faces' vertices (float32), ``seen[id]``.
    ``zero_signs[id, d]``: bit 1 where a +0.0, bit 2 where a -0.0 was among coordinate d's values (where both were
    and a bound is 0, numpy's bound might be the other zero)."""
    for i in range(faces.shape[0]):
        iid = face_ids[i]
        if iid <= 0:
            continue
        for j in range(3):
            p = faces[i, j]
            for d in range(3):
                x = verts[p, d]
                if x == 0:
                    zero_signs[iid, d] |= 2 if math.copysign(1.0, x) < 0 else 1
                if not seen[iid]:
                    lo[iid, d] = x
                    hi[iid, d] = x
                elif x < lo[iid, d]:
                    lo[iid, d] = x
                elif x > hi[iid, d]:
                    hi[iid, d] = x
            seen[iid] = True
