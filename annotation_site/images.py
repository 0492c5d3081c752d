"""Resized JPEG copies of pair images, kept in a bounded in-memory cache.

URLs name a pair by its random public id, a side and a width from a fixed list; the file path comes only from
the database, and is resolved (links followed) and checked again when served to lie inside the pairs file's
folder or the study's ``--images-root`` (as at import), so neither a URL nor a link can reach another file.
"""
from __future__ import annotations

import hashlib
import os
import threading
from collections import OrderedDict
from typing import Optional

import cv2
import numpy as np

from annotation_site.studies import image_path

WIDTHS = (320, 480, 640, 960, 1280)
DEFAULT_WIDTH = 640
JPEG_QUALITY = 85


class ImageCache:
    def __init__(self, max_bytes: int = 256 * 1024 * 1024):
        self.max_bytes = max_bytes
        self._items: OrderedDict[tuple, tuple[bytes, str]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, root: str, rel: str, width: int, images_root: Optional[str] = None) -> Optional[tuple[bytes, str]]:
        """(JPEG bytes, ETag) of the image at most ``width`` pixels wide; None when the file is not there or
        resolves outside the allowed folders."""
        path = image_path(root, rel, images_root)
        if path is None:
            return None
        try:
            st = os.stat(path)
        except OSError:
            return None
        key = (str(path), st.st_mtime_ns, st.st_size, width)
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
                return hit
        data = resize_jpeg(str(path), width)
        if data is None:
            return None
        etag = '"' + hashlib.sha1(repr(key).encode()).hexdigest()[:20] + '"'
        with self._lock:
            if key not in self._items:
                self._items[key] = (data, etag)
                self._bytes += len(data)
                while self._bytes > self.max_bytes and self._items:
                    _, (old, _) = self._items.popitem(last=False)
                    self._bytes -= len(old)
        return data, etag


def read_file(path: str) -> Optional[bytes]:
    """The bytes of the (already resolved) file, not following a link that replaced it since; None if gone."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return None
    with os.fdopen(fd, "rb") as f:
        return f.read()


def resize_jpeg(path: str, width: int) -> Optional[bytes]:
    raw = read_file(path)
    img = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_COLOR) if raw else None
    if img is None:
        return None
    h, w = img.shape[:2]
    if w > width:
        img = cv2.resize(img, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY, cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    return buf.tobytes() if ok else None


def image_urls(pair, side: str, width: int = DEFAULT_WIDTH) -> tuple[str, str]:
    """The URL of a resized copy about ``width`` wide, and a srcset of the sizes worth having (a copy is never
    wider than the original)."""
    base = f"/img/{pair.pub}/{side}"
    original = int(pair.data[side].get("width") or WIDTHS[-1])
    useful = [w for w in WIDTHS if w < original] + [w for w in WIDTHS if w >= original][:1]
    pick = min(useful, key=lambda w: (w < width, abs(w - width)))
    return f"{base}/{pick}.jpg", ", ".join(f"{base}/{w}.jpg {min(w, original)}w" for w in useful)
