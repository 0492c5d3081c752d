"""Per-pixel texture sampling for the raycast renderer: texture atlases sampled with one cv2.remap per view.

Textures of one size are stacked vertically into pages (at most 32767 rows, cv2.remap's limit), each tile with a
one-row wrap border above and below (the texture's last and first rows), so that bilinear filtering across a tile's
top or bottom edge is glTF's REPEAT; across the left and right edges cv2's BORDER_WRAP does it, every tile of a page
being the page's full width. A face's corner texture coordinates are precomputed in texel units (x = u * W - 0.5,
y = (1 - v) * H - 0.5: texel centres at integers, row 0 the top of the image); a hit's coordinate is interpolated
with its barycentrics, wrapped vertically (only when some face's coordinates leave its tile) and offset into the
page. Colour: bilinear. Ids: nearest (cv2 rounds to the nearest texel centre, i.e. texel floor(u * W)).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_ROWS = 32767  # cv2.remap: source rows and columns must be below SHRT_MAX


@dataclass
class Page:
    image: np.ndarray  # (rows, W[, C]) the stacked tiles
    height: int  # H of its textures
    width: int


class TextureAtlas:
    """Textures (list of (H, W[, C]) arrays) + a mesh's per-face texture index and uvs -> per-pixel samples."""

    def __init__(self, textures: list, uv: np.ndarray, faces: np.ndarray, face_texture: np.ndarray):
        self.pages: list[Page] = []
        n = len(textures)
        self.tex_page = np.full(n, -1, np.int16)
        self.tex_row = np.zeros(n, np.float64)  # atlas row of the texture's row 0
        by_size: dict = {}
        for i, t in enumerate(textures):
            by_size.setdefault(tuple(t.shape), []).append(i)
        for shape, ids in sorted(by_size.items()):
            H, W = shape[0], shape[1]
            per_page = max(1, MAX_ROWS // (H + 2))
            if H + 2 > MAX_ROWS or W >= MAX_ROWS:
                raise ValueError(f"texture of {W}x{H} texels is too large for cv2.remap")
            for s in range(0, len(ids), per_page):
                chunk = ids[s:s + per_page]
                img = np.empty(((H + 2) * len(chunk),) + shape[1:], dtype=textures[chunk[0]].dtype)
                for k, i in enumerate(chunk):
                    t = textures[i]
                    o = k * (H + 2)
                    img[o] = t[H - 1]
                    img[o + 1:o + 1 + H] = t
                    img[o + 1 + H] = t[0]
                    self.tex_page[i] = len(self.pages)
                    self.tex_row[i] = o + 1
                self.pages.append(Page(img, H, W))
        ft = np.asarray(face_texture).astype(np.int64)
        ok = (ft >= 0) & (ft < n)
        fti = np.where(ok, ft, 0)
        self.face_page = np.where(ok, self.tex_page[fti] if n else -1, -1).astype(np.int16)
        size = np.zeros((len(ft), 2))
        if n:
            hw = np.array([t.shape[:2] for t in textures], dtype=np.float64)
            size[ok] = hw[fti[ok]]
        c = np.asarray(uv, dtype=np.float64)[np.asarray(faces)]  # (M, 3, 2)
        x = c[..., 0] * size[:, 1:2] - 0.5
        y = (1.0 - c[..., 1]) * size[:, 0:1] - 0.5
        # vertical wrapping is needed when some face's corners leave its tile (tiling textures)
        H_f = size[:, 0:1]
        self.wrap = bool(ok.any() and ((y[ok] < -0.5 - 1e-6) | (y[ok] > H_f[ok] - 0.5 + 1e-6)).any())
        # cv2.remap takes a slow border path for every tap outside the page: bring x into [0, W) first
        W_f = size[:, 1:2]
        self.wrap_x = bool(ok.any() and ((x[ok] < -0.5 - 1e-6) | (x[ok] > W_f[ok] - 0.5 + 1e-6)).any())
        row = np.where(ok, self.tex_row[fti] if n else 0.0, 0.0)
        if not self.wrap:
            y = y + row[:, None]  # fold the tile offset in: no per-pixel wrap or offset
        t = np.stack([x[:, 0], x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], y[:, 0], y[:, 1] - y[:, 0], y[:, 2] - y[:, 0]],
                     axis=1)
        t[~ok] = 0.0
        self.table = t.astype(np.float32)
        if self.wrap:
            self.face_height = np.where(ok, size[:, 0], 1.0).astype(np.float32)
            self.face_row = row.astype(np.float32)
        self.single_page = len(self.pages) == 1 and bool(ok.all())
        self._corners = (x, y, ok, fti, size)  # for face_constants(); dropped once used

    def face_constants(self, textures: list) -> np.ndarray:
        """Per face, the texel value when the whole triangle lies inside one texel (all corners' nearest texel
        is the same, unwrapped: a texel is convex), else -1: such faces need no per-pixel lookup for nearest
        sampling. Exact, not an estimate. Values must be >= 0 (instance ids)."""
        x, y, ok, fti, size = self._corners
        self._corners = None
        cx = np.floor(x + 0.5)  # texel of x = u * W - 0.5 is floor(u * W) = floor(x + 0.5)
        cy = np.floor(y + 0.5)
        if not self.wrap:
            cy = cy - np.where(ok, self.tex_row[fti] if len(textures) else 0.0, 0.0)[:, None]
        one = ok & (cx == cx[:, :1]).all(axis=1) & (cy == cy[:, :1]).all(axis=1)
        out = np.full(len(ok), -1, np.int64)
        for k, t in enumerate(textures):
            sel = np.flatnonzero(one & (fti == k))
            if len(sel):
                H, W = t.shape[:2]
                out[sel] = t[(cy[sel, 0].astype(np.int64) % H), (cx[sel, 0].astype(np.int64) % W)]
        return out.astype(np.int32)

    def coords(self, prim: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Page coordinates (x, y) of the hits (faces ``prim``, barycentrics ``bary`` (n, 2))."""
        t = np.take(self.table, prim, axis=0, mode="clip")
        b1 = bary[:, 0]
        b2 = bary[:, 1]
        x = t[:, 1] * b1
        x += t[:, 2] * b2
        x += t[:, 0]
        y = t[:, 4] * b1
        y += t[:, 5] * b2
        y += t[:, 3]
        if self.wrap_x and self.single_page:
            Wp = np.float32(self.pages[0].width)
            w = x * (np.float32(1.0) / Wp)
            np.floor(w, out=w)
            w *= Wp
            x -= w
        if self.wrap:  # y mod H (a page's textures share H): y - H * floor(y / H), then the tile's row offset
            if self.single_page:
                H = np.float32(self.pages[0].height)
                w = y * (np.float32(1.0) / H)
            else:
                H = np.take(self.face_height, prim, mode="clip")
                w = y / H
            np.floor(w, out=w)
            w *= H
            y -= w
            y += np.take(self.face_row, prim, mode="clip")
        return x, y

    def sample(self, prim: np.ndarray, bary: np.ndarray, interpolation: int, shape=None, fill=None):
        """Samples at the hits: (n, C) or (n,), and the pixels whose face has no texture (indices, a slice for all,
        or None for none), which get ``fill`` when given (else they are left for the caller)."""
        x, y = self.coords(prim, bary)
        if self.single_page:
            return remap(self.pages[0].image, x, y, interpolation, shape), None
        page = np.take(self.face_page, prim, mode="clip")
        first = self.pages[0].image if self.pages else np.zeros((1, 1), np.int32)
        out = np.empty((len(prim),) + first.shape[2:], dtype=first.dtype)
        untextured = None
        for p, idx in group(page, len(self.pages)):
            if p < 0:
                untextured = slice(None) if idx is None else idx
                if fill is not None:
                    out[idx] = fill
                continue
            if idx is None:
                out[:] = remap(self.pages[p].image, x, y, interpolation, shape)
            else:
                out[idx] = remap(self.pages[p].image, x[idx], y[idx], interpolation)
        return out, untextured


def group(key: np.ndarray, n: int):
    """[(key value or -1, pixel indices, or None for all pixels)] for int16 keys in -1..n-1."""
    counts = np.bincount(key + 1, minlength=n + 1)
    present = np.flatnonzero(counts)
    if len(present) == 1:
        return [(int(present[0]) - 1, None)]
    order = np.argsort(key, kind="stable")  # radix sort for int16
    ends = np.cumsum(counts)
    return [(int(k) - 1, order[ends[k] - counts[k]:ends[k]]) for k in present]


def remap(image: np.ndarray, x: np.ndarray, y: np.ndarray, interpolation: int, shape=None) -> np.ndarray:
    """cv2.remap of ``image`` at coordinates (x, y) with horizontal wrapping; ``shape``: the (rows, cols) of a
    full band of pixels (else any length, padded to rows of 1024). Returns (n, C) or (n,)."""
    import cv2

    n = len(x)
    if shape is None:
        cols = 1024
        pad = (-n) % cols
        if pad:
            x = np.concatenate([x, np.zeros(pad, np.float32)])
            y = np.concatenate([y, np.zeros(pad, np.float32)])
        shape = (len(x) // cols, cols)
    out = cv2.remap(image, x.reshape(shape), y.reshape(shape), interpolation, borderMode=cv2.BORDER_WRAP)
    return (out.reshape(-1, out.shape[2]) if out.ndim == 3 else out.reshape(-1))[:n]
