"""MP3D as the lab saw it, end to end on a demo home written in the Matterport3DSimulator's layout (skybox faces
rendered by the raycast renderer from the home): scan -> viewpoints -> render --backend skybox -> detect (semantic
by ray casting the segmentation mesh, and reverie-bboxes) -> filter -> pair; the 36 views against direct raycast
renders of the same home at the same poses; the released connectivity files through the whole chain."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.records import View, Viewpoint
from ltrrie.core.views import read_depth, read_instances, read_rgb
from ltrrie.sources import discover, load_scene, mp3d
from ltrrie.sources.formats import skybox as sb
from ltrrie.stages.render.raycast import RaycastBackend
from ltrrie.stages.render.skybox import SkyboxBackend
from ltrrie.stages.render.skybox_lookup import camera_rays, face_coordinates
from ltrrie.synth.demo import generate

from test_mp3d_skybox_math import REFERENCE, _world_direction_faces

SEED = 5


@pytest.fixture(scope="module")
def homes(tmp_path_factory):
    """The same demo MP3D home twice: habitat layout (the mesh, for direct renders) and the simulator's layout."""
    root = tmp_path_factory.mktemp("e2e")
    hab = generate(root / "hab", hm3d=0, mp3d=1, seed=SEED)[0]
    pano = generate(root / "pano", hm3d=0, mp3d=1, seed=SEED, mp3d_panoramas=True, skybox_size=1024,
                    panoramas_per_floor=2)[0]
    assert hab.env_id == pano.env_id
    return root, hab, pano


@pytest.fixture(scope="module")
def build(homes):
    root, hab, pano = homes
    b = root / "build"
    assert main(["scan", str(root / "pano"), "--out", str(b), "--quiet"]) == 0
    assert main(["viewpoints", str(b), "--quiet"]) == 0
    assert main(["render", str(b), "--backend", "skybox", "--options", "views=all", "depth_from_mesh=true",
                 "--quiet"]) == 0
    return b, pano.env_id


def _away_from_seams(T, pose, K, n: int, margin: float = 0.02) -> np.ndarray:
    d_P = camera_rays(K) @ np.asarray(T)[:3, :3].T @ np.asarray(pose)[:3, :3]
    _, u, v = face_coordinates(d_P, n)
    m = margin * n
    return (u > m) & (u < n - 1 - m) & (v > m) & (v < n - 1 - m)


def test_36_views_equal_direct_raycast_renders(homes):
    """Away from the face seams, a view from the skybox photos is the raycast render of the home at that pose, within
    JPEG noise and one resampling (a wrong face, orientation or pose would differ by tens of grey levels)."""
    root, hab, pano = homes
    direct = RaycastBackend(mp3d.load(next(mp3d.discover(root / "hab"))))
    loaded = next(r for r in discover(root / "pano")).load()
    sky = SkyboxBackend(loaded, SkyboxBackend.Options(views="all", depth_from_mesh=True))
    panos = loaded.extras["panoramas"][:2]
    vps = [Viewpoint(viewpoint_id=p.pano.image_id, env_id=pano.env_id, floor_index=0,
                     position=p.pano.position.tolist(), floor_height=0.0, yaw_deg=90.0) for p in panos]
    views, _ = sky.plan(vps)
    assert len(views) == 72 and [v.view_index for v in views[:36]] == list(range(36))
    diffs = []
    for v in views:
        T = np.asarray(v.camera_to_world)
        K = v.intrinsics.model_dump()
        a, b = sky.render_view(v), direct.render(K, T)
        away = _away_from_seams(T, sky.pose(v.viewpoint_id), K, 1024)
        assert away.mean() > 0.8
        diffs.append(np.abs(a.rgb.astype(int) - b.rgb).max(-1)[away])
        # ids and depth ray cast from the segmentation mesh are the habitat mesh's (the same triangles)
        assert (a.instances == b.instances).mean() > 0.999
        hit = (a.depth > 0) & (b.depth > 0)
        assert np.abs(a.depth - b.depth)[hit].max() < 1e-3
    d = np.concatenate(diffs)
    assert np.median(d) <= 2 and d.mean() <= 4 and (d <= 16).mean() >= 0.97, (np.median(d), d.mean())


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


def test_release_connectivity_heading_0_is_world_y(tmp_path):
    """The released 17DRP5sb8fy connectivity through scan, viewpoints and render: skyboxes painted with the world
    direction each texel looks along (using each panorama's real pose) give level views whose centre looks along
    world +y at heading 0 and +x at heading 90; panoramas without a skybox are reported and skipped."""
    scan = "17DRP5sb8fy"
    root = tmp_path / "data"
    conn_dir = root / "connectivity"
    conn_dir.mkdir(parents=True)
    shutil.copy(REFERENCE / f"{scan}_connectivity.json", conn_dir)
    entries = json.loads((REFERENCE / f"{scan}_connectivity.json").read_text())
    sky = root / "v1" / "scans" / scan / sb.SKYBOX_DIR
    painted = [e for e in entries if e["included"]][:3]
    for e in painted:
        pose = np.array(e["pose"], float).reshape(4, 4)
        sb.write_faces(sky, e["image_id"], _world_direction_faces(pose, 128), quality=100)
    b = tmp_path / "b"
    assert main(["scan", str(root), "--out", str(b), "--quiet"]) == 0
    report = read_jsonl(b / "scan_report.jsonl")[0]
    assert report["source"] == "mp3d-panoramas"
    skipped = [w for w in report["warnings"] if w.startswith("skipped")]
    assert len(skipped) == sum(e["included"] for e in entries) - 3
    assert main(["viewpoints", str(b), "--quiet"]) == 0
    assert main(["render", str(b), "--backend", "skybox", "--views", "level", "--quiet"]) == 0
    env = b / "scenes" / f"mp3d-{scan}"
    views = read_jsonl(env / "views.jsonl", View)
    assert sorted({v.viewpoint_id for v in views}) == sorted(e["image_id"] for e in painted)
    for v in views:
        if v.heading_deg not in (0.0, 90.0, 180.0, 270.0):
            continue
        centre = read_rgb(env / v.image)[236:244, 316:324].reshape(-1, 3).astype(float).mean(0)
        got = (centre - 128) / 127
        h = np.radians(v.heading_deg)
        assert np.allclose(got, [np.sin(h), np.cos(h), 0.0], atol=0.04), (v.view_id, got)
    loaded = load_scene(env / "scene.json")
    assert len(loaded.extras["panoramas"]) == 3


def test_build_config(homes, tmp_path):
    """pipelines/mp3d_panoramas.yaml on the demo panoramas: scan -> pair in one build, the lab's three views each."""
    from pathlib import Path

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
