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
The per-face tables are one compiled pass over the faces (numba, cached on disk like the kernels), the numpy
formulas in the same float64 order: bit-identical to them (tests/test_texture_atlas_compiled.py keeps them).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ltrrie.stages.render.kernels import _wrap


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
        self.tex_h = np.array([t.shape[0] for t in textures], np.int64)
        self.tex_w = np.array([t.shape[1] for t in textures], np.int64)
        dtype = textures[0].dtype if n else np.uint8
        # (h, w) of each texture's levels: mip_chain's, every level the previous halved (floor, at least 1)
        chains = [_level_shapes(t.shape[:2]) if mipmaps else [t.shape[:2]] for t in textures]
        L = max([len(ch) for ch in chains], default=1)
        self.n_levels = np.array([len(ch) for ch in chains], np.int64)
        self.lvl_off = np.zeros((n, L), np.int64)
        self.lvl_w = np.ones((n, L), np.int64)
        self.lvl_h = np.ones((n, L), np.int64)
        self.lvl_scale = np.ones((n, L, 2), np.float32)
        o = 0
        for k, ch in enumerate(chains):
            c = int(np.prod(textures[k].shape[2:], dtype=np.int64))
            for lv, (h, w) in enumerate(ch):
                self.lvl_off[k, lv] = o
                self.lvl_h[k, lv], self.lvl_w[k, lv] = h, w
                self.lvl_scale[k, lv] = (w / ch[0][1], h / ch[0][0])
                o += h * w * c
        self.tex_off = self.lvl_off[:, 0].copy()
        # every level written once, straight into the flat buffer (the mip levels computed in place), the textures
        # on a few threads (the copies and cv2's resizes release the GIL) while the face tables are computed below
        self.texels = np.empty(o, dtype) if n else np.zeros(1, dtype)
        fills = _FillLevels(textures, self.texels, self.lvl_off, chains)
        # the per-face tables, one compiled pass over the faces (see _face_records)
        M = len(face_texture)
        uv = np.ascontiguousarray(uv, dtype=np.float64)
        faces = np.asarray(faces)
        if faces.dtype not in (np.int32, np.int64):
            faces = faces.astype(np.int64)
        faces = np.ascontiguousarray(faces)
        ft = np.ascontiguousarray(np.asarray(face_texture).astype(np.int64))
        dense = bool(mipmaps and vertices is not None and n)
        verts = np.ascontiguousarray(vertices, dtype=np.float64) if dense else np.zeros((1, 3))
        # the kernels' per-face record (one cache line per new face): the table, the density, the texture index
        self.faces = np.empty((M, 8), np.float32)
        self.face_tex = np.empty(M, np.int32)
        if n:
            self.wrap = bool(_face_records(uv, faces, ft, self.tex_w, self.tex_h, verts, dense, self.faces,
                                           self.face_tex))
        else:  # no texture: every face untextured
            self.faces[:, :7] = 0.0
            self.faces[:, 7] = -1.0
            self.face_tex[:] = -1
            self.wrap = False
        fills.wait()
        self.table = self.faces[:, :6]  # x0, x1 - x0, x2 - x0, y0, y1 - y0, y2 - y0 (texel units)
        self.face_density = self.faces[:, 6]  # texels per metre; 0: always the full-size level
        self._src = (uv, faces, ft, textures)  # for face_constants(); dropped once used

    def face_constants(self, textures: list) -> np.ndarray:
        """Per face, the texel value when the whole triangle lies inside one texel (all corners' nearest texel
        is the same, unwrapped: a texel is convex), else -1: such faces need no per-pixel lookup for nearest
        sampling. Exact, not an estimate. Values must be >= 0 (instance ids). ``textures``: (H, W) images, those
        the atlas was made of."""
        uv, faces, ft, own = self._src
        self._src = None
        n = len(textures)
        if not n:
            return np.full(len(ft), -1, np.int32)
        if (len(own) == n and all(a is b for a, b in zip(own, textures))
                and all(np.asarray(t).dtype == self.texels.dtype for t in textures)):
            texels, off = self.texels, self.tex_off  # level 0 of each is in the atlas already
        else:
            texels = np.concatenate([np.asarray(t).reshape(-1) for t in textures])
            off = np.cumsum([0] + [np.asarray(t).size for t in textures[:-1]]).astype(np.int64)
        ph = np.array([t.shape[0] for t in textures], np.int64)
        pw = np.array([t.shape[1] for t in textures], np.int64)
        out = np.empty(len(ft), np.int64)
        _face_constants(uv, faces, ft, min(n, self.textures), self.tex_w, self.tex_h, pw, ph, self.wrap_mode,
                        texels, off, out)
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


