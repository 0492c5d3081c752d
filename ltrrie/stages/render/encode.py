"""Files of a rendered view, and reading them back.

- ``images/<view>.jpg``: RGB, JPEG.
- ``depth/<view>.png``: uint16 millimetres (z along the optical axis), 0 = no hit; depths beyond 65.535 m are 0.
- ``instances/<view>.png``: ids, 0 = none. ``uint16``: one 16-bit channel, used while every id fits (<= 65535).
  ``rgb24``: an 8-bit 3-channel PNG with id = R * 65536 + G * 256 + B (R, G, B as stored in the PNG, i.e. in RGB
  order), used when an id exceeds 65535. The view record's ``instances_encoding`` names the one used.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ltrrie.core.frames import DEPTH_SCALE_MM
from ltrrie.core.io import atomic_write_bytes

UINT16 = "uint16"
RGB24 = "rgb24"


def encode_jpeg(rgb: np.ndarray, quality: int = 95) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def _png(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:  # pragma: no cover
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def encode_depth(depth_m: np.ndarray) -> bytes:
    mm = np.rint(np.asarray(depth_m, dtype=np.float64) * DEPTH_SCALE_MM)
    mm[(mm > 65535) | ~np.isfinite(mm)] = 0
    return _png(mm.astype(np.uint16))


def encode_instances(ids: np.ndarray) -> tuple[bytes, str]:
    ids = np.asarray(ids)
    top = int(ids.max()) if ids.size else 0
    if top <= 0xFFFF:
        return _png(ids.astype(np.uint16)), UINT16
    if top > 0xFFFFFF or int(ids.min()) < 0:
        raise ValueError(f"instance ids outside 0..16777215 cannot be stored (max {top})")
    ids = ids.astype(np.uint32)
    bgr = np.stack([ids & 0xFF, (ids >> 8) & 0xFF, (ids >> 16) & 0xFF], axis=-1).astype(np.uint8)  # cv2 writes BGR
    return _png(bgr), RGB24


def read_depth(path) -> np.ndarray:
    import cv2

    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None:
        raise FileNotFoundError(path)
    return d.astype(np.float32) / DEPTH_SCALE_MM


def read_instances(path, encoding: str | None = UINT16) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(path)
    if (encoding or UINT16) == UINT16:
        return img.astype(np.int32)
    b, g, r = (img[..., k].astype(np.int32) for k in range(3))
    return (r << 16) | (g << 8) | b


def write_view_files(env_dir: Path, view_id: str, result, jpeg_quality: int = 95) -> dict:
    """Write the files of one rendered view; returns the view record's path fields (relative to ``env_dir``)."""
    from ltrrie.core import layout

    out = {"image": f"{layout.IMAGES_DIR}/{view_id}.jpg", "depth": f"{layout.DEPTH_DIR}/{view_id}.png",
           "instances": None, "instances_encoding": None}
    atomic_write_bytes(env_dir / out["image"], encode_jpeg(result.rgb, jpeg_quality))
    atomic_write_bytes(env_dir / out["depth"], encode_depth(result.depth))
    if result.instances is not None:
        data, enc = encode_instances(result.instances)
        out["instances"] = f"{layout.INSTANCES_DIR}/{view_id}.png"
        out["instances_encoding"] = enc
        atomic_write_bytes(env_dir / out["instances"], data)
    return out
