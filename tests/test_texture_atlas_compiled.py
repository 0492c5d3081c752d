"""TextureAtlas's compiled per-face pass (and face_constants) against the numpy formulas it replaced, kept here as
a slow reference: every array bit for bit, on a real demo home (colour atlas with mip levels and texel density,
id-texture atlas with its one-texel faces) and on random meshes with the awkward cases (faces without a texture or
with an out-of-range index, tiling and out-of-range uvs, degenerate triangles, CLAMP / MIRROR wrap modes, narrow
index dtypes)."""
import numpy as np
import pytest

from ltrrie.sources.base import WRAP_CLAMP, WRAP_MIRROR, WRAP_REPEAT, wrap_index
from ltrrie.stages.render.textures import TextureAtlas, mip_chain

FIELDS = ("wrap_mode", "tex_h", "tex_w", "n_levels", "lvl_off", "lvl_w", "lvl_h", "lvl_scale", "tex_off", "texels",
          "face_tex", "table", "face_density", "faces", "wrap", "textures", "channels")


class _Reference:
    """The numpy TextureAtlas.__init__ / face_constants before the compiled pass (verbatim formulas)."""

    def __init__(self, textures, uv, faces, face_texture, vertices=None, mipmaps=False, wrap=None):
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
        c = np.asarray(uv, dtype=np.float64)[np.asarray(faces)]
        x = c[..., 0] * size[:, 1:2] - 0.5
        y = (1.0 - c[..., 1]) * size[:, 0:1] - 0.5
        self.wrap = bool(ok.any() and ((x[ok] < -0.5 - 1e-6) | (x[ok] > size[ok, 1:2] - 0.5 + 1e-6)
                                       | (y[ok] < -0.5 - 1e-6) | (y[ok] > size[ok, 0:1] - 0.5 + 1e-6)).any())
        t = np.stack([x[:, 0], x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], y[:, 0], y[:, 1] - y[:, 0], y[:, 2] - y[:, 0]],
                     axis=1)
        t[~ok] = 0.0
        self.table = np.ascontiguousarray(t, dtype=np.float32)
        self.face_density = np.zeros(len(ft), np.float32)
        if mipmaps and vertices is not None and n:
            v = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
            world = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
            texel_area = 0.5 * np.abs(t[:, 1] * t[:, 5] - t[:, 2] * t[:, 4])
            with np.errstate(divide="ignore", invalid="ignore"):
                d = np.sqrt(texel_area / world)
            self.face_density = np.where(ok & np.isfinite(d), d, 0.0).astype(np.float32)
        self.faces = np.ascontiguousarray(np.concatenate(
            [self.table, self.face_density[:, None], self.face_tex[:, None].astype(np.float32)], axis=1))
        self._corners = (x, y, ok, fti)

    def face_constants(self, textures):
        x, y, ok, fti = self._corners
        cx = np.floor(x + 0.5)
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


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _assert_identical(args, kwargs, id_textures=None):
    new, old = TextureAtlas(*args, **kwargs), _Reference(*args, **kwargs)
    for name in FIELDS:
        assert _same(getattr(new, name), getattr(old, name)), name
    if id_textures is not None:
        fn, fo = new.face_constants(id_textures), old.face_constants(id_textures)
        assert _same(fn, fo), "face_constants"
        return new, fn
    return new, None


@pytest.fixture(scope="module")
def demo_home(tmp_path_factory):
    from ltrrie.core.io import read_json
    from ltrrie.core.records import Scene
    from ltrrie.sources import load_scene
    from ltrrie.stages.scan import scan

    demo = pytest.importorskip("ltrrie.synth.demo")
    root = tmp_path_factory.mktemp("atlas")
    homes = demo.generate(root / "raw", hm3d=1, mp3d=0, seed=0, size="small")
    scan(root / "raw", root / "build")
    return load_scene(read_json(root / "build" / "scenes" / homes[0].env_id / "scene.json", Scene))


def test_demo_home_atlases_are_bit_identical_to_the_numpy_formulas(demo_home):
    c = demo_home.color
    textures = [np.ascontiguousarray(t[..., :3], dtype=np.uint8) for t in c.textures]
    for mipmaps in (True, False):
        atlas, _ = _assert_identical((textures, c.uv, c.faces, c.face_texture, c.vertices),
                                     dict(mipmaps=mipmaps, wrap=c.texture_wrap))
    assert (atlas.face_tex >= 0).all() and len(atlas.faces) == len(c.faces) > 1000
    m = demo_home.semantic.mesh
    ids = [np.ascontiguousarray(t, dtype=np.int32) for t in demo_home.semantic.id_textures]
    ft = m.face_texture if m.face_texture is not None else np.zeros(len(m.faces), np.int16)
    _, consts = _assert_identical((ids, m.uv, m.faces, ft), dict(wrap=m.texture_wrap), ids)
    assert (consts >= 0).any()