def _level_shapes(shape) -> list:
    """(h, w) of the levels of mip_chain for a texture of (h, w) ``shape``."""
    h, w = int(shape[0]), int(shape[1])
    out = [(h, w)]
    while h > 1 or w > 1:
        h, w = max(1, h // 2), max(1, w // 2)
        out.append((h, w))
    return out


class _FillLevels:
    """:func:`_fill_levels` of every texture into ``buf``, started at once on up to ``thread_count()`` threads
    (one texture alone, or one thread: here, before returning); :meth:`wait` waits for them and raises the first
    texture's error."""

    def __init__(self, textures: list, buf: np.ndarray, lvl_off: np.ndarray, chains: list):
        from ltrrie.geometry.raycast import thread_count

        jobs = [(t, buf, lvl_off[k], chains[k]) for k, t in enumerate(textures)]
        threads = min(len(jobs), thread_count())
        self._futures: list = []
        if threads <= 1:
            for job in jobs:
                _fill_levels(*job)
            return
        from concurrent.futures import ThreadPoolExecutor

        pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ltrrie-mips")
        self._futures = [pool.submit(_fill_levels, *job) for job in jobs]
        pool.shutdown(wait=False)  # its threads end once the jobs are done

    def wait(self) -> None:
        for f in self._futures:
            f.result()
        self._futures = []


def _fill_levels(texture: np.ndarray, buf: np.ndarray, offs, shapes: list) -> None:
    """``texture``'s levels (``shapes`` from _level_shapes: the texture alone, or with mip_chain's levels) into the
    flat ``buf`` at ``offs``, cast to its dtype: each mip level resized in place from the previous one (the same
    cv2 call as mip_chain); a texture of another dtype than ``buf``'s takes mip_chain and a cast copy."""
    import cv2

    extra = tuple(texture.shape[2:])
    cell = () if extra == (1,) else extra  # cv2 drops a channel axis of length 1

    def level(lv, keep=extra):
        h, w = shapes[lv]
        return buf[offs[lv]:offs[lv] + h * w * int(np.prod(extra, dtype=np.int64))].reshape((h, w) + keep)

    if texture.dtype != buf.dtype:
        for lv, img in enumerate(mip_chain(texture) if len(shapes) > 1 else [texture]):
            level(lv)[...] = img
        return
    level(0)[...] = texture
    for lv in range(1, len(shapes)):
        h, w = shapes[lv]
        dst = level(lv, cell)
        got = cv2.resize(level(lv - 1, cell), (w, h), dst=dst, interpolation=cv2.INTER_AREA)
        if not np.shares_memory(got, dst):  # pragma: no cover - cv2 made its own array
            dst[...] = got.reshape(dst.shape)


@njit(cache=True, nogil=True, error_model="numpy")
def _face_records(uv, faces, ft, tex_w, tex_h, verts, dense, out, face_tex):  # pragma: no cover - compiled
    """Each face's record into ``out`` (M, 8) float32 and its texture index into ``face_tex`` (-1: none, or out of
    range); returns whether some textured face's corner leaves its texture. The numpy formulas, in float64 and in
    the same order (bit-identical): corners x = u * W - 0.5, y = (1 - v) * H - 0.5; the record x0, x1 - x0,
    x2 - x0, y0, y1 - y0, y2 - y0, then (``dense``) the texel density sqrt(texel area / world area), 0 where not
    finite, then the texture index; zeros and -1 for an untextured face."""
    n = len(tex_w)
    lo = -0.5 - 1e-6
    wrap = False
    for f in range(len(ft)):
        k = ft[f]
        if k < 0 or k >= n:
            for j in range(7):
                out[f, j] = 0.0
            out[f, 7] = -1.0
            face_tex[f] = -1
            continue
        W = np.float64(tex_w[k])
        H = np.float64(tex_h[k])
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        x0 = uv[i0, 0] * W - 0.5
        x1 = uv[i1, 0] * W - 0.5
        x2 = uv[i2, 0] * W - 0.5
        y0 = (1.0 - uv[i0, 1]) * H - 0.5
        y1 = (1.0 - uv[i1, 1]) * H - 0.5
        y2 = (1.0 - uv[i2, 1]) * H - 0.5
        if not wrap:
            hx = W - 0.5 + 1e-6
            hy = H - 0.5 + 1e-6
            wrap = (x0 < lo or x0 > hx or x1 < lo or x1 > hx or x2 < lo or x2 > hx
                    or y0 < lo or y0 > hy or y1 < lo or y1 > hy or y2 < lo or y2 > hy)
        t1 = x1 - x0
        t2 = x2 - x0
        t4 = y1 - y0
        t5 = y2 - y0
        out[f, 0] = x0
        out[f, 1] = t1
        out[f, 2] = t2
        out[f, 3] = y0
        out[f, 4] = t4
        out[f, 5] = t5
        d = 0.0
        if dense:
            a0 = verts[i1, 0] - verts[i0, 0]
            a1 = verts[i1, 1] - verts[i0, 1]
            a2 = verts[i1, 2] - verts[i0, 2]
            b0 = verts[i2, 0] - verts[i0, 0]
            b1 = verts[i2, 1] - verts[i0, 1]
            b2 = verts[i2, 2] - verts[i0, 2]
            c0 = a1 * b2 - a2 * b1  # np.cross
            c1 = a2 * b0 - a0 * b2
            c2 = a0 * b1 - a1 * b0
            world = 0.5 * math.sqrt((c0 * c0 + c1 * c1) + c2 * c2)  # np.linalg.norm's sum, left to right
            texel_area = 0.5 * abs(t1 * t5 - t2 * t4)
            d = math.sqrt(texel_area / world)  # inf or nan where world is 0 (numpy's error model): 0 below
            if not math.isfinite(d):
                d = 0.0
        out[f, 6] = d
        out[f, 7] = np.float32(k)
        face_tex[f] = k
    return wrap


@njit(cache=True, nogil=True, error_model="numpy")
def _face_constants(uv, faces, ft, n, tex_w, tex_h, pw, ph, wrap_mode, texels, off, out):  # pragma: no cover
    """Per face the texel of texture ft[f] (flat ``texels`` at ``off``, (ph, pw), wrapped by ``wrap_mode``) when all
    three corners' nearest texels floor(x + 0.5), floor(y + 0.5) (x, y in texel units of the (tex_h, tex_w)
    texture, as _face_records) are the same, else -1 (also for a face without a texture: ft outside 0..n-1)."""
    for f in range(len(ft)):
        k = ft[f]
        if k < 0 or k >= n:
            out[f] = -1
            continue
        W = np.float64(tex_w[k])
        H = np.float64(tex_h[k])
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        cx = np.floor((uv[i0, 0] * W - 0.5) + 0.5)
        cy = np.floor(((1.0 - uv[i0, 1]) * H - 0.5) + 0.5)
        if (np.floor((uv[i1, 0] * W - 0.5) + 0.5) == cx and np.floor((uv[i2, 0] * W - 0.5) + 0.5) == cx
                and np.floor(((1.0 - uv[i1, 1]) * H - 0.5) + 0.5) == cy
                and np.floor(((1.0 - uv[i2, 1]) * H - 0.5) + 0.5) == cy):
            w, h = pw[k], ph[k]
            ix = _wrap(np.int64(cx), w, wrap_mode[k, 0])
            iy = _wrap(np.int64(cy), h, wrap_mode[k, 1])
            out[f] = texels[off[k] + iy * w + ix]
        else:
            out[f] = -1
    return out
