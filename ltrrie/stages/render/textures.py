"""Per-pixel texture sampling for the raycast renderer: a mesh's textures (with their mip levels for colour) as one
flat texel buffer plus per-face tables, sampled by the compiled kernels of :mod:`ltrrie.stages.render.kernels` (one pass
per view).

A face's corner texture coordinates are precomputed in texel units of its own texture (x = u * W - 0.5,
y = (1 - v) * H - 0.5: texel centres at integers, row 0 the top of the image) as (x0, x1 - x0, x2 - x0, y0, y1 - y0,
y2 - y0), so that a hit's coordinate is x0 + b1 * (x1 - x0) + b2 * (x2 - x0) with its barycentrics (b1, b2).
Texel indices wrap per texture and axis as its glTF sampler says (REPEAT, the default; CLAMP_TO_EDGE;
MIRRORED_REPEAT). Colour: mipmapped (each level the previous one halved with area
averaging, down to 1 texel), the level chosen per pixel from its footprint (texels per pixel = the face's texel
density per metre x depth / focal length, over the square root of the cosine between the surface normal and the
ray where that is over a texel: the geometric mean of the footprint's two axes, between a GPU's isotropic filter,
which takes the longer axis and blurs slanted floors, and none, which aliases them), bilinear within the level: far, finely textured surfaces are averaged instead of
aliased, and a small working set keeps it fast. Ids: nearest texel of the full-size texture (texel floor(u * W),
floor((1 - v) * H)). Textures of any size and number, no size limit beyond memory.
"""
from __future__ import annotations

import numpy as np

from ltrrie.sources.base import wrap_index