@pytest.mark.parametrize("seed", [0, 1])
def test_random_meshes_with_the_awkward_cases_are_bit_identical(seed):
    rng = np.random.default_rng(seed)
    nv, nf = 300, 2000
    uv = rng.uniform(-1.5, 2.5, (nv, 2))
    uv[: nv // 2] = rng.uniform(0.0, 1.0, (nv // 2, 2))  # half inside the texture
    uv[:20] = np.round(uv[:20] * 8) / 8 + 1e-9  # corners near texel edges
    verts = rng.normal(size=(nv, 3))
    faces = rng.integers(0, nv, (nf, 3))
    faces[:50, 1] = faces[:50, 0]  # degenerate: zero world area (density 0)
    faces[50:60] = faces[50:60, :1]  # one point: zero texel area too
    near = rng.integers(0, nv // 2, (nf // 4, 3))  # small triangles, many inside one texel
    faces[-len(near):] = near
    uv[nv // 2 - 10: nv // 2] = uv[nv // 2 - 20: nv // 2 - 10] + 1e-4
    faces[-10:] = np.arange(nv // 2 - 20, nv // 2 - 10)[:, None] + np.array([0, 10, 0])
    colour = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in ((16, 32), (7, 5), (1, 1))]
    ids = [rng.integers(0, 1000, (h, w), dtype=np.int32) for h, w in ((4, 8), (3, 3), (1, 2))]
    ft = rng.integers(-2, 5, nf)  # -2, -1 and 3, 4: no texture
    wrap = np.array([[WRAP_REPEAT, WRAP_CLAMP], [WRAP_MIRROR, WRAP_REPEAT], [WRAP_CLAMP, WRAP_MIRROR]])
    for mipmaps in (True, False):
        _assert_identical((colour, uv, faces, ft, verts), dict(mipmaps=mipmaps, wrap=wrap))
    _assert_identical((colour, uv.astype(np.float32), faces.astype(np.int32), ft.astype(np.int16),
                       verts.astype(np.float32)), dict(mipmaps=True))
    for w in (None, wrap):
        _, consts = _assert_identical((ids, uv, faces, ft), dict(wrap=w), ids)
        assert (consts >= 0).sum() > 10 and (consts == -1).sum() > 10
    # face_constants of other textures than the atlas's own (same count and shapes, new values)
    other = [t + 7 for t in ids]
    a, b = TextureAtlas(ids, uv, faces, ft, wrap=wrap), _Reference(ids, uv, faces, ft, wrap=wrap)
    assert _same(a.face_constants(other), b.face_constants(other))


def test_mip_levels_of_odd_textures_are_bit_identical():
    """One channel kept as an axis, a view of an RGBA texture, float texels, a texture of another dtype than the
    first (cast after its own mip levels), odd and 1-wide sizes."""
    rng = np.random.default_rng(3)
    uv = rng.uniform(0, 1, (30, 2))
    faces = rng.integers(0, 30, (40, 3))
    verts = rng.normal(size=(30, 3))
    rgba = rng.integers(0, 256, (37, 21, 4), dtype=np.uint8)
    cases = [[rng.integers(0, 256, (9, 33, 1), dtype=np.uint8), rng.integers(0, 256, (1, 5, 1), dtype=np.uint8)],
             [rgba[..., :3], rng.integers(0, 256, (64, 1, 3), dtype=np.uint8)],
             [rng.uniform(0, 1, (13, 17, 3)).astype(np.float32), rng.uniform(0, 1, (8, 8, 3)).astype(np.float32)],
             [rng.uniform(0, 255, (12, 10, 3)).astype(np.float32), rng.integers(0, 256, (11, 6, 3), dtype=np.uint8)],
             [rng.integers(0, 256, (12, 10, 3), dtype=np.uint8), rng.uniform(0, 255, (11, 6, 3))]]
    for textures in cases:
        ft = rng.integers(0, len(textures), len(faces))
        _assert_identical((textures, uv, faces, ft, verts), dict(mipmaps=True))


def test_no_textures_and_the_empty_atlas():
    a = TextureAtlas.empty(5, np.int32)
    assert _same(a.faces, np.tile(np.array([0, 0, 0, 0, 0, 0, 0, -1], np.float32), (5, 1)))
    assert _same(a.face_tex, np.full(5, -1, np.int32)) and not a.wrap and a.texels.dtype == np.int32
    _assert_identical(([], np.zeros((1, 2)), np.zeros((3, 3), np.int64), np.full(3, -1)), {})
