"""The loaders and `ltrrie scan` on the demo generator's homes, checked against the ground truth it returns
(the generator and the loaders are written independently from the release formats)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ltrrie import vocab
from ltrrie.stages.scan import scan
from ltrrie.synth import demo
from ltrrie.sources import load_scene


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("demo")
    homes = demo.generate(root / "raw", hm3d=2, mp3d=1, seed=3, size="small")
    report = scan(root / "raw", root / "build")
    return homes, report, root / "build"


def test_every_home_scans(built):
    homes, report, _ = built
    assert sorted(r["env_id"] for r in report) == sorted(h.env_id for h in homes)
    assert all(r["status"] == "ok" for r in report), report
    by = {r["env_id"]: r for r in report}
    for h in homes:
        assert by[h.env_id]["source"] == h.source and by[h.env_id]["triangles"] == h.triangle_count
        assert by[h.env_id]["split_hint"] == h.split or h.source == "mp3d"


def test_objects_match_ground_truth(built):
    homes, _, build = built
    for h in homes:
        scene = json.loads((build / "scenes" / h.env_id / "scene.json").read_text())
        got = {o["instance_id"]: o for o in scene["objects"]}
        want = {o.instance_id: o for o in h.objects}
        assert set(got) == set(want), h.env_id
        tol = 1e-4 if h.source == "hm3d" else 0.05  # MP3D boxes are the .house oriented boxes
        for iid, o in want.items():
            g = got[iid]
            assert g["raw_category"] == o.raw_name
            assert np.allclose(g["aabb"], o.aabb, atol=tol), (h.env_id, iid, g["aabb"], o.aabb)
            assert (g["class"], g["role"]) == vocab.lookup(o.raw_name)
        assert scene["unmapped_raw_categories"] == sorted({o.raw_name for o in h.objects
                                                           if vocab.lookup(o.raw_name)[0] is None})


def test_floors_match_ground_truth(built):
    homes, _, build = built
    for h in homes:
        scene = json.loads((build / "scenes" / h.env_id / "scene.json").read_text())
        assert len(scene["floors"]) == h.num_floors, h.env_id
        assert [f["height"] for f in scene["floors"]] == pytest.approx(h.floor_heights, abs=0.05)


def test_instance_faces_match_ground_truth(built):
    """Per-face ids (MP3D _semantic.ply; HM3D sampled from the id texture) give each object its triangles."""
    homes, _, build = built
    for h in homes:
        loaded = load_scene(build / "scenes" / h.env_id / "scene.json")
        sem = loaded.semantic
        fid = sem.face_instance if h.source == "mp3d" else sem.face_instance_estimate
        counts = np.bincount(fid, minlength=max(o.instance_id for o in h.objects) + 1)
        assert {o.instance_id: int(counts[o.instance_id]) for o in h.objects} == \
               {o.instance_id: o.triangles for o in h.objects}, h.env_id
        if h.source == "hm3d":
            listed = {o.instance_id for o in h.objects}
            present = set(np.unique(np.concatenate([t.ravel() for t in sem.id_textures]))) - {0}
            assert present <= listed
