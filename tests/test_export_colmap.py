"""ltrrie export-colmap: read the project back with pycolmap and compare poses and intrinsics."""
from __future__ import annotations

import json

import numpy as np

from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from ltrrie.core.layout import env_dir
from ltrrie.core.records import View

from test_ingest_fixtures import home, write_rendered_env  # noqa: F401  (home is a fixture)


def test_colmap_model_has_the_views_poses(tmp_path, home):
    import pycolmap

    build = tmp_path / "b"
    poses = write_rendered_env(build, "home", home, n=4, depth=False)
    out = tmp_path / "colmap"
    assert main(["export-colmap", str(build), "home", "--out", str(out), "--text"]) == 0
    views = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    for fmt in ("bin", "txt"):
        assert (out / "sparse" / "0" / f"images.{fmt}").exists()
    rec = pycolmap.Reconstruction(out / "sparse" / "0")
    assert rec.num_reg_images() == 4 and rec.num_cameras() == 1 and rec.num_points3D() == 0
    by_name = {im.name: im for im in rec.images.values()}
    for v, T in zip(views, poses):
        im = by_name[f"{v.view_id}.jpg"]
        w2c = np.eye(4)
        w2c[:3, :4] = im.cam_from_world().matrix()
        np.testing.assert_allclose(np.linalg.inv(w2c), T, atol=1e-9)  # COLMAP stores world -> camera
        np.testing.assert_allclose(im.projection_center(), T[:3, 3], atol=1e-9)
        cam = rec.cameras[im.camera_id]
        assert cam.model.name == "PINHOLE" and (cam.width, cam.height) == (320, 240)
        i = v.intrinsics
        np.testing.assert_allclose(cam.params, [i.fx, i.fy, i.cx, i.cy])  # same pixel convention, no shift
        assert (out / "images" / im.name).read_bytes() == (env_dir(build, "home") / v.image).read_bytes()
    marker = json.loads((out / "ltrrie_export.json").read_text())
    assert marker["scale_known"] and marker["env_id"] == "home"


def test_a_world_point_projects_to_the_same_pixel_in_ltrrie_and_colmap(tmp_path, home):
    import pycolmap

    from ltrrie.core.frames import project

    build = tmp_path / "b"
    write_rendered_env(build, "home", home, n=2, depth=False)
    main(["export-colmap", str(build), "home", "--out", str(tmp_path / "c")])
    rec = pycolmap.Reconstruction(tmp_path / "c" / "sparse" / "0")
    v = read_jsonl(env_dir(build, "home") / "views.jsonl", View)[0]
    im = next(i for i in rec.images.values() if i.name == f"{v.view_id}.jpg")
    T = np.asarray(v.camera_to_world)
    X = T[:3, 3] + T[:3, :3] @ np.array([0.4, -0.3, 2.0])
    uv, _ = project(X[None], T, v.intrinsics.model_dump())
    np.testing.assert_allclose(im.project_point(X), uv[0], atol=1e-6)
