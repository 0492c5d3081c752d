"""The PNG row filters of :mod:`ltrrie.core.png`, compiled (numba, cached on disk). Each row is read through
shifted views of the raw bytes (left, up, upper-left) indexed by the loop variable alone, so the loops carry no
negative-index checks and vectorise: Paeth on a 640x480 uint16 view is about 0.2 ms (0.7 ms written with offsets)."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def filter_rows(raw, bpp, kind, out):  # pragma: no cover - compiled
    """``out`` (H, RB + 1) = each row of ``raw`` ((H, RB) uint8, C order) filtered with PNG filter ``kind`` (2 Up,
    4 Paeth) after its filter-type byte; ``bpp``: bytes per pixel. The row above the first and the bytes left of
    the first pixel are 0, as the PNG spec says."""
    h, rb = raw.shape
    for y in range(h):
        cur = raw[y]
        o = out[y]
        o[0] = kind
        if y == 0:
            if kind == 2:  # Up with a zero row above: the bytes themselves
                for i in range(rb):
                    o[1 + i] = cur[i]
            else:  # Paeth with a zero row above predicts the left byte (Sub)
                for i in range(bpp):
                    o[1 + i] = cur[i]
                left, here, dst = cur[:rb - bpp], cur[bpp:], o[1 + bpp:]
                for i in range(rb - bpp):
                    dst[i] = here[i] - left[i]
            continue
        prev = raw[y - 1]
        if kind == 2:
            dst = o[1:]
            for i in range(rb):
                dst[i] = cur[i] - prev[i]
            continue
        for i in range(bpp):  # no left or upper-left byte: Paeth predicts the byte above
            o[1 + i] = cur[i] - prev[i]
        left, up, upleft, here, dst = cur[:rb - bpp], prev[bpp:], prev[:rb - bpp], cur[bpp:], o[1 + bpp:]
        for i in range(rb - bpp):
            a = np.int32(left[i])
            b = np.int32(up[i])
            c = np.int32(upleft[i])
            pa = b - c  # |p - a| with p = a + b - c
            pb = a - c  # |p - b|
            pc = pa + pb  # |p - c|
            pa = max(pa, -pa)
            pb = max(pb, -pb)
            pc = max(pc, -pc)
            pred = a if (pa <= pb) & (pa <= pc) else (b if pb <= pc else c)
            dst[i] = np.uint8((np.int32(here[i]) - pred) & 255)
    return out
