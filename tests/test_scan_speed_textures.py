"""The scan's colour textures decode in the background (``SceneRef.load(defer_textures=True)``): the same arrays,
the same errors, and the scene the scan keeps for the later stages has them."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

import scene_fixtures as fx
from ltrrie.core.errors import InputError
from ltrrie.sources import hm3d, load_scene
from ltrrie.sources.base import PendingTextures, TexturedMesh, settle_textures, textures_pending
from ltrrie.sources.formats.gltf import load_mesh
from ltrrie.stages.scan import write_scene


def _ref(tmp_path):
    fx.write_hm3d_scene(tmp_path)
    (ref,) = list(hm3d.discover(tmp_path))
    return ref


def _same_textures(a: list, b: list) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)


def test_background_decode_gives_the_same_arrays(tmp_path):
    d = fx.write_hm3d_scene(tmp_path)
    fore, _ = load_mesh(d / "TEEsavR23oF.glb")
    back, _ = load_mesh(d / "TEEsavR23oF.glb", decode_textures="background")
    _same_textures(back.textures, fore.textures)
    assert not textures_pending(back)
    assert back.textures is back.textures  # decoded once, the same list every time


def test_deferred_load_matches_the_plain_load(tmp_path):
    ref = _ref(tmp_path)
    plain, deferred = ref.load(), ref.load(defer_textures=True)
    _same_textures(deferred.color.textures, plain.color.textures)
    assert deferred.record == plain.record
    _same_textures(deferred.semantic.id_textures, plain.semantic.id_textures)


def test_pending_textures_pickle_and_compare_decoded():
    tex = [np.arange(12, dtype=np.uint8).reshape(2, 2, 3)]
    m = TexturedMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), textures=PendingTextures(lambda: tex))
    assert textures_pending(m)
    again = pickle.loads(pickle.dumps(m))
    _same_textures(again.textures, tex)
    assert m.textures is tex and not textures_pending(m)
    m.textures = []
    assert m.textures == []


def test_a_decode_error_is_raised_when_settled():
    def fail():
        raise InputError("x.glb", "image 0 does not decode")

    m = TexturedMesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), textures=PendingTextures(fail))
    for _ in range(2):  # every time
        with pytest.raises(InputError, match="does not decode"):
            settle_textures(m)


def _bad_texture(d):
    pos, tri, uv = fx.quad(0, 0, 1, 1)
    fx.write_glb(d / "TEEsavR23oF.glb", [{"positions": pos, "indices": tri, "uv": uv, "image": b"\xff\xd8 not a jpeg",
                                          "mime": "image/jpeg"}])


def test_texture_error_comes_first_as_before(tmp_path):
    """A colour texture that does not decode and a malformed .semantic.txt: the texture's error, as when the
    textures were decoded before the semantic files were read."""
    d = fx.write_hm3d_scene(tmp_path)
    _bad_texture(d)
    (d / "TEEsavR23oF.semantic.txt").write_text(fx.SEM_TXT + '8,123456,"lamp"\n')
    (ref,) = list(hm3d.discover(tmp_path))
    errors = []
    for kw in ({}, {"defer_textures": True}):
        with pytest.raises(InputError) as e:
            ref.load(**kw)
        errors.append(e.value.to_dict())
    assert errors[0] == errors[1] and "does not decode" in errors[0]["reason"]


def test_scan_with_a_bad_texture_writes_nothing_and_keeps_nothing(tmp_path):
    d = fx.write_hm3d_scene(tmp_path / "raw")
    _bad_texture(d)
    (ref,) = list(hm3d.discover(tmp_path / "raw"))
    with pytest.raises(InputError, match="does not decode"):
        write_scene(ref, tmp_path / "build")
    assert not (tmp_path / "build" / "scenes" / ref.env_id / "scene.json").exists()
    from ltrrie.sources import registry

    assert len(registry._LOADED) == 0


def test_the_kept_scene_has_the_textures(tmp_path):
    ref = _ref(tmp_path / "raw")
    write_scene(ref, tmp_path / "build")
    kept = load_scene(tmp_path / "build" / "scenes" / ref.env_id / "scene.json")
    fresh = ref.load()
    assert not textures_pending(kept.color)
    _same_textures(kept.color.textures, fresh.color.textures)


def test_the_kept_record_is_copied_only_for_callers_that_get_it(tmp_path, monkeypatch):
    """load_scene of the kept scene: a scene.json with objects or floors is the record returned (the kept one is
    not copied for it: the copy of a large home's record took 15-20 ms in each stage, and the kept one is
    unchanged); a record with neither gets a copy of the kept record, which it may change without changing the
    next caller's."""
    from ltrrie.core.io import read_json
    from ltrrie.core.records import Scene

    ref = _ref(tmp_path / "raw")
    write_scene(ref, tmp_path / "build")
    path = tmp_path / "build" / "scenes" / ref.env_id / "scene.json"
    scene = read_json(path, Scene)
    assert scene.objects or scene.floors
    copies = []
    real_copy = Scene.model_copy
    monkeypatch.setattr(Scene, "model_copy", lambda self, **kw: copies.append(kw) or real_copy(self, **kw))
    first = load_scene(scene)
    assert copies == []
    assert first.record is scene and first.color is load_scene(path).color  # the kept meshes, the given record
    scene.objects.clear()  # the caller's record is the caller's
    bare = Scene.model_validate({**scene.model_dump(mode="json", by_alias=True), "objects": [], "floors": []})
    a, b = load_scene(bare), load_scene(bare)
    assert copies == [{"deep": True}] * 2
    assert a.record is not bare and a.record is not b.record and a.record.objects  # copies of the kept record
    n = len(b.record.objects)
    a.record.objects.clear()
    assert len(load_scene(bare).record.objects) == n > 0
