"""ltrrie ingest photos: photos rendered in the textured home are posed by pycolmap on the CPU; the recovered
poses match the rendered ones up to a similarity transform."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core.frames import intrinsics_from_hfov
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.layout import env_dir
from ltrrie.core.records import Scene, View
from ltrrie.geometry.align import umeyama

from test_ingest_fixtures import look_at, home  # noqa: F401  (home is a fixture)


@pytest.fixture(scope="module")
def photo_folder(tmp_path_factory, home):
    """12 overlapping 640x480 photos of the demo home's largest room, taken walking 2.5 m across its south end,
    looking north along it and panning +-25 degrees. (Turning on the spot leaves COLMAP too little parallax for
    the focal length; facing bare walls leaves SIFT too little texture.)"""
    folder = tmp_path_factory.mktemp("photos")
    intr = intrinsics_from_hfov(640, 480, 60.0)
    poses = {}
    n = 12
    for k in range(n):
        p = home.at(0.2 + 0.6 * k / (n - 1), 0.08, 1.2 + 0.05 * (k % 3))
        a = math.radians(65 + 50 * ((k * 7) % n) / (n - 1))
        T = look_at(p, p + (4 * math.cos(a), 4 * math.sin(a), -0.4))
        rgb, _ = home.render(T, intr)
        name = f"IMG_{k:03d}.jpg"
        cv2.imwrite(str(folder / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
        poses[name] = T
    return folder, poses, intr


def test_photos_register_and_match_the_rendered_poses(tmp_path, photo_folder):
    import pycolmap

    folder, truth, intr = photo_folder
    build = tmp_path / "b"
    assert main(["ingest", "photos", str(folder), "--out", str(build), "--env", "flat", "--quiet",
                 "--max-features", "4096"]) == 0
    env = env_dir(build, "flat")
    views = read_jsonl(env / "views.jsonl", View)
    rep = json.loads((env / "ingest_report.json").read_text())
    assert len(views) >= 10  # most photos register
    assert not any(v.scale_known for v in views)
    assert read_json(env / "scene.json", Scene).source == "robot"
    view_to_name = {v: n for n, v in rep["image_to_view"].items()}
    est = np.array([np.asarray(v.camera_to_world) for v in views])
    ref = np.array([truth[view_to_name[v.view_id]] for v in views])
    s, R, t = umeyama(est[:, :3, 3], ref[:, :3, 3])
    centres = (s * est[:, :3, 3] @ R.T) + t
    spread = np.linalg.norm(ref[:, :3, 3] - ref[:, :3, 3].mean(0), axis=1).mean()
    err = np.linalg.norm(centres - ref[:, :3, 3], axis=1)
    assert err.max() < 0.03 * spread + 0.01, err  # camera centres within 1-3 cm
    def angle(Ra, Rb):
        return math.degrees(math.acos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))

    for i in range(len(est)):  # relative orientations (free of the alignment) within a degree
        for j in range(i + 1, len(est)):
            assert angle(est[i, :3, :3].T @ est[j, :3, :3], ref[i, :3, :3].T @ ref[j, :3, :3]) < 1.0
    for v in views:  # intrinsics close to the rendered ones (after undistortion to PINHOLE)
        assert abs(v.intrinsics.fx - intr["fx"]) / intr["fx"] < 0.03
    # the world is turned so that the cameras' mean up is +Z, as the rendered ones were
    ups = -est[:, :3, 1]
    assert np.mean(ups, axis=0)[2] > 0.99
    # the COLMAP model is kept beside the views, naming the environment's images
    kept = pycolmap.Reconstruction(env / "colmap")
    assert {im.name for im in kept.images.values() if im.has_pose} == {f"{v.view_id}.jpg" for v in views}
    assert kept.num_points3D() > 100


def test_scale_upright_and_the_kept_model(tmp_path, monkeypatch, home):
    """Without COLMAP's search (pose_photos is replaced by a known model, turned and shrunk by 0.5): --scale 2
    gives metric views, the world is turned Z-up, and the kept model re-ingests to the same views."""
    import pycolmap

    from ltrrie.interop.colmap import build_reconstruction
    from ltrrie.sources.robot import photos
    from ltrrie.sources.robot.colmap import ingest_colmap

    from test_ingest_fixtures import write_rendered_env

    poses = write_rendered_env(tmp_path / "src", "r", home, n=4, depth=False)
    views = read_jsonl(env_dir(tmp_path / "src", "r") / "views.jsonl", View)
    folder = tmp_path / "photos"
    folder.mkdir()
    for v in views:
        (folder / f"{v.view_id}.jpg").write_bytes((env_dir(tmp_path / "src", "r") / v.image).read_bytes())
    tilt = pycolmap.Rotation3d(np.array([0.4, -0.3, 1.1]))

    def fake_pose(photo_dir, names, work, **kw):
        rec = build_reconstruction(views)
        rec.transform(pycolmap.Sim3d(0.5, tilt, np.array([1.0, 2.0, 3.0])))
        return rec, {"registered": rec.num_reg_images()}

    monkeypatch.setattr(photos, "pose_photos", fake_pose)
    build = tmp_path / "b"
    assert main(["ingest", "photos", str(folder), "--out", str(build), "--env", "m", "--quiet", "--scale", "2"]) == 0
    env = env_dir(build, "m")
    got = read_jsonl(env / "views.jsonl", View)
    assert len(got) == 4 and all(v.scale_known for v in got)
    est = np.array([np.asarray(v.camera_to_world) for v in got])
    ref = np.array(poses)
    dist = lambda P: np.linalg.norm(P[:, None, :3, 3] - P[None, :, :3, 3], axis=-1)  # noqa: E731
    np.testing.assert_allclose(dist(est), dist(ref), atol=1e-6)  # metric again
    # Z-up again: the up directions (image -y) of the rendered cameras are recovered up to a turn about Z
    s, R, t = umeyama(est[:, :3, 3], ref[:, :3, 3])
    assert abs(s - 1) < 1e-6 and abs(R[2, 2] - 1) < 0.02
    ingest_colmap(env / "colmap", env / "images", build, "again")
    again = read_jsonl(env_dir(build, "again") / "views.jsonl", View)
    for a, b in zip(got, again):
        np.testing.assert_allclose(np.asarray(b.camera_to_world), np.asarray(a.camera_to_world), atol=1e-9)
        assert b.scale_known


def test_a_damaged_photo_is_left_out_and_other_files_are_named(tmp_path, monkeypatch, home, capsys):
    """One unreadable photo among the others (a file cut off while copying, another format under .jpg) is left out
    with its reason, and files that are not photos ltrrie reads (an iPhone's .heic) are named in a note; COLMAP is
    replaced by the known model, as above. With fewer than 3 readable photos it is one error naming them."""
    from ltrrie.interop.colmap import build_reconstruction
    from ltrrie.sources.robot import photos

    from test_ingest_fixtures import write_rendered_env

    write_rendered_env(tmp_path / "src", "r", home, n=4, depth=False)
    views = read_jsonl(env_dir(tmp_path / "src", "r") / "views.jsonl", View)
    folder = tmp_path / "photos"
    folder.mkdir()
    for v in views:
        (folder / f"{v.view_id}.jpg").write_bytes((env_dir(tmp_path / "src", "r") / v.image).read_bytes())
    (folder / "zz_cut.jpg").write_bytes(b"\xff\xd8\xff\xe0 not the rest of a JPEG")
    for name in ("IMG_1.HEIC", "IMG_2.heic", "notes.txt"):
        (folder / name).write_bytes(b"x")
    asked = []

    def fake_pose(photo_dir, names, work, **kw):
        asked.append(list(names))
        return build_reconstruction(views), {"registered": len(views)}

    monkeypatch.setattr(photos, "pose_photos", fake_pose)
    build = tmp_path / "b"
    assert main(["ingest", "photos", str(folder), "--out", str(build), "--env", "m", "--quiet"]) == 0
    assert asked == [sorted(f"{v.view_id}.jpg" for v in views)]  # COLMAP never sees the damaged file
    rep = json.loads((env_dir(build, "m") / "ingest_report.json").read_text())
    assert rep["photos"] == 5 and rep["views"] == 4
    assert {"image": "zz_cut.jpg", "reason": "not a readable image"} in rep["dropped"]
    notes = " | ".join(rep["notes"])
    assert "1 of 5 photos are not readable images and were left out: zz_cut.jpg" in notes
    assert ".heic 2" in notes and ".txt 1" in notes and "convert HEIC photos to JPEG" in notes
    for v in views[1:]:
        (folder / f"{v.view_id}.jpg").write_bytes(b"")
    assert main(["ingest", "photos", str(folder), "--out", str(build), "--env", "n", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "1 of 5 photos are readable images" in err and "zz_cut.jpg" in err and str(folder) in err


def test_too_few_photos_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "p").mkdir()
    assert main(["ingest", "photos", str(tmp_path / "p"), "--out", str(tmp_path / "b"), "--env", "e"]) == 2
    assert "at least 3" in capsys.readouterr().err


def test_the_same_photos_give_the_same_views_at_their_own_size(tmp_path, home):
    """9 photos 320x240 (three stops, three headings each, as the README's export-colmap folder): with several
    threads, two ingests write the same bytes (were 3 to 9 photos registered run to run: extraction threads
    numbered the photos in the order they finished, and each matching thread drew its own RANSAC samples), and the
    undistorted views keep the photos' size (were 319x239 or smaller)."""
    folder = tmp_path / "photos"
    folder.mkdir()
    intr = intrinsics_from_hfov(320, 240, 60.0)
    for k in range(3):
        p = home.at(0.25 + 0.25 * k, 0.15, 1.2)
        for yaw in (-60, 0, 60):
            a = math.radians(90 + yaw + 10 * k)
            rgb, _ = home.render(look_at(p, p + (4 * math.cos(a), 4 * math.sin(a), -0.3)), intr)
            cv2.imwrite(str(folder / f"s{k}_{yaw + 60:03d}.jpg"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    outs = []
    for run in range(2):
        build = tmp_path / f"b{run}"
        assert main(["ingest", "photos", str(folder), "--out", str(build), "--env", "p", "--quiet",
                     "--max-features", "1024", "--threads", "4"]) == 0
        env = env_dir(build, "p")
        views = read_jsonl(env / "views.jsonl", View)
        assert len(views) >= 3 and all((v.width, v.height) == (320, 240) for v in views)
        for v in views:
            assert cv2.imread(str(env / v.image)).shape[:2] == (240, 320)
        outs.append([(env / f).read_bytes() for f in ["views.jsonl", *(v.image for v in views)]])
    assert outs[0] == outs[1]


def test_quiet_leaves_colmap_errors_only(capfd):
    """`ingest photos|colmap --quiet`: COLMAP's own log (glog, written to the process's stderr by C++) keeps its
    errors and drops its warnings; without --quiet warnings show, with --verbose its INFO lines too; the level is
    put back afterwards."""
    import pycolmap

    from ltrrie.sources.robot.colmap import colmap_log

    assert pycolmap.logging.logtostderr or pycolmap.logging.alsologtostderr  # pycolmap: the log goes to stderr
    before = pycolmap.logging.minloglevel
    for kw, shown in (({"quiet": True}, {"ERROR"}), ({}, {"WARNING", "ERROR"}),
                      ({"verbose": True, "quiet": True}, {"INFO", "WARNING", "ERROR"})):
        with colmap_log(**kw):
            for level in ("info", "warning", "error"):
                getattr(pycolmap.logging, level)(f"ltrrie-test-{level.upper()}")
        assert pycolmap.logging.minloglevel == before
        err = capfd.readouterr().err
        assert {lv for lv in ("INFO", "WARNING", "ERROR") if f"ltrrie-test-{lv}" in err} == shown, (kw, err)
