"""The one codec of a view's files: every writer (the renderer, robot ingestion, the synthetic fixtures) and every
reader (detectors, filters, preview, the exporters) goes through it.

- ``images/<view>.jpg``: RGB, JPEG (quality 95 unless asked otherwise).
- ``depth/<view>.png``: uint16 millimetres (z along the optical axis, :mod:`ltrrie.core.frames`), 0 = no hit; depths
  beyond 65.535 m (and negative or non-finite ones) are stored as 0.
- ``instances/<view>.png``: ids, 0 = none. ``uint16``: one 16-bit channel, used while every id fits (<= 65535).
  ``rgb24``: an 8-bit 3-channel PNG with id = R * 65536 + G * 256 + B (R, G, B as stored in the PNG, i.e. in RGB
  order), used when an id exceeds 65535. The view record's ``instances_encoding`` names the one used (a record
  without one is read as ``uint16``).

A file that is missing, unreadable or of the wrong kind is an :class:`~ltrrie.core.errors.InputError` naming it.

The writer keeps the depth and id arrays it has just written in a process-local memory (:data:`MEMO`, bounded in
bytes: ``$LTRRIE_VIEW_MEMO_MB``, default 512, the depth and ids of about 430 views of 640x480, or a tenth of the
process's address-space limit where one is set; 0 turns it off), and the readers return a copy of them while the
file still has the path, size, mtime and inode it was written with: when render, detect and filter run in one
worker, the detector and the filters get the arrays without decoding the PNGs again. Any other file is read from
disk as before; what is read is the same either way.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.frames import DEPTH_SCALE_MM
from ltrrie.core.io import atomic_write_bytes
from ltrrie.core.memo import FileMemo, stamp_of
from ltrrie.core.png import PAETH, UP, encode_depth_mm, encode_ids_u16, encode_png
from ltrrie.core.records import View

UINT16 = "uint16"
RGB24 = "rgb24"
ENCODINGS = (UINT16, RGB24)
MAX_INSTANCE_ID = 0xFFFFFF
JPEG_QUALITY = 95


# -- file names ----------------------------------------------------------------------------------------------------

def image_file(view_id: str) -> str:
    return f"{layout.IMAGES_DIR}/{view_id}.jpg"


def depth_file(view_id: str) -> str:
    return f"{layout.DEPTH_DIR}/{view_id}.png"


def instances_file(view_id: str) -> str:
    return f"{layout.INSTANCES_DIR}/{view_id}.png"


# -- encoding ------------------------------------------------------------------------------------------------------

def encode_jpeg(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """(H, W, 3) uint8 RGB -> JPEG bytes."""
    import cv2

    bgr = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR)  # = rgb[..., ::-1], faster
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


# PNG row filter per kind of image (:mod:`ltrrie.core.png`: zlib level 1, RLE): one fixed filter instead of libpng's
# adaptive choice per row (which tries all five filters on every row). Depth (smooth surfaces): Paeth; ids (flat
# regions): Up. On the demo homes' views both are as small as or smaller than the adaptive filter at level 1, in a
# fraction of the time (`ltrrie bench scene`'s `encode` measures it); the pixels are the same either way.
DEPTH_PNG, IDS_PNG = PAETH, UP


def depth_mm(depth_m: np.ndarray) -> np.ndarray:
    """Depth in metres -> the stored uint16 millimetres (rounded; negative, beyond 65.535 m or not finite: 0)."""
    d = np.asarray(depth_m)
    if d.dtype in (np.float32, np.float64) and d.size:
        from ltrrie.core._depth_kernel import depth_to_mm

        return depth_to_mm(np.ascontiguousarray(d), DEPTH_SCALE_MM, np.empty(d.shape, np.uint16))
    mm = np.rint(np.asarray(d, dtype=np.float64) * DEPTH_SCALE_MM)  # other dtypes: the same formula in numpy
    mm[(mm < 0) | (mm > 65535) | ~np.isfinite(mm)] = 0
    return mm.astype(np.uint16)


def encode_depth(depth_m: np.ndarray) -> bytes:
    """(H, W) metres -> uint16 millimetre PNG bytes."""
    return _encode_depth(depth_m)[0]


def _encode_depth(depth_m: np.ndarray) -> tuple[bytes, np.ndarray]:
    """(PNG bytes, the millimetres :func:`read_depth_mm` gives back for them): float metres in one compiled pass
    (:func:`ltrrie.core.png.encode_depth_mm`), other dtypes through :func:`depth_mm`."""
    d = np.asarray(depth_m)
    if d.ndim == 2 and d.dtype in (np.float32, np.float64) and d.size:
        return encode_depth_mm(d, DEPTH_SCALE_MM, DEPTH_PNG)
    mm = depth_mm(d)
    return encode_png(mm, DEPTH_PNG), mm


def encode_instances(ids: np.ndarray) -> tuple[bytes, str]:
    """(H, W) instance ids -> (PNG bytes, encoding): ``uint16`` while every id fits, else ``rgb24``."""
    data, enc, _ = _encode_instances(ids)
    return data, enc


def _encode_instances(ids: np.ndarray) -> tuple[bytes, str, np.ndarray]:
    """(PNG bytes, encoding, the array :func:`read_instances` gives back for them). Integer ids go through one
    compiled pass (:func:`ltrrie.core.png.encode_ids_u16`: their range and, when they fit, the uint16 PNG)."""
    ids = np.asarray(ids)
    if ids.ndim == 2 and ids.dtype.kind in "iu" and ids.size:
        data, stored, low, top = encode_ids_u16(ids, IDS_PNG)
        if data is not None:
            return data, UINT16, stored
    else:
        top = int(ids.max()) if ids.size else 0
        low = int(ids.min()) if ids.size else 0
    if low < 0:
        raise ValueError(f"instance ids must not be negative (min {low})")
    if top <= 0xFFFF:
        stored = ids.astype(np.uint16)
        return encode_png(stored, IDS_PNG), UINT16, stored
    if top > MAX_INSTANCE_ID:
        raise ValueError(f"instance ids above {MAX_INSTANCE_ID} cannot be stored (max {top})")
    ids = ids.astype(np.uint32)
    rgb = np.stack([(ids >> 16) & 0xFF, (ids >> 8) & 0xFF, ids & 0xFF], axis=-1).astype(np.uint8)
    return encode_png(rgb, IDS_PNG), RGB24, ids.astype(np.int32)


@dataclass
class EncodedView:
    """A view's files as bytes, encoded and not yet written (:func:`encode_view_files`), with the arrays the view
    memory keeps for the depth and id files (what :func:`read_depth_mm` and :func:`read_instances` give back)."""

    view_id: str
    image: bytes
    depth: Optional[bytes] = None
    depth_mm: Optional[np.ndarray] = None
    instances: Optional[bytes] = None
    instances_encoding: Optional[str] = None
    instances_stored: Optional[np.ndarray] = None


def encode_view_files(view_id: str, rgb: Optional[np.ndarray] = None, depth: Optional[np.ndarray] = None,
                      instances: Optional[np.ndarray] = None, *, jpeg: Optional[bytes] = None,
                      jpeg_quality: int = JPEG_QUALITY) -> EncodedView:
    """The first half of :func:`write_view_files`: the view's files encoded (compiled code and the JPEG encoder,
    which release the GIL: a writer thread runs it beside another)."""
    if (rgb is None) == (jpeg is None):
        raise ValueError("a view's image needs exactly one of rgb and jpeg (both or neither given)")
    out = EncodedView(view_id, jpeg if jpeg is not None else encode_jpeg(rgb, jpeg_quality))
    if depth is not None:
        out.depth, out.depth_mm = _encode_depth(depth)
    if instances is not None:
        out.instances, out.instances_encoding, out.instances_stored = _encode_instances(instances)
    return out


def write_encoded(env_dir, enc: EncodedView, sync: bool = True) -> dict:
    """The second half of :func:`write_view_files`: the encoded files written under ``env_dir``, each atomically,
    and their depth and id arrays remembered; returns the view record's file fields."""
    env_dir = Path(env_dir)
    out = {"image": image_file(enc.view_id), "depth": None, "instances": None, "instances_encoding": None}
    atomic_write_bytes(env_dir / out["image"], enc.image, sync)
    if enc.depth is not None:
        out["depth"] = depth_file(enc.view_id)
        written = atomic_write_bytes(env_dir / out["depth"], enc.depth, sync)
        _remember(("depth",), env_dir / out["depth"], enc.depth_mm, written)
    if enc.instances is not None:
        out["instances"] = instances_file(enc.view_id)
        out["instances_encoding"] = enc.instances_encoding
        written = atomic_write_bytes(env_dir / out["instances"], enc.instances, sync)
        _remember(("instances", enc.instances_encoding), env_dir / out["instances"], enc.instances_stored, written)
    return out


