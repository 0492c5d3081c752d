"""The ``mp3d-panoramas`` source on demo homes written in the Matterport3DSimulator's layout: discovery (auto and
named), the connectivity folder, and every bad input of the issue: an error naming the file and the panorama while
the other panoramas of the scan still load."""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from ltrrie.core.errors import InputError, LtrrieError
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.sources import discover, load_scene
from ltrrie.sources.formats import skybox as sb
from ltrrie.stages.scan import scan
from ltrrie.synth.demo import generate


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("pano")
    homes = generate(root / "raw", hm3d=1, mp3d=1, seed=3, mp3d_panoramas=True, skybox_size=64, panoramas_per_floor=3)
    return root / "raw", homes[1]


def _copy(demo, tmp_path):
    raw, home = demo
    dst = tmp_path / "raw"
    shutil.copytree(raw, dst)
    scan_dir = dst / "mp3d" / "v1" / "scans" / home.scene_id
    return dst, home, scan_dir, dst / "mp3d" / "connectivity" / f"{home.scene_id}_connectivity.json"


def test_demo_layout_is_the_simulators(demo):
    raw, home = demo
    scan_dir = raw / "mp3d" / "v1" / "scans" / home.scene_id
    assert not (raw / "mp3d" / home.scene_id).exists()  # the habitat layout is not written beside it
    conn = json.loads((raw / "mp3d" / "connectivity" / f"{home.scene_id}_connectivity.json").read_text())
    assert len(conn) == len(home.panoramas) and sum(not e["included"] for e in conn) == 1
    for e in conn:
        assert set(e) == {"image_id", "pose", "included", "visible", "unobstructed", "height"}
        assert len(e["pose"]) == 16 and len(e["visible"]) == len(conn) == len(e["unobstructed"])
        assert 1.45 <= e["height"] <= 1.6
        for i in range(6):
            img = cv2.imread(str(scan_dir / sb.SKYBOX_DIR / sb.face_file(e["image_id"], i)))
            assert img.shape == (64, 64, 3)
    unob = np.array([e["unobstructed"] for e in conn])
    vis = np.array([e["visible"] for e in conn])
    assert (vis == vis.T).all() and (unob <= vis).all() and unob.any()
    assert (scan_dir / "house_segmentations" / f"{home.scene_id}.house").is_file()
    assert (scan_dir / "house_segmentations" / f"{home.scene_id}.ply").is_file()


def test_auto_reads_the_scan_as_panoramas_once(demo, tmp_path):
    raw, home = demo
    refs = discover(raw)
    by_env = {r.env_id: r for r in refs}
    assert len(refs) == 2 and by_env[home.env_id].source == "mp3d-panoramas"
    report = scan(raw, tmp_path / "b")
    assert [r["status"] for r in report] == ["ok", "ok"], report
    rec = read_json(tmp_path / "b" / "scenes" / home.env_id / "scene.json")
    assert rec["source"] == "mp3d" and rec["reader"] == "mp3d-panoramas"
    assert rec["has_semantics"] and len(rec["objects"]) == len(home.objects)
    assert [f["source"] for f in rec["floors"]] == ["house"] * home.num_floors
    loaded = load_scene(tmp_path / "b" / "scenes" / home.env_id / "scene.json")
    panos = loaded.extras["panoramas"]
    assert sorted(p.pano.image_id for p in panos) == sorted(p.image_id for p in home.panoramas if p.included)
    assert loaded.extras["panorama_counts"]["excluded"] == 1
    assert all(p.face_size == 64 and p.kind == "faces" for p in panos)
    # the named source finds the same, and the mesh source still sees the scan as what it is (no colour mesh)
    assert [r.env_id for r in discover(raw, "mp3d-panoramas")] == [home.env_id]
    lines = read_jsonl(tmp_path / "b" / "scan_report.jsonl")
    assert all(not w.startswith("skipped") for line in lines for w in line["warnings"])


def test_connectivity_folder(demo, tmp_path):
    raw, home, scan_dir, conn = _copy(demo, tmp_path)
    elsewhere = tmp_path / "sim" / "connectivity"
    elsewhere.mkdir(parents=True)
    shutil.move(str(conn), elsewhere / conn.name)
    report = scan(raw, tmp_path / "b", source="mp3d-panoramas")
    assert report[0]["status"] == "error"
    assert report[0]["error"]["file"].endswith(f"connectivity/{home.scene_id}_connectivity.json")
    assert "--connectivity" in report[0]["error"]["reason"]
    report = scan(raw, tmp_path / "b", source="mp3d-panoramas", connectivity=elsewhere)
    assert report[0]["status"] == "ok", report
    rec = read_json(tmp_path / "b" / "scenes" / home.env_id / "scene.json")
    assert rec["files"]["connectivity"] == str(elsewhere / conn.name)
    with pytest.raises(InputError, match="--connectivity: not a folder"):
        scan(raw, tmp_path / "c", connectivity=tmp_path / "nothing")
    with pytest.raises(LtrrieError,
                       match=r"connectivty belong to none of the sources .* \(their options: connectivity\)"):
        discover(raw, connectivty=str(elsewhere))


