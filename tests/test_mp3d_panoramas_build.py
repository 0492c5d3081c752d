"""MP3D as the lab saw it, the chain on a demo home in the Matterport3DSimulator's layout: scan -> viewpoints ->
render --backend skybox -> detect (semantic by ray casting the segmentation mesh, and reverie-bboxes) -> filter ->
pair, pipelines/mp3d_panoramas.yaml, and the home without its labels. Nothing here reads a face's pixels closely (the
views' ids and depth are ray cast from the meshes, the boxes come from the ids), so the faces are 256 px; the views
against direct renders at the release's 1024 px are test_mp3d_panoramas_e2e.py."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.records import View, Viewpoint
from ltrrie.core.views import read_depth, read_instances, read_rgb
from ltrrie.sources import mp3d
from ltrrie.sources.formats import skybox as sb
from ltrrie.stages.render.raycast import RaycastBackend

from test_mp3d_panoramas_e2e import make_homes


@pytest.fixture(scope="module")
def homes(tmp_path_factory):
    return make_homes(tmp_path_factory.mktemp("e2e"), 256)


@pytest.fixture(scope="module")
def build(homes):
    root, hab, pano = homes
    b = root / "build"
    assert main(["scan", str(root / "pano"), "--out", str(b), "--quiet"]) == 0
    assert main(["viewpoints", str(b), "--quiet"]) == 0
    assert main(["render", str(b), "--backend", "skybox", "--options", "views=all", "depth_from_mesh=true",
                 "--quiet"]) == 0
    return b, pano.env_id


def test_views_records_and_files(build, homes):
    b, env_id = build
    _, _, pano = homes
    env = b / "scenes" / env_id
    views = read_jsonl(env / "views.jsonl", View)
    vps = read_jsonl(env / "viewpoints.jsonl", Viewpoint)
    included = [p for p in pano.panoramas if p.included]
    assert sorted(v.viewpoint_id for v in vps) == sorted(p.image_id for p in included)
    assert len(views) == 36 * len(vps)
    K = sb.view_intrinsics()
    for v in views:
        k = v.view_index
        h, e = sb.view_heading_elevation(k)
        assert (v.heading_deg, v.elevation_deg) == (h, e) and v.view_id == f"{v.viewpoint_id}_id{k:02d}"
        assert v.lab_image_name == f"{pano.scene_id}/{v.viewpoint_id}/id{k:02d}.jpg"
        assert v.intrinsics.model_dump() == pytest.approx(K) and (v.width, v.height) == (640, 480)
        vp = next(p for p in vps if p.viewpoint_id == v.viewpoint_id)
        assert np.allclose(np.asarray(v.camera_to_world), sb.view_camera_to_world(h, e, vp.position))
        assert v.renderer == "skybox" and v.depth and v.instances
    one = views[len(views) // 2]
    assert read_rgb(env / one.image).shape == (480, 640, 3)
    assert read_depth(env / one.depth).max() > 0.3
    assert read_instances(env / one.instances, one.instances_encoding).max() > 0
    camera = read_json(env / "camera.json")
    assert (camera["width"], camera["height"], round(camera["hfov_deg"], 2)) == (640, 480, 75.18)


def test_aimed_views_are_the_papers_three(build, tmp_path):
    b, env_id = build
    shutil.copytree(b, tmp_path / "b")
    assert main(["render", str(tmp_path / "b"), "--backend", "skybox", "--quiet"]) == 0  # views: aimed
    env = tmp_path / "b" / "scenes" / env_id
    vps = {v.viewpoint_id: v for v in read_jsonl(env / "viewpoints.jsonl", Viewpoint)}
    views = read_jsonl(env / "views.jsonl", View)
    aimed = [v for v in vps.values() if v.aimed_instance_id is not None]
    assert aimed, "no panorama of the demo home sees an object"
    for vp in vps.values():
        mine = [v for v in views if v.viewpoint_id == vp.viewpoint_id]
        if vp.aimed_instance_id is None:
            assert sorted(v.view_index for v in mine) == list(range(12, 24))  # the level views, said in the counts
            continue
        assert [v.elevation_deg for v in mine] == [0.0, 0.0, 0.0]
        centre = mine[0]
        want = sb.heading_of_yaw(vp.yaw_deg)
        off = (centre.heading_deg - want + 180) % 360 - 180
        assert abs(off) <= 15.0 + 1e-6  # the level view nearest the object's direction
        assert [(v.heading_deg - centre.heading_deg) % 360 for v in mine[1:]] == [300.0, 60.0]
        assert [v.yaw_offset_deg for v in mine] == [0.0, 60.0, -60.0]
    assert all(v.depth is None and v.instances for v in views)  # ids by default, depth only when asked
    # the default chain on views without depth: detect, filter, pair
    for cmd in (["detect", "--detector", "semantic"], ["filter"], ["pair"]):
        assert main([cmd[0], str(tmp_path / "b"), *cmd[1:], "--quiet"]) == 0, cmd
    dropped = read_jsonl(env / "dropped.jsonl")
    assert not any(d["reason"] == "artifact" for d in dropped)
    assert read_jsonl(env / "candidates.jsonl")


def _semantic_boxes(env) -> dict:
    return {(d["view_id"], d["instance_id"]): d for d in read_jsonl(env / "detections.jsonl")}


def test_semantic_boxes_match_the_instance_images(build, homes):
    """(b): the semantic detector on the skybox views; each box is the tight box of its instance in the ray-cast
    instance image, and the habitat mesh rendered directly at that pose puts the object in the same box."""
    b, env_id = build
    root, _, _ = homes
    assert main(["detect", str(b), "--detector", "semantic", "--quiet"]) == 0
    env = b / "scenes" / env_id
    dets = list(_semantic_boxes(env).values())
    assert len(dets) > 20
    views = {v.view_id: v for v in read_jsonl(env / "views.jsonl", View)}
    direct = RaycastBackend(mp3d.load(next(mp3d.discover(root / "hab"))))
    checked = 0
    for d in dets[:: max(1, len(dets) // 25)]:
        v = views[d["view_id"]]
        ids = read_instances(env / v.instances, v.instances_encoding)
        rows, cols = np.nonzero(ids == d["instance_id"])
        assert d["bbox"] == [cols.min(), rows.min(), cols.max() + 1, rows.max() + 1]
        ref = direct.render(v.intrinsics.model_dump(), np.asarray(v.camera_to_world)).instances
        r2, c2 = np.nonzero(ref == d["instance_id"])
        assert np.abs(np.array(d["bbox"]) - [c2.min(), r2.min(), c2.max() + 1, r2.max() + 1]).max() <= 1
        checked += 1
    assert checked >= 10


def _reverie_files(env, scan: str, views: dict, dets: list, out) -> dict:
    """REVERIE's two layouts written from ground-truth boxes: BBoxes.json and the v1 per-viewpoint files."""
    big: dict = {}
    for d in dets:
        v = views[d["view_id"]]
        x0, y0, x1, y1 = d["bbox"]
        e = big.setdefault(f"{scan}_{v.viewpoint_id}", {}).setdefault(
            str(d["instance_id"] - 1), {"name": d["class"], "visible_pos": [], "bbox2d": []})
        e["visible_pos"].append(v.view_index)
        e["bbox2d"].append([x0, y0, x1 - x0, y1 - y0])
    out.mkdir(parents=True, exist_ok=True)
    (out / "BBoxes.json").write_text(json.dumps(big))
    v1 = out / "BBox"
    v1.mkdir()
    for key, objs in big.items():
        (v1 / f"{key}.json").write_text(json.dumps({key.split("_", 1)[1]: objs}))
    return big


