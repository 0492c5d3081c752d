"""Viewpoints and renders of the demo homes (HM3D layout: id textures on the semantic glb; MP3D layout: a separate
semantic PLY with per-face object ids), through the real files: demo-scenes -> scan -> viewpoints -> render."""
import json

import numpy as np
import pytest

from tests.test_render import _pixel_rays_from_record, _trimesh_first_hits

demo = pytest.importorskip("ltrrie.synth.demo")


@pytest.fixture(scope="module")
def demo_build(tmp_path_factory):
    from ltrrie.cli import main

    root = tmp_path_factory.mktemp("demo-render")
    homes = demo.generate(root / "raw", hm3d=1, mp3d=1, seed=11, size="small")
    build = root / "build"
    assert main(["scan", str(root / "raw"), "--out", str(build)]) == 0
    assert main(["viewpoints", str(build), "--per-floor", "3", "--seed", "2", "--width", "160", "--height", "120",
                 "--quiet"]) == 0
    assert main(["render", str(build), "--quiet"]) == 0  # with the camera the viewpoints were aimed with
    return build, homes


def _views(env):
    return [json.loads(x) for x in (env / "views.jsonl").read_text().splitlines()]


def test_every_floor_has_viewpoints_and_views(demo_build):
    build, homes = demo_build
    for h in homes:
        env = build / "scenes" / h.env_id
        vps = [json.loads(x) for x in (env / "viewpoints.jsonl").read_text().splitlines()]
        assert {v["floor_index"] for v in vps} == set(range(h.num_floors))
        for v in vps:
            assert v["floor_height"] == pytest.approx(h.floor_heights[v["floor_index"]], abs=0.1)
        assert len(_views(env)) == 3 * len(vps)
        for k in range(h.num_floors):
            assert (env / f"topdown_floor{k}.png").exists()


def test_instance_ids_are_scene_objects_and_aimed_objects_are_seen(demo_build):
    from ltrrie.core.views import read_instances

    build, homes = demo_build
    for h in homes:
        env = build / "scenes" / h.env_id
        scene = json.loads((env / "scene.json").read_text())
        known = {o["instance_id"] for o in scene["objects"]} | {0}
        aimed_seen = aimed = 0
        for v in _views(env):
            ids = read_instances(env / v["instances"], v["instances_encoding"])
            assert set(np.unique(ids)) <= known
            assert (ids > 0).mean() > 0.5  # walls, floors and furniture are annotated too
            if v["yaw_offset_deg"] == 0:
                aimed += 1
                aimed_seen += v["aimed_instance_id"] in ids
        assert aimed_seen >= 0.8 * aimed, h.env_id


def test_hm3d_ids_are_the_texels_at_the_hit_uv(demo_build):
    """Independent of the renderer: trimesh-based hits on the semantic mesh, uv from the barycentrics, the id
    texture's nearest texel (the loader's decoded ids)."""
    from ltrrie.core.records import Scene
    from ltrrie.core.views import read_instances
    from ltrrie.sources import load_scene

    build, homes = demo_build
    h = next(h for h in homes if h.source == "hm3d")
    env = build / "scenes" / h.env_id
    loaded = load_scene(Scene.model_validate_json((env / "scene.json").read_text()))
    sem = loaded.semantic
    m = sem.mesh
    rng = np.random.default_rng(0)
    checked = agree = 0
    for v in _views(env)[:6]:
        ids = read_instances(env / v["instances"], v["instances_encoding"])
        rows, cols = rng.integers(0, v["height"], 25), rng.integers(0, v["width"], 25)
        o, d, _ = _pixel_rays_from_record(v, rows, cols)
        t, f = _trimesh_first_hits(m.vertices, m.faces, o, d)
        for i in np.flatnonzero(np.isfinite(t)):
            p = o[i] + t[i] * d[i]
            a, b, c = np.asarray(m.vertices)[m.faces[f[i]]]
            w = np.linalg.lstsq(np.stack([a - c, b - c], 1), p - c, rcond=None)[0]
            bary = np.array([w[0], w[1], 1 - w[0] - w[1]])
            uv = bary @ np.asarray(m.uv)[m.faces[f[i]]]
            tex = sem.id_textures[int(m.face_texture[f[i]])]
            H, W = tex.shape
            want = tex[int(np.floor((1 - uv[1]) * H)) % H, int(np.floor(uv[0] * W)) % W]
            checked += 1
            agree += ids[rows[i], cols[i]] == want
    assert checked > 100 and agree >= 0.97 * checked  # a pixel on an edge between two objects may go either way


def test_mp3d_depth_matches_an_independent_cast(demo_build):
    from ltrrie.core.records import Scene
    from ltrrie.core.views import read_depth
    from ltrrie.sources import load_scene

    build, homes = demo_build
    h = next(h for h in homes if h.source == "mp3d")
    env = build / "scenes" / h.env_id
    loaded = load_scene(Scene.model_validate_json((env / "scene.json").read_text()))
    rng = np.random.default_rng(1)
    for v in _views(env)[:4]:
        depth = read_depth(env / v["depth"])
        rows, cols = rng.integers(0, v["height"], 30), rng.integers(0, v["width"], 30)
        o, d, axis = _pixel_rays_from_record(v, rows, cols)
        t, _ = _trimesh_first_hits(loaded.color.vertices, loaded.color.faces, o, d)
        want = np.where(np.isfinite(t), t * (d @ axis), 0.0)
        assert np.abs(depth[rows, cols] - want).max() <= 0.0011