def write_view_files(env_dir, view_id: str, rgb: Optional[np.ndarray] = None, depth: Optional[np.ndarray] = None,
                     instances: Optional[np.ndarray] = None, *, jpeg: Optional[bytes] = None,
                     jpeg_quality: int = JPEG_QUALITY, sync: bool = True) -> dict:
    """Write the files of one view under ``env_dir`` (each atomically): the image from ``rgb`` ((H, W, 3) uint8 RGB)
    or from ``jpeg`` bytes kept as they are, ``depth`` ((H, W) metres) and ``instances`` ((H, W) ids) where given.
    Returns the view record's fields ``image``, ``depth``, ``instances``, ``instances_encoding`` (paths relative to
    ``env_dir``; None for what was not written). ``sync=False``: the files are not fsynced one by one; the caller
    makes them durable with :func:`ltrrie.core.io.sync_files` before it records the view. Encoding and writing are
    its two halves, :func:`encode_view_files` and :func:`write_encoded`, for a writer that runs them apart."""
    enc = encode_view_files(view_id, rgb, depth, instances, jpeg=jpeg, jpeg_quality=jpeg_quality)
    return write_encoded(env_dir, enc, sync)


# -- the memory of what was just written (module docstring) ------------------------------------------------------

MEMO_MB_DEFAULT = 512
_memo: Optional[FileMemo] = None