def test_bad_inputs_name_file_and_pano_and_the_others_load(demo, tmp_path):
    raw, home, scan_dir, conn_path = _copy(demo, tmp_path)
    sky = scan_dir / sb.SKYBOX_DIR
    conn = json.loads(conn_path.read_text())
    included = [e["image_id"] for e in conn if e["included"]]
    a, b, c, d = included[:4]
    (sky / sb.face_file(a, 2)).unlink()  # a missing face
    cv2.imwrite(str(sky / sb.face_file(b, 5)), np.zeros((48, 48, 3), np.uint8))  # a face of the wrong size
    for e in conn:
        if e["image_id"] == c:
            e["pose"] = e["pose"][:15]  # not 16 numbers
        if e["image_id"] == d:
            e["pose"] = [2 * v for v in e["pose"][:11]] + e["pose"][11:]  # not a rotation
    ghost = dict(conn[0], image_id="0123456789abcdef0123456789abcdef")  # in the connectivity file, no skybox
    conn.append(ghost)
    for e in conn:
        e["visible"] = e["visible"][:len(conn) - 1] + [False]
        e["unobstructed"] = e["unobstructed"][:len(conn) - 1] + [False]
    conn_path.write_text(json.dumps(conn))
    report = scan(raw, tmp_path / "b", source="mp3d-panoramas")
    assert report[0]["status"] == "ok", report
    warnings = report[0]["warnings"]
    expect = {a: (str(sky / sb.face_file(a, 2)), "skybox face missing"),
              b: (str(sky / sb.face_file(b, 5)), "is 48x48, face 0 is 64x64"),
              c: (str(conn_path), "pose has 15 numbers, expected 16"),
              d: (str(conn_path), "not a rotation"),
              ghost["image_id"]: (str(sky / sb.face_file(ghost["image_id"], 0)), "skybox face missing")}
    for pano, (file, words) in expect.items():
        hits = [w for w in warnings if f"panorama {pano}" in w]
        assert len(hits) == 1, (pano, warnings)
        assert file in hits[0] and words in hits[0], hits[0]
    loaded = load_scene(tmp_path / "b" / "scenes" / home.env_id / "scene.json")
    got = sorted(p.pano.image_id for p in loaded.extras["panoramas"])
    assert got == sorted(set(included) - {a, b, c, d})
    counts = loaded.extras["panorama_counts"]
    assert (counts["broken_entries"], counts["no_skybox"], counts["bad_skybox"]) == (2, 2, 1)


def test_no_panorama_loads_is_an_error(demo, tmp_path):
    raw, home, scan_dir, conn_path = _copy(demo, tmp_path)
    shutil.rmtree(scan_dir / sb.SKYBOX_DIR)
    (scan_dir / sb.SKYBOX_DIR).mkdir()
    report = scan(raw, tmp_path / "b", source="mp3d-panoramas")
    assert report[0]["status"] == "error"
    assert report[0]["error"]["file"] == str(conn_path) and "no panorama of" in report[0]["error"]["reason"]
    assert "skybox face missing" in report[0]["error"]["reason"]


def test_still_zipped(demo, tmp_path):
    raw, home, scan_dir, _ = _copy(demo, tmp_path)
    shutil.rmtree(scan_dir / sb.SKYBOX_DIR)
    (scan_dir / f"{sb.SKYBOX_DIR}.zip").write_bytes(b"PK\x05\x06" + bytes(18))
    report = scan(raw, tmp_path / "b", source="mp3d-panoramas")
    assert report[0]["status"] == "error" and "still zipped" in report[0]["error"]["reason"]


def test_small_strip_stands_in(demo, tmp_path):
    raw, home, scan_dir, conn_path = _copy(demo, tmp_path)
    sky = scan_dir / sb.SKYBOX_DIR
    pano = next(e["image_id"] for e in json.loads(conn_path.read_text()) if e["included"])
    faces = sb.read_skybox(sb.find_skybox(sky, pano))
    cv2.imwrite(str(sky / sb.small_file(pano)), sb.small_strip(faces, 32)[..., ::-1])
    for i in range(6):
        (sky / sb.face_file(pano, i)).unlink()
    report = scan(raw, tmp_path / "b", source="mp3d-panoramas")
    assert report[0]["status"] == "ok" and not any(pano in w for w in report[0]["warnings"])
    loaded = load_scene(tmp_path / "b" / "scenes" / home.env_id / "scene.json")
    p = next(p for p in loaded.extras["panoramas"] if p.pano.image_id == pano)
    assert (p.kind, p.face_size) == ("small", 32)


def test_without_house_floors_from_connectivity(demo, tmp_path):
    raw, home, scan_dir, conn_path = _copy(demo, tmp_path)
    shutil.rmtree(scan_dir / "house_segmentations")
    report = scan(raw, tmp_path / "b", source="mp3d-panoramas")
    assert report[0]["status"] == "ok", report
    rec = read_json(tmp_path / "b" / "scenes" / home.env_id / "scene.json")
    assert not rec["objects"] and not rec["has_semantics"]
    assert [f["source"] for f in rec["floors"]] == ["given"] * home.num_floors
    for f, want in zip(rec["floors"], home.floor_heights):
        assert f["height"] == pytest.approx(want, abs=0.05)
    assert any("no objects" in w for w in report[0]["warnings"])