def test_reverie_boxes_both_layouts(build, tmp_path):
    """(a): BBoxes.json and the v1 per-viewpoint files; objId = .house index = instance id - 1, class from the
    .house category; then filter and pair run unchanged."""
    b, env_id = build
    work = tmp_path / "b"
    shutil.copytree(b, work)
    env = work / "scenes" / env_id
    if not (env / "detections.jsonl").exists():
        assert main(["detect", str(work), "--detector", "semantic", "--quiet"]) == 0
    sem = _semantic_boxes(env)
    views = {v.view_id: v for v in read_jsonl(env / "views.jsonl", View)}
    scene = read_json(env / "scene.json")
    _reverie_files(env, scene["scene_id"], views, list(sem.values()), tmp_path / "reverie")
    for file in (tmp_path / "reverie" / "BBoxes.json", tmp_path / "reverie" / "BBox"):
        assert main(["detect", str(work), "--detector", "reverie-bboxes", "--options", f"file={file}",
                     "--quiet"]) == 0
        got = _semantic_boxes(env)
        assert set(got) == set(sem)
        for key, d in got.items():
            assert d["bbox"] == sem[key]["bbox"] and d["class"] == sem[key]["class"] and d["role"] == sem[key]["role"]
            assert d["detector"] == "reverie-bboxes"
    assert main(["filter", str(work), "--quiet"]) == 0
    assert main(["pair", str(work), "--quiet"]) == 0
    pairs = read_jsonl(work / "scenes" / env_id / "pairs.jsonl")
    assert pairs and all(p["source"] == "mp3d" for p in pairs)