def memo() -> FileMemo:
    """The process's memory of written depth and id arrays (made on first use, sized then)."""
    global _memo
    if _memo is None:
        _memo = FileMemo(max_bytes=_memo_bytes())
    return _memo


def _memo_bytes() -> int:
    try:
        mb = float(os.environ.get("LTRRIE_VIEW_MEMO_MB", MEMO_MB_DEFAULT))
    except ValueError:
        mb = MEMO_MB_DEFAULT
    limit = mb * 1024 * 1024
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            limit = min(limit, soft / 10)
    except (ImportError, OSError, ValueError):  # pragma: no cover - not Linux
        pass
    return max(0, int(limit))


def _remember(kind: tuple, path: Path, arr: np.ndarray, written: os.stat_result) -> None:
    """Keep ``arr`` as what ``path`` holds; ``written``: the file's stat as it was written (its memo stamp)."""
    m = memo()
    if m.max_bytes:
        arr.setflags(write=False)
        m.put(kind + (os.path.abspath(path),), [path], arr, arr.nbytes, stamp=stamp_of(path, written))


def _recall(kind: tuple, path) -> Optional[np.ndarray]:
    m = memo()
    if not m.max_bytes:
        return None
    arr = m.get(kind + (os.path.abspath(path),), [path])
    return None if arr is None else arr.copy()


# -- decoding ------------------------------------------------------------------------------------------------------

def _imread(path, flags: int) -> np.ndarray:
    import cv2

    path = Path(path)
    img = cv2.imread(str(path), flags) if path.is_file() else None
    if img is None:
        raise InputError(path, "image missing or unreadable")
    return img