class TextureAtlas:
    """Textures (list of (H, W[, C]) arrays of one dtype and channel count) + a mesh's per-face texture index and
    uvs -> the kernels' tables."""

    def __init__(self, textures: list, uv: np.ndarray, faces: np.ndarray, face_texture: np.ndarray,
                 vertices: np.ndarray | None = None, mipmaps: bool = False, wrap: np.ndarray | None = None):
        """``vertices`` (with ``mipmaps``): the mesh's vertices, for the faces' texel density (without them every
        pixel samples the full-size texture). ``wrap``: (len(textures), 2) (u, v) wrap modes
        (:data:`ltrrie.sources.base.WRAP_REPEAT` ...), None for REPEAT everywhere."""
        n = len(textures)
        self.wrap_mode = (np.zeros((n, 2), np.int64) if wrap is None
                          else np.ascontiguousarray(np.asarray(wrap, np.int64).reshape(n, 2)))
        self.textures = n
        self.channels = 1 if not n or textures[0].ndim == 2 else int(textures[0].shape[2])
        shapes = [t.shape[:2] for t in textures]
        self.tex_h = np.array([s[0] for s in shapes], np.int64)
        self.tex_w = np.array([s[1] for s in shapes], np.int64)
        dtype = textures[0].dtype if n else np.uint8
        chains = [mip_chain(t) if mipmaps else [t] for t in textures]
        L = max([len(ch) for ch in chains], default=1)
        self.n_levels = np.array([len(ch) for ch in chains], np.int64)
        self.lvl_off = np.zeros((n, L), np.int64)
        self.lvl_w = np.ones((n, L), np.int64)
        self.lvl_h = np.ones((n, L), np.int64)
        self.lvl_scale = np.ones((n, L, 2), np.float32)
        parts, o = [], 0
        for k, ch in enumerate(chains):
            for lv, img in enumerate(ch):
                img = np.ascontiguousarray(img, dtype=dtype)
                self.lvl_off[k, lv] = o
                self.lvl_h[k, lv], self.lvl_w[k, lv] = img.shape[:2]
                self.lvl_scale[k, lv] = (img.shape[1] / ch[0].shape[1], img.shape[0] / ch[0].shape[0])
                parts.append(img.reshape(-1))
                o += img.size
        self.tex_off = self.lvl_off[:, 0].copy()
        self.texels = np.concatenate(parts) if n else np.zeros(1, dtype)
        ft = np.asarray(face_texture).astype(np.int64)
        ok = (ft >= 0) & (ft < n)
        self.face_tex = np.where(ok, ft, -1).astype(np.int32)
        fti = np.where(ok, ft, 0)
        size = np.ones((len(ft), 2))
        if n:
            size[ok] = np.stack([self.tex_h, self.tex_w], 1)[fti[ok]]
        c = np.asarray(uv, dtype=np.float64)[np.asarray(faces)]  # (M, 3, 2)
        x = c[..., 0] * size[:, 1:2] - 0.5
        y = (1.0 - c[..., 1]) * size[:, 0:1] - 0.5
        # whether some face's corners leave its texture (tiling uvs: the kernels wrap every texel index anyway)
        self.wrap = bool(ok.any() and ((x[ok] < -0.5 - 1e-6) | (x[ok] > size[ok, 1:2] - 0.5 + 1e-6)
                                       | (y[ok] < -0.5 - 1e-6) | (y[ok] > size[ok, 0:1] - 0.5 + 1e-6)).any())
        t = np.stack([x[:, 0], x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], y[:, 0], y[:, 1] - y[:, 0], y[:, 2] - y[:, 0]],
                     axis=1)
        t[~ok] = 0.0
        self.table = np.ascontiguousarray(t, dtype=np.float32)
        self.face_density = np.zeros(len(ft), np.float32)  # texels per metre; 0: always the full-size level
        if mipmaps and vertices is not None and n:
            v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
            world = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
            texel_area = 0.5 * np.abs(t[:, 1] * t[:, 5] - t[:, 2] * t[:, 4])
            with np.errstate(divide="ignore", invalid="ignore"):
                d = np.sqrt(texel_area / world)
            self.face_density = np.where(ok & np.isfinite(d), d, 0.0).astype(np.float32)
        # the kernels' per-face record (one cache line per new face): the table, the density, the texture index
        self.faces = np.ascontiguousarray(np.concatenate(
            [self.table, self.face_density[:, None], self.face_tex[:, None].astype(np.float32)], axis=1))
        self._corners = (x, y, ok, fti)  # for face_constants(); dropped once used

    def face_constants(self, textures: list) -> np.ndarray:
        """Per face, the texel value when the whole triangle lies inside one texel (all corners' nearest texel
        is the same, unwrapped: a texel is convex), else -1: such faces need no per-pixel lookup for nearest
        sampling. Exact, not an estimate. Values must be >= 0 (instance ids)."""
        x, y, ok, fti = self._corners
        self._corners = None
        cx = np.floor(x + 0.5)  # texel of x = u * W - 0.5 is floor(u * W) = floor(x + 0.5)
        cy = np.floor(y + 0.5)
        one = ok & (cx == cx[:, :1]).all(axis=1) & (cy == cy[:, :1]).all(axis=1)
        out = np.full(len(ok), -1, np.int64)
        for k, t in enumerate(textures):
            sel = np.flatnonzero(one & (fti == k))
            if len(sel):
                H, W = t.shape[:2]
                ws, wt = self.wrap_mode[k]
                out[sel] = t[wrap_index(cy[sel, 0], H, wt), wrap_index(cx[sel, 0], W, ws)]
        return out.astype(np.int32)

    def mip_args(self) -> tuple:
        """shade_rgb's texture arguments after inv_f: texels, lvl_off, lvl_w, lvl_h, lvl_scale, n_levels,
        wrap_mode."""
        return self.texels, self.lvl_off, self.lvl_w, self.lvl_h, self.lvl_scale, self.n_levels, self.wrap_mode

    def args(self) -> tuple:
        """shade_ids' texture arguments after face_value: faces, texels, tex_off, tex_w, tex_h (level 0),
        wrap_mode."""
        return self.faces, self.texels, self.tex_off, self.tex_w, self.tex_h, self.wrap_mode

    @staticmethod
    def empty(n_faces: int, dtype=np.uint8) -> "TextureAtlas":
        """No textures: every face untextured."""
        atlas = TextureAtlas([], np.zeros((1, 2)), np.zeros((n_faces, 3), np.int64), np.full(n_faces, -1))
        atlas.texels = np.zeros(1, dtype)
        return atlas


def mip_chain(texture: np.ndarray) -> list:
    """The texture and its mip levels: each the previous halved (floor, at least 1) by area averaging, down to a
    single texel."""
    import cv2

    out = [texture]
    t = texture
    while t.shape[0] > 1 or t.shape[1] > 1:
        t = cv2.resize(t, (max(1, t.shape[1] // 2), max(1, t.shape[0] // 2)), interpolation=cv2.INTER_AREA)
        if t.ndim < texture.ndim:  # cv2 drops a channel axis of length 1
            t = t[..., None]
        out.append(t)
    return out