def test_reverie_bad_files(build, tmp_path):
    b, env_id = build
    work = tmp_path / "b"
    shutil.copytree(b, work)
    bad = tmp_path / "BBoxes.json"
    pano = read_jsonl(work / "scenes" / env_id / "viewpoints.jsonl")[0]["viewpoint_id"]
    scan = read_json(work / "scenes" / env_id / "scene.json")["scene_id"]
    for content, words in (
            ({f"{scan}_{pano}": {"3": {"name": "chair", "visible_pos": [1, 2], "bbox2d": [[0, 0, 5, 5]]}}},
             "visible_pos and bbox2d must be lists of one length"),
            ({f"{scan}_{pano}": {"3": {"name": "chair", "visible_pos": [40], "bbox2d": [[0, 0, 5, 5]]}}},
             "view index 40 outside 0..35"),
            ({f"{scan}_{pano}": {"3": {"name": "chair", "visible_pos": [1], "bbox2d": [[0, 0, 5]]}}},
             "is not [x, y, w, h]"),
            ([1, 2], "a REVERIE box file is a JSON object")):
        bad.write_text(json.dumps(content))
        rc = main(["detect", str(work), "--detector", "reverie-bboxes", "--options", f"file={bad}", "--quiet"])
        assert rc != 0
        from ltrrie.stages.detect.reverie_bboxes import read_reverie_boxes

        with pytest.raises(Exception) as e:
            read_reverie_boxes(bad)
        assert str(bad) in str(e.value) and words in str(e.value)


def test_build_config(homes, tmp_path):
    """pipelines/mp3d_panoramas.yaml on the demo panoramas: scan -> pair in one build, the lab's three views each."""
    root, _, pano = homes
    cfg = Path(__file__).resolve().parents[1] / "pipelines" / "mp3d_panoramas.yaml"
    out = tmp_path / "build"
    rc = main(["build", str(cfg), "--out", str(out), "--quiet", "--workers", "1",
               "--set", f"scenes.0.root={root / 'pano'}",
               "--set", f"scenes.0.connectivity={root / 'pano' / 'mp3d' / 'connectivity'}"])
    assert rc == 0
    views = read_jsonl(out / "scenes" / pano.env_id / "views.jsonl", View)
    assert views and all(v.renderer == "skybox" and v.elevation_deg == 0.0 for v in views)
    pairs = read_jsonl(out / "pairs.jsonl")
    assert pairs and {p["env_id"] for p in pairs} == {pano.env_id}


def test_without_labels_geometry_aim_else_level(homes, tmp_path):
    """No .house: the segmentation mesh is geometry only, so panoramas aim at the segments standing in the room (the
    unlabelled scenes' aim) and give the paper's three views; with no mesh either, the 12 level views, said so."""
    root, _, pano = homes
    raw = tmp_path / "raw"
    shutil.copytree(root / "pano", raw)
    seg = raw / "mp3d" / "v1" / "scans" / pano.scene_id / "house_segmentations"
    (seg / f"{pano.scene_id}.house").unlink()
    b = tmp_path / "b"
    assert main(["scan", str(raw), "--out", str(b), "--quiet"]) == 0
    assert main(["viewpoints", str(b), "--quiet"]) == 0
    env = b / "scenes" / pano.env_id
    vps = read_jsonl(env / "viewpoints.jsonl", Viewpoint)
    by_segment = [v for v in vps if v.aim_source == "geometry"]
    assert by_segment and all(v.aimed_segment_id and v.aimed_instance_id is None for v in by_segment)
    assert (env / "segments.jsonl").exists()
    assert main(["render", str(b), "--backend", "skybox", "--options", "depth_from_mesh=true", "--quiet"]) == 0
    views = read_jsonl(env / "views.jsonl", View)
    for vp in vps:
        n = sum(v.viewpoint_id == vp.viewpoint_id for v in views)
        assert n == (3 if vp.aim_source else 12)
    assert all(v.depth and v.instances is None for v in views)  # depth from the mesh, no ids without the .house

    shutil.rmtree(seg)
    b2 = tmp_path / "b2"
    assert main(["scan", str(raw), "--out", str(b2), "--quiet"]) == 0
    assert main(["viewpoints", str(b2), "--quiet"]) == 0
    vps = read_jsonl(b2 / "scenes" / pano.env_id / "viewpoints.jsonl", Viewpoint)
    assert vps and all(v.aim_source is None and v.aimed_instance_id is None for v in vps)
    assert main(["render", str(b2), "--backend", "skybox", "--quiet"]) == 0
    views = read_jsonl(b2 / "scenes" / pano.env_id / "views.jsonl", View)
    assert len(views) == 12 * len(vps) and all(v.elevation_deg == 0.0 for v in views)
    rc = main(["render", str(b2), "--backend", "skybox", "--options", "depth_from_mesh=true", "--quiet"])
    assert rc == 2  # bad input: no mesh to cast depth from, named
