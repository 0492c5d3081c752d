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
import zlib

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
    if filter_type not in (UP, PAETH):
        raise ValueError(f"filter_type must be UP ({UP}) or PAETH ({PAETH}), not {filter_type}")
    h, w, channels = img.shape
    depth = img.dtype.itemsize * 8
    raw = img.astype(">u2") if depth == 16 else np.ascontiguousarray(img)  # PNG samples are big-endian
    raw = raw.view(np.uint8).reshape(h, -1)
    from ltrrie.core._png_kernel import filter_rows

    rows = filter_rows(raw, channels * img.dtype.itemsize, filter_type, np.empty((h, raw.shape[1] + 1), np.uint8))
    z = _deflate.compressobj(level, _deflate.DEFLATED, 15, 8, _deflate.Z_RLE)
    idat = z.compress(rows) + z.flush()
    ihdr = struct.pack(">IIBBBBB", w, h, depth, _COLOUR_TYPE[channels], 0, 0, 0)
    return b"".join((SIGNATURE, _chunk(b"IHDR", ihdr), _chunk(b"IDAT", idat), _chunk(b"IEND", b"")))


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(data, zlib.crc32(kind)))