def read_rgb(path) -> np.ndarray:
    """(H, W, 3) uint8, RGB order (any image file opencv reads; a grey one is expanded to three channels)."""
    import cv2

    return cv2.cvtColor(_imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def jpeg_bytes(path) -> bytes:
    """The image file's bytes when it is a JPEG, else the image re-encoded as one."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "image missing or unreadable")
    data = path.read_bytes()
    if data[:2] == b"\xff\xd8":
        return data
    return encode_jpeg(read_rgb(path))


def read_depth_mm(path) -> np.ndarray:
    """(H, W) uint16 millimetres as stored, 0 = no hit."""
    import cv2

    kept = _recall(("depth",), path)
    if kept is not None:
        return kept
    d = _imread(path, cv2.IMREAD_UNCHANGED)
    if d.ndim != 2 or d.dtype != np.uint16:
        raise InputError(path, f"depth image must be a single-channel uint16 PNG (millimetres), got "
                               f"{'x'.join(map(str, d.shape))} {d.dtype}")
    return d


def read_depth(path) -> np.ndarray:
    """(H, W) float32 metres along the optical axis, 0 = no hit."""
    return read_depth_mm(path).astype(np.float32) / DEPTH_SCALE_MM


def read_instances(path, encoding: Optional[str] = UINT16) -> np.ndarray:
    """(H, W) instance ids, 0 = none: for ``uint16`` the stored single-channel array (uint16, or uint8 from an 8-bit
    PNG), for ``rgb24`` int32 ids decoded from the three channels. ``encoding`` None means ``uint16``."""
    import cv2

    enc = encoding or UINT16
    if enc not in ENCODINGS:
        raise InputError(path, f"unknown instances_encoding {enc!r} (known: {', '.join(ENCODINGS)})")
    kept = _recall(("instances", enc), path)
    if kept is not None:
        return kept
    img = _imread(path, cv2.IMREAD_UNCHANGED)
    if enc == UINT16:
        if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
            raise InputError(path, f"instances_encoding uint16 needs a single-channel 8- or 16-bit PNG, got "
                                   f"{'x'.join(map(str, img.shape))} {img.dtype}"
                                   + (" (an rgb24 image: its view record must say instances_encoding rgb24)"
                                      if img.ndim == 3 else ""))
        return img
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise InputError(path, f"instances_encoding rgb24 needs an 8-bit 3-channel PNG, got "
                               f"{'x'.join(map(str, img.shape))} {img.dtype}")
    b, g, r = (img[..., k].astype(np.int32) for k in range(3))
    return (r << 16) | (g << 8) | b


@dataclass
class ViewData:
    """A view record plus its pixels, read from the environment folder on first access and kept (a detector that
    needs only instance ids never decodes a JPEG)."""

    record: View
    env_dir: Path
    _cache: dict = field(default_factory=dict, repr=False)

    def path(self, rel: Optional[str]) -> Optional[Path]:
        return None if rel is None else self.env_dir / rel

    @property
    def view_id(self) -> str:
        return self.record.view_id

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.record.width), int(self.record.height)

    def _load(self, key: str, loader):
        if key not in self._cache:
            self._cache[key] = loader()
        return self._cache[key]

    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8, RGB order."""
        return self._load("rgb", lambda: read_rgb(self.env_dir / self.record.image))

    def depth_m(self) -> Optional[np.ndarray]:
        """(H, W) float32 metres along the optical axis, 0 = no hit; None when the view has no depth image."""
        if self.record.depth is None:
            return None
        return self._load("depth", lambda: read_depth(self.env_dir / self.record.depth))

    def instances(self) -> Optional[np.ndarray]:
        """(H, W) instance ids (0 = none) in the record's ``instances_encoding``; None without an instance image."""
        if self.record.instances is None:
            return None
        return self._load("instances", lambda: read_instances(self.env_dir / self.record.instances,
                                                              self.record.instances_encoding))

    def holds(self, what: str) -> bool:
        """Whether the view has read ``what`` (``rgb``, ``depth`` or ``instances``) already and keeps it."""
        return what in self._cache

    def drop_pixels(self) -> None:
        self._cache.clear()
