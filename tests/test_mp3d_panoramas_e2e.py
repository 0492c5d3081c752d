"""MP3D as the lab saw it, end to end on a demo home written in the Matterport3DSimulator's layout (skybox faces
rendered by the raycast renderer from the home): the 36 views against direct raycast renders of the same home at the
same poses (the release's 1024-px faces); the released connectivity files through scan, viewpoints and render. The
chain scan -> viewpoints -> render --backend skybox -> detect (semantic by ray casting the segmentation mesh, and
reverie-bboxes) -> filter -> pair, the build config and a home without labels are test_mp3d_panoramas_build.py (a
file of its own, so that the two halves run on two workers)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from ltrrie.core.records import View, Viewpoint
from ltrrie.core.views import read_rgb
from ltrrie.sources import discover, load_scene, mp3d
from ltrrie.sources.formats import skybox as sb
from ltrrie.stages.render.raycast import RaycastBackend
from ltrrie.stages.render.skybox import SkyboxBackend
from ltrrie.stages.render.skybox_lookup import camera_rays, face_coordinates
from ltrrie.synth.demo import generate

from test_mp3d_skybox_math import REFERENCE, _world_direction_faces

SEED = 5


def make_homes(root, skybox_size: int):
    """The same demo MP3D home twice: habitat layout (the mesh, for direct renders) and the simulator's layout with
    ``skybox_size``-px faces."""
    hab = generate(root / "hab", hm3d=0, mp3d=1, seed=SEED)[0]
    pano = generate(root / "pano", hm3d=0, mp3d=1, seed=SEED, mp3d_panoramas=True, skybox_size=skybox_size,
                    panoramas_per_floor=2)[0]
    assert hab.env_id == pano.env_id
    return root, hab, pano


@pytest.fixture(scope="module")
def homes(tmp_path_factory):
    """The release's face size: the views are compared pixel by pixel with direct renders."""
    return make_homes(tmp_path_factory.mktemp("e2e"), 1024)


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
