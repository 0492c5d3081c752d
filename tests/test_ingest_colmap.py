"""ltrrie ingest colmap: a model written by export-colmap round-trips to the same poses; other camera models are
undistorted to pinhole, or taken as pinhole where their distortion is all zero."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.layout import env_dir
from ltrrie.core.records import Scene, View

from test_ingest_fixtures import home, write_rendered_env  # noqa: F401  (home is a fixture)


def test_export_colmap_round_trips_to_the_same_poses(tmp_path, home):
    build = tmp_path / "b"
    ids = ["f0-0002_r60", "f0-0002_0", "f0-0001_l60", "a", "b"]  # not in name order, as rendered ids need not be
    poses = write_rendered_env(build, "home", home, n=5, depth=False, view_ids=ids)
    proj = tmp_path / "proj"
    assert main(["export-colmap", str(build), "home", "--out", str(proj)]) == 0
    assert main(["ingest", "colmap", str(proj / "sparse" / "0"), str(proj / "images"), "--out", str(build),
                 "--env", "again", "--quiet"]) == 0
    a = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    b = read_jsonl(env_dir(build, "again") / "views.jsonl", View)
    assert len(b) == 5
    for va, vb, T in zip(a, b, poses):  # image id order is the exported view order
        np.testing.assert_allclose(np.asarray(vb.camera_to_world), T, atol=1e-9)
        assert vb.intrinsics == va.intrinsics
        assert vb.scale_known  # the export marker says metres
    scene = read_json(env_dir(build, "again") / "scene.json", Scene)
    assert scene.env_id == "again" and scene.scene_id == "proj" and not scene.has_semantics
    rep = json.loads((env_dir(build, "again") / "ingest_report.json").read_text())
    assert rep["image_to_view"][f"{a[0].view_id}.jpg"] == b[0].view_id


def test_project_folder_and_scale(tmp_path, home):
    build = tmp_path / "b"
    poses = write_rendered_env(build, "home", home, n=3, depth=False)
    proj = tmp_path / "proj"
    main(["export-colmap", str(build), "home", "--out", str(proj)])
    (proj / "ltrrie_export.json").unlink()  # a model from elsewhere: scale unknown unless given
    assert main(["ingest", "colmap", str(proj), str(proj / "images"), "--out", str(build), "--env", "u",
                 "--quiet"]) == 0
    assert not any(v.scale_known for v in read_jsonl(env_dir(build, "u") / "views.jsonl", View))
    assert main(["ingest", "colmap", str(proj), str(proj / "images"), "--out", str(build), "--env", "s",
                 "--scale", "2.0", "--quiet"]) == 0
    vs = read_jsonl(env_dir(build, "s") / "views.jsonl", View)
    assert all(v.scale_known for v in vs)
    np.testing.assert_allclose(np.asarray(vs[1].camera_to_world)[:3, 3], 2.0 * poses[1][:3, 3], atol=1e-9)


def test_missing_images_are_left_out_and_none_is_an_error(tmp_path, home, capsys):
    """A model whose images were culled afterwards: the missing one is left out with its reason and a note, the
    others ingest as before; a folder holding none of the model's images is one error naming it."""
    build = tmp_path / "b"
    poses = write_rendered_env(build, "home", home, n=4, depth=False)
    proj = tmp_path / "proj"
    assert main(["export-colmap", str(build), "home", "--out", str(proj)]) == 0
    views = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    gone = f"{views[1].view_id}.jpg"
    (proj / "images" / gone).unlink()
    assert main(["ingest", "colmap", str(proj), str(proj / "images"), "--out", str(build), "--env", "c",
                 "--quiet"]) == 0
    got = read_jsonl(env_dir(build, "c") / "views.jsonl", View)
    assert len(got) == 3
    for v, T in zip(got, [poses[0], poses[2], poses[3]]):
        np.testing.assert_allclose(np.asarray(v.camera_to_world), T, atol=1e-9)
    rep = json.loads((env_dir(build, "c") / "ingest_report.json").read_text())
    assert {"image": gone, "reason": "image file missing or unreadable"} in rep["dropped"]
    assert any("1 registered images are missing or unreadable" in n and gone in n for n in rep["notes"])
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["ingest", "colmap", str(proj), str(empty), "--out", str(build), "--env", "d", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(empty) in err and "none of the COLMAP model's 4 registered images is readable" in err


@pytest.mark.parametrize("name, how, n", [("cameras.bin", "keep", 40), ("cameras.bin", "keep", 4),
                                          ("images.bin", "drop", 30), ("points3D.bin", "drop", 5),
                                          ("images.bin", "pad", 3)])
def test_a_cut_or_padded_binary_model_file_is_an_error_naming_it(tmp_path, home, capsys, name, how, n):
    """COLMAP's reader does not check its binary files' lengths: a cameras.bin cut inside the parameters loaded
    with cy made equal to cx, silently. The records are walked first; a file that ends inside one, or goes on
    after the last, is one error naming it."""
    build = tmp_path / "b"
    write_rendered_env(build, "home", home, n=3, depth=False)
    proj = tmp_path / "proj"
    assert main(["export-colmap", str(build), "home", "--out", str(proj)]) == 0
    f = proj / "sparse" / "0" / name
    data = f.read_bytes()
    f.write_bytes({"keep": data[:n], "drop": data[:-n], "pad": data + bytes(n)}[how])
    assert main(["ingest", "colmap", str(proj), str(proj / "images"), "--out", str(build), "--env", "c",
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(f) in err and ("bytes after its" in err if how == "pad" else "truncated: it ends" in err)
    assert not (build / "scenes" / "c").exists()


def test_non_pinhole_cameras_are_undistorted(tmp_path, home):
    import pycolmap

    from ltrrie.interop.colmap import build_reconstruction

    build = tmp_path / "b"
    poses = write_rendered_env(build, "home", home, n=3, depth=False)
    views = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    rec = build_reconstruction(views)
    i = views[0].intrinsics
    radial = pycolmap.Reconstruction()
    radial.add_camera_with_trivial_rig(pycolmap.Camera(camera_id=1, model="SIMPLE_RADIAL", width=i.width,
                                                       height=i.height, params=[i.fx, i.cx, i.cy, -0.08]))
    for im in rec.images.values():
        radial.add_image_with_trivial_frame(pycolmap.Image(name=im.name, camera_id=1, image_id=im.image_id),
                                            im.cam_from_world())
    model = tmp_path / "model"
    model.mkdir()
    radial.write(model)
    images = tmp_path / "imgs"
    images.mkdir()
    for v in views:
        (images / f"{v.view_id}.jpg").write_bytes((env_dir(build, "home") / v.image).read_bytes())
    assert main(["ingest", "colmap", str(model), str(images), "--out", str(build), "--env", "u", "--quiet"]) == 0
    out = read_jsonl(env_dir(build, "u") / "views.jsonl", View)
    assert len(out) == 3
    for v, T in zip(out, poses):
        np.testing.assert_allclose(np.asarray(v.camera_to_world), T, atol=1e-9)  # undistortion keeps poses
        assert v.intrinsics.fx > 0 and (v.width, v.height) == (v.intrinsics.width, v.intrinsics.height)
    rep = json.loads((env_dir(build, "u") / "ingest_report.json").read_text())
    assert "undistorted to PINHOLE" in rep["notes"][0]


def test_missing_model_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "m").mkdir()
    assert main(["ingest", "colmap", str(tmp_path / "m"), str(tmp_path), "--out", str(tmp_path / "b"),
                 "--env", "e"]) == 2
    assert "not a COLMAP model" in capsys.readouterr().err


def _same_poses_model(tmp_path, build, name, model, params, text=False):
    """A model of the 'home' views' poses with one camera ``model`` (``params(intrinsics)``), written as text or
    binary, and a folder of their images; returns (model folder, images folder)."""
    import pycolmap

    from ltrrie.interop.colmap import build_reconstruction

    views = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    rec = build_reconstruction(views)
    i = views[0].intrinsics
    out = pycolmap.Reconstruction()
    out.add_camera_with_trivial_rig(pycolmap.Camera(camera_id=1, model=model, width=i.width, height=i.height,
                                                    params=params(i)))
    for im in rec.images.values():
        out.add_image_with_trivial_frame(pycolmap.Image(name=im.name, camera_id=1, image_id=im.image_id),
                                         im.cam_from_world())
    model_dir = tmp_path / name
    model_dir.mkdir()
    out.write_text(model_dir) if text else out.write(model_dir)
    assert (model_dir / ("cameras.txt" if text else "cameras.bin")).exists()
    images = tmp_path / "imgs"
    if not images.exists():
        images.mkdir()
        for v in views:
            (images / f"{v.view_id}.jpg").write_bytes((env_dir(build, "home") / v.image).read_bytes())
    return model_dir, images


ZERO_DISTORTION = {"OPENCV": lambda i: [i.fx, i.fy, i.cx, i.cy, 0.0, 0.0, 0.0, 0.0],
                   "SIMPLE_RADIAL": lambda i: [i.fx, i.cx, i.cy, 0.0]}


@pytest.mark.parametrize("text", [False, True], ids=["bin", "txt"])
@pytest.mark.parametrize("model", sorted(ZERO_DISTORTION))
def test_zero_distortion_cameras_are_pinhole(tmp_path, home, model, text):
    """An OPENCV / SIMPLE_RADIAL camera with all its distortion zero is a pinhole camera: its poses, intrinsics and
    images are taken as they are (COLMAP's undistorter would leave it under its model, and it used to fail)."""
    import pycolmap

    build = tmp_path / "b"
    poses = write_rendered_env(build, "home", home, n=3, depth=False)
    views = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    pin, images = _same_poses_model(tmp_path, build, "pinhole", "PINHOLE", lambda i: [i.fx, i.fy, i.cx, i.cy], text)
    zero, _ = _same_poses_model(tmp_path, build, "zero", model, ZERO_DISTORTION[model], text)
    for env, m in (("p", pin), ("z", zero)):
        assert main(["ingest", "colmap", str(m), str(images), "--out", str(build), "--env", env, "--scale", "2",
                     "--quiet"]) == 0
    out = read_jsonl(env_dir(build, "z") / "views.jsonl", View)
    assert len(out) == 3
    for v, src, T in zip(out, views, poses):
        expect = np.array(T)
        expect[:3, 3] *= 2.0
        np.testing.assert_allclose(np.asarray(v.camera_to_world), expect, atol=1e-9)
        assert v.intrinsics == src.intrinsics  # fx, fy, cx, cy as written (SIMPLE_RADIAL: fx == fy)
    # images as they are: the same files as from the PINHOLE model (undistorting would resample them)
    for vp, vz in zip(read_jsonl(env_dir(build, "p") / "views.jsonl", View), out):
        assert vp.intrinsics == vz.intrinsics and vp.camera_to_world == vz.camera_to_world
        assert (env_dir(build, "z") / vz.image).read_bytes() == (env_dir(build, "p") / vp.image).read_bytes()
    rep = json.loads((env_dir(build, "z") / "ingest_report.json").read_text())
    assert rep["camera_models"] == [model] and "have no distortion" in rep["notes"][0]
    kept = pycolmap.Reconstruction(env_dir(build, "z") / "colmap")
    assert kept.cameras[1].model.name == "PINHOLE"  # the kept model is pinhole, like the views
    assert kept.num_reg_images() == 3


def test_a_camera_still_not_pinhole_after_undistorting_is_an_input_error(tmp_path, home, capsys):
    """A fisheye camera without distortion is not a pinhole one, and COLMAP's undistorter leaves it so: an input
    error naming the cameras file and the camera, not a traceback."""
    from ltrrie.core.errors import InputError
    from ltrrie.sources.robot.colmap import ingest_colmap

    build = tmp_path / "b"
    write_rendered_env(build, "home", home, n=3, depth=False)
    model, images = _same_poses_model(tmp_path, build, "fish", "OPENCV_FISHEYE",
                                      lambda i: [i.fx, i.fy, i.cx, i.cy, 0.0, 0.0, 0.0, 0.0], text=True)
    assert main(["ingest", "colmap", str(model), str(images), "--out", str(build), "--env", "f", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "cameras.txt" in err and "camera 1 is OPENCV_FISHEYE" in err
    with pytest.raises(InputError) as e:
        ingest_colmap(model, images, build, "f2", quiet=True)
    assert e.value.path == str(model / "cameras.txt")
