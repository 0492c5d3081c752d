"""The PNG row filters of :mod:`ltrrie.core.png`, compiled (numba, cached on disk). Each row is read through
shifted views of the raw bytes (left, up, upper-left) indexed by the loop variable alone, so the loops carry no
negative-index checks and vectorise: Paeth on a 640x480 uint16 view is about 0.5 ms (more than twice that written
with offsets).

Beside the filter of raw bytes (:func:`filter_rows`), the two view images' whole encoders up to the deflate, each one
pass over the view with no image-sized temporaries: depth metres -> the stored millimetres and their filtered
big-endian rows (:func:`depth_mm_rows`), instance ids -> the stored uint16 ids and their filtered rows
(:func:`ids_u16_rows`). Each row's big-endian bytes are made in a row buffer and filtered by the same row filter as
:func:`filter_rows`, so the bytes are the same as the numpy conversion followed by :func:`filter_rows`."""
from __future__ import annotations

import numpy as np
from numba import njit

from ltrrie.core._depth_kernel import millimetres


@njit(cache=True, nogil=True, inline="always")
def _filter_row(cur, prev, o, bpp, kind, first):  # pragma: no cover - compiled
    """``o`` = filter-type byte ``kind`` then ``cur`` (one row's bytes) filtered with PNG filter ``kind`` (2 Up,
    4 Paeth) against ``prev``, the row above (not read when ``first``: the row above the first is 0, as are the
    bytes left of the first pixel, as the PNG spec says)."""
    rb = cur.shape[0]
    o[0] = kind
    if first:
        if kind == 2:  # Up with a zero row above: the bytes themselves
            for i in range(rb):
                o[1 + i] = cur[i]
        else:  # Paeth with a zero row above predicts the left byte (Sub)
            for i in range(bpp):
                o[1 + i] = cur[i]
            left, here, dst = cur[:rb - bpp], cur[bpp:], o[1 + bpp:]
            for i in range(rb - bpp):
                dst[i] = here[i] - left[i]
        return
    if kind == 2:
        dst = o[1:]
        for i in range(rb):
            dst[i] = cur[i] - prev[i]
        return
    for i in range(bpp):  # no left or upper-left byte: Paeth predicts the byte above
        o[1 + i] = cur[i] - prev[i]
    left, up, upleft, here, dst = cur[:rb - bpp], prev[bpp:], prev[:rb - bpp], cur[bpp:], o[1 + bpp:]
    # in int16 (every value fits: the differences of bytes lie in -510..510), each result cast back to int16, as
    # numba would otherwise widen the arithmetic to int64: twice as many lanes a vector (0.53 ms a 640x480 uint16
    # view against 0.7-0.9 ms in int32, the same bytes)
    for i in range(rb - bpp):
        a = np.int16(left[i])
        b = np.int16(up[i])
        c = np.int16(upleft[i])
        pa = np.int16(b - c)  # |p - a| with p = a + b - c
        pb = np.int16(a - c)  # |p - b|
        pc = np.int16(pa + pb)  # |p - c|
        pa = np.int16(abs(pa))
        pb = np.int16(abs(pb))
        pc = np.int16(abs(pc))
        pred = b if pb <= pc else c
        pred = a if (pa <= pb) & (pa <= pc) else pred
        dst[i] = np.uint8(here[i] - np.uint8(pred))


@njit(cache=True, nogil=True)
def filter_rows(raw, bpp, kind, out):  # pragma: no cover - compiled
    """``out`` (H, RB + 1) = each row of ``raw`` ((H, RB) uint8, C order) filtered with PNG filter ``kind`` (2 Up,
    4 Paeth) after its filter-type byte; ``bpp``: bytes per pixel."""
    for y in range(raw.shape[0]):
        _filter_row(raw[y], raw[y - 1] if y > 0 else raw[y], out[y], bpp, kind, y == 0)
    return out


@njit(cache=True, nogil=True)
def depth_mm_rows(depth, scale, kind, mm, out):  # pragma: no cover - compiled
    """``mm`` (uint16, depth's shape) = each depth's :func:`ltrrie.core._depth_kernel.millimetres`; ``out``
    (H, 2W + 1) = the rows of ``mm`` as big-endian bytes filtered with ``kind``. ``depth``: (H, W) float32 or
    float64, C order."""
    h, w = depth.shape
    rows = np.empty((2, 2 * w), np.uint8)  # this row's and the one above's big-endian bytes, in turn
    for y in range(h):
        cur = rows[y & 1]
        d = depth[y]
        m = mm[y]
        for x in range(w):
            q = millimetres(d[x], scale)
            m[x] = q
            cur[2 * x] = np.uint8(q >> 8)
            cur[2 * x + 1] = np.uint8(q & 255)
        _filter_row(cur, rows[(y + 1) & 1], out[y], 2, kind, y == 0)
    return out


@njit(cache=True, nogil=True)
def ids_u16_rows(ids, kind, stored, out):  # pragma: no cover - compiled
    """``stored`` (uint16, ids' shape) = the ids; ``out`` (H, 2W + 1) = the rows of ``stored`` as big-endian bytes
    filtered with ``kind``. Returns the ids' (min, max): ``stored`` and ``out`` hold them only when both lie in
    0..65535. ``ids``: (H, W) of an integer type, C order."""
    h, w = ids.shape
    rows = np.empty((2, 2 * w), np.uint8)
    lo = np.int64(ids[0, 0]) if ids.size else np.int64(0)
    hi = lo
    for y in range(h):
        cur = rows[y & 1]
        src = ids[y]
        s = stored[y]
        for x in range(w):
            v = np.int64(src[x])
            lo = min(lo, v)
            hi = max(hi, v)
            q = np.uint16(v & 0xFFFF)
            s[x] = q
            cur[2 * x] = np.uint8(q >> 8)
            cur[2 * x + 1] = np.uint8(q & 255)
        _filter_row(cur, rows[(y + 1) & 1], out[y], 2, kind, y == 0)
    return lo, hi
