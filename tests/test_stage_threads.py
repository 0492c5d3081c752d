"""Work the stages spread over the worker's threads gives what one thread gives: the semantic detector's views
(``$LTRRIE_THREADS`` threads; the per-view kernels release the GIL), the shared per-instance meshes and casters
(placed under a lock), and the renderer's texture atlas (its textures' mip levels filled on several threads).
Each parallel test also checks that the work did run on two threads at once (a barrier that only two concurrent
callers pass), so it fails if the work goes back to one thread."""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ltrrie.core import layout
from ltrrie.stages.detect import detect_env
from ltrrie.stages.detect import semantic as semantic_mod
from ltrrie.stages.detect.visibility import InstanceMeshes
from ltrrie.stages.render import textures as textures_mod
from ltrrie.stages.render.textures import TextureAtlas
from ltrrie.synth import rooms as synthetic


def _two_at_once(monkeypatch, module, name):
    """Wrap ``module.name`` so that its first two calls wait for each other (they must run on two threads at
    once; a serial caller times out there and the test fails)."""
    original = getattr(module, name)
    barrier = threading.Barrier(2, timeout=20)
    calls = []
    lock = threading.Lock()

    def wrapped(*args, **kwargs):
        with lock:
            calls.append(threading.get_ident())
            first_two = len(calls) <= 2
        if first_two:
            barrier.wait()
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapped)
    return calls


def _env(tmp_path):
    boxes = [
        synthetic.Box(1, (4.0, -0.5, 0.5), (4.01, 0.5, 1.5), "dining table", "table", "receptacle"),
        synthetic.Box(2, (4.0, 1.0, 0.5), (4.01, 2.0, 1.5), "books", "book", "target"),
        synthetic.Box(0, (2.0, 0.5, 0.3), (2.02, 0.75, 1.7), "panel"),
        synthetic.Box(3, (3.0, -3.5, 0.7), (3.01, -2.5, 1.3), "bottle", "bottle", "target"),
    ]
    cameras = [synthetic.Camera((x, y, 1.0), yaw) for x in (-0.5, 0.0, 0.5) for y in (-0.3, 0.3)
               for yaw in (-20.0, 0.0, 25.0)]
    synthetic.write_env(tmp_path, "threads", boxes=boxes, cameras=cameras, width=160, height=120)
    return layout.env_dir(tmp_path, "threads") / layout.DETECTIONS


def test_semantic_detector_threads_give_one_threads_detections(tmp_path, monkeypatch):
    out = _env(tmp_path)
    monkeypatch.setenv("LTRRIE_THREADS", "1")
    detect_env(tmp_path, "threads")
    serial = out.read_bytes()
    assert serial.count(b"\n") >= 18  # every view sees instances

    monkeypatch.setenv("LTRRIE_THREADS", "2")
    calls = _two_at_once(monkeypatch, semantic_mod.SemanticDetector, "_detect_view")
    detect_env(tmp_path, "threads")
    assert out.read_bytes() == serial  # the same detections, in the same order
    assert len(set(calls)) == 2


def test_instance_meshes_shared_between_threads():
    rng = np.random.default_rng(3)
    n_v, n_f = 3000, 6000
    verts = rng.random((n_v, 3))
    faces = rng.integers(0, n_v, (n_f, 3)).astype(np.int64)
    fi = rng.integers(1, 60, n_f)
    serial = InstanceMeshes(verts, faces, fi)
    want = {i: tuple(a.copy() for a in serial.local_mesh(i)) for i in range(1, 60)}
    shared = InstanceMeshes(verts, faces, fi)
    shared._pool_v = shared._pool_v[:8]  # start small: the arrays grow (by copies) while other threads read them
    shared._pool_f = shared._pool_f[:8]
    order = [list(rng.permutation(np.arange(1, 60))) for _ in range(4)]

    def work(ids):
        got = {}
        for i in ids:
            lv, lf = shared.local_mesh(int(i))
            got[int(i)] = (lv.copy(), lf.copy())
            shared.caster(int(i))
        return got

    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(work, order))
    for got in results:
        for i, (lv, lf) in got.items():
            assert np.array_equal(lv, want[i][0]) and np.array_equal(lf, want[i][1])
    assert len(shared._casters) == 59  # one caster per instance, however many threads asked
    assert len({shared._span[i] for i in range(1, 60)}) == 59  # each instance placed once


def test_texture_atlas_threads_fill_the_same_texels(monkeypatch):
    rng = np.random.default_rng(1)
    textures = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in ((64, 32), (17, 40), (128, 128))]
    uv = rng.random((30, 2))
    faces = rng.integers(0, 30, (20, 3))
    face_texture = rng.integers(-1, 3, 20)
    verts = rng.random((30, 3))
    monkeypatch.setenv("LTRRIE_THREADS", "1")
    one = TextureAtlas(textures, uv, faces, face_texture, verts, mipmaps=True)
    monkeypatch.setenv("LTRRIE_THREADS", "2")
    calls = _two_at_once(monkeypatch, textures_mod, "_fill_levels")
    two = TextureAtlas(textures, uv, faces, face_texture, verts, mipmaps=True)
    assert len(set(calls)) == 2
    for field in ("texels", "lvl_off", "faces", "face_tex"):
        assert np.array_equal(getattr(one, field), getattr(two, field)), field
