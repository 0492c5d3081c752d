"""The PNG writer of the view files (depth millimetres, instance ids): a plain PNG (IHDR, one IDAT, IEND; 8- or
16-bit, grey or RGB, no interlace) with one fixed row filter per kind of image and zlib level 1 with the RLE
strategy, the format OpenCV wrote for them before (``IMWRITE_PNG_FILTER`` + ``IMWRITE_PNG_STRATEGY_RLE``).

Why not ``cv2.imencode``: on a 640x480 view it spends most of its time outside the format (libpng's row loop and
zlib's longest-match search): the filter here is one compiled pass (numba), and the deflate is zlib-ng's
(``zlib-ng`` on PyPI, a drop-in zlib with a faster RLE and level 1) where it is installed, else Python's own zlib
with the same level and strategy. Depth 1.6 -> 0.4 ms and ids 1.0 -> 0.2 ms a view on the demo homes (``ltrrie
bench scene``'s ``encode`` measures it against libpng's adaptive filter on the build's own views). The pixels are
the same; the bytes are not libpng's (another deflate stream of the same data, one IDAT chunk instead of 8 KiB
ones), which every PNG reader reads: the tests decode them with OpenCV (libpng) and Pillow.
"""
from __future__ import annotations

import struct
import threading
import zlib
from typing import Optional

import numpy as np

try:  # a faster zlib with the same API and the same stream format
    from zlib_ng import zlib_ng as _deflate
except ImportError:  # pragma: no cover - zlib-ng not installed: the standard library's zlib, same settings
    _deflate = zlib

UP, PAETH = 2, 4  # PNG filter types (PNG spec 9.2); the only two the view files use
SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPE = {1: 0, 3: 2}  # channels -> PNG colour type: greyscale, truecolour (RGB)


def encode_png(img: np.ndarray, filter_type: int = PAETH, level: int = 1) -> bytes:
    """(H, W) or (H, W, 1|3) uint8 or uint16 image (channels in R, G, B order) -> PNG bytes, every row filtered with
    ``filter_type`` (``UP`` or ``PAETH``), deflated at ``level`` with the RLE strategy."""
    img = np.asarray(img)
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"PNG images are uint8 or uint16, not {img.dtype}")
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or img.shape[2] not in _COLOUR_TYPE or 0 in img.shape[:2]:
        raise ValueError(f"a PNG image is (H, W), (H, W, 1) or (H, W, 3) and not empty, not {img.shape}")
    _check_filter(filter_type)
    h, w, channels = img.shape
    depth = img.dtype.itemsize * 8
    raw = img.astype(">u2") if depth == 16 else np.ascontiguousarray(img)  # PNG samples are big-endian
    raw = raw.view(np.uint8).reshape(h, -1)
    from ltrrie.core._png_kernel import filter_rows

    rows = filter_rows(raw, channels * img.dtype.itemsize, filter_type, _row_buffer(h, raw.shape[1] + 1))
    return png_from_rows(rows, w, h, depth, channels, level)


def encode_depth_mm(depth_m: np.ndarray, scale: float, filter_type: int = PAETH) -> tuple[bytes, np.ndarray]:
    """(H, W) float32/float64 metres -> (the 16-bit grey PNG of the millimetres, the millimetres): rint(depth *
    ``scale``) as uint16, 0 where negative, beyond 65535 or not finite, in one compiled pass with the row filter;
    the same bytes as ``encode_png`` of those millimetres."""
    d = np.ascontiguousarray(depth_m)
    if d.ndim != 2 or d.dtype not in (np.float32, np.float64) or 0 in d.shape:
        raise ValueError(f"depth in metres is a non-empty (H, W) float32 or float64 array, not {d.shape} {d.dtype}")
    from ltrrie.core._png_kernel import depth_mm_rows

    h, w = d.shape
    mm = np.empty((h, w), np.uint16)
    rows = depth_mm_rows(d, float(scale), _check_filter(filter_type), mm, _row_buffer(h, 2 * w + 1))
    return png_from_rows(rows, w, h, 16, 1), mm


def encode_ids_u16(ids: np.ndarray, filter_type: int = UP) -> tuple[Optional[bytes], Optional[np.ndarray], int, int]:
    """(H, W) integer ids -> (the 16-bit grey PNG of them, them as uint16, their min, their max) in one compiled
    pass with the row filter, when every id lies in 0..65535 (the same bytes as ``encode_png`` of the uint16
    array); else (min, max) alone is meaningful and the first two are None."""
    a = np.ascontiguousarray(ids)
    if a.ndim != 2 or a.dtype.kind not in "iu" or 0 in a.shape:
        raise ValueError(f"ids are a non-empty (H, W) integer array, not {a.shape} {a.dtype}")
    from ltrrie.core._png_kernel import ids_u16_rows

    h, w = a.shape
    stored = np.empty((h, w), np.uint16)
    rows = _row_buffer(h, 2 * w + 1)
    lo, hi = ids_u16_rows(a, _check_filter(filter_type), stored, rows)
    if lo < 0 or hi > 0xFFFF:
        return None, None, int(lo), int(hi)
    return png_from_rows(rows, w, h, 16, 1), stored, int(lo), int(hi)


def png_from_rows(rows: np.ndarray, w: int, h: int, bit_depth: int, channels: int, level: int = 1) -> bytes:
    """The PNG file of ``rows`` ((H, 1 + row bytes) uint8: each row's filter-type byte, then its filtered bytes),
    deflated at ``level`` with the RLE strategy into one IDAT."""
    z = _deflate.compressobj(level, _deflate.DEFLATED, 15, 8, _deflate.Z_RLE)
    idat = z.compress(rows) + z.flush()
    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, _COLOUR_TYPE[channels], 0, 0, 0)
    return b"".join((SIGNATURE, _chunk(b"IHDR", ihdr), _chunk(b"IDAT", idat), _chunk(b"IEND", b"")))


def _check_filter(filter_type: int) -> int:
    if filter_type not in (UP, PAETH):
        raise ValueError(f"filter_type must be UP ({UP}) or PAETH ({PAETH}), not {filter_type}")
    return filter_type


_rows = threading.local()  # each thread's buffer of filtered rows (deflated into bytes before it is used again)


def _row_buffer(h: int, row_bytes: int) -> np.ndarray:
    """An (h, row_bytes) uint8 buffer of this thread's, reused from one image to the next (its contents are
    deflated into new bytes before the thread asks again), so an encode makes no image-sized temporary."""
    buf = getattr(_rows, "buf", None)
    if buf is None or buf.size < h * row_bytes:
        buf = _rows.buf = np.empty(h * row_bytes, np.uint8)
    return buf[:h * row_bytes].reshape(h, row_bytes)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))
