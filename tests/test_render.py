"""The raycast renderer against independent references (trimesh ray casts, analytic texture lookups) and the
render command end to end on a generic mesh scene (scan -> viewpoints -> render)."""
import json
import math

import numpy as np
import pytest

from ltrrie.core.errors import InputError
from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov, project
from ltrrie.core.records import Scene
from ltrrie.core.plugins import UnknownPlugin
from ltrrie.stages.render import RENDERERS
from ltrrie.core.views import read_depth, read_instances
from ltrrie.stages.render.raycast import RaycastBackend
from ltrrie.synth.boxes import box_house, textured_quad, write_generic
from ltrrie.sources.base import LoadedScene, SemanticLayer, TexturedMesh


def _trimesh_first_hits(vertices, faces, origins, dirs):
    """Independent reference (no open3d/Embree): every ray against every triangle with trimesh's plane/line
    intersection and barycentric test; returns (distance along the unit ray, face index) of the first hit."""
    from trimesh.intersections import planes_lines
    from trimesh.triangles import normals, points_to_barycentric

    tris = np.asarray(vertices, float)[np.asarray(faces)]
    n, valid = normals(tris)
    best_t = np.full(len(origins), np.inf)
    best_f = np.full(len(origins), -1)
    fidx = np.flatnonzero(valid)
    for i, (o, d) in enumerate(zip(origins, dirs)):
        on, oo = n, tris[valid][:, 0]  # a normal and a point of each triangle's plane
        denom = on @ d
        ok = np.abs(denom) > 1e-12
        t = np.full(len(fidx), np.inf)
        t[ok] = np.einsum("ij,ij->i", oo[ok] - o, on[ok]) / denom[ok]
        front = ok & (t > 1e-9)
        if not front.any():
            continue
        pts, along, _ = planes_lines(oo[front], on[front], np.repeat(o[None], front.sum(), 0),
                                     np.repeat(d[None], front.sum(), 0), return_distance=True)
        assert along.all()
        bary = points_to_barycentric(tris[valid][front], pts)
        inside = (bary >= -1e-9).all(axis=1)
        if inside.any():
            cand = np.flatnonzero(front)[inside]
            k = int(np.argmin(t[cand]))
            best_t[i], best_f[i] = t[cand][k], fidx[cand[k]]
    return best_t, best_f


def _pixel_rays_from_record(view: dict, rows, cols):
    """World rays through pixel centres built from the view record's intrinsics and camera_to_world only."""
    K = view["intrinsics"]
    T = np.asarray(view["camera_to_world"], dtype=float)
    d_cam = np.stack([(cols + 0.5 - K["cx"]) / K["fx"], (rows + 0.5 - K["cy"]) / K["fy"], np.ones(len(rows))], 1)
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    d = d_cam @ T[:3, :3].T
    return np.repeat(T[:3, 3][None], len(rows), 0), d, T[:3, 2]


def test_registry_lists_known_renderers():
    assert {"raycast", "filament"} <= set(RENDERERS.names())
    assert RENDERERS.get("raycast") is RaycastBackend
    with pytest.raises(UnknownPlugin, match="known renderers: .*raycast"):
        RENDERERS.get("povray")


def test_depth_and_ids_match_trimesh_on_a_box_house():
    scene = box_house(2)
    be = RaycastBackend(scene)
    intr = intrinsics_from_hfov(160, 120, 60)
    T = camera_to_world_from_yaw([4.0, 3.0, 1.0], math.radians(150), math.radians(-10))
    r = be.render(intr, T)
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(0, 120, 300), rng.integers(0, 160, 300)
    view = {"intrinsics": intr, "camera_to_world": T.tolist()}
    o, d, axis = _pixel_rays_from_record(view, rows, cols)
    t, f = _trimesh_first_hits(scene.color.vertices, scene.color.faces, o, d)
    ok = np.isfinite(t)
    assert ok.mean() > 0.95
    want = t[ok] * (d[ok] @ axis)
    assert np.allclose(r.depth[rows[ok], cols[ok]], want, atol=1e-4)
    labels = scene.semantic.face_instance[f[ok]]
    got = r.instances[rows[ok], cols[ok]]
    assert (got == labels).mean() > 0.98  # pixels on an edge between two parts may go either way


def test_rgb_of_a_textured_quad_samples_the_right_texel():
    # 2x2 texture, row 0 = top of the image: top-left red, top-right green, bottom-left blue, bottom-right white
    tex = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    tex = np.repeat(np.repeat(tex, 32, 0), 32, 1)  # 64x64, so bilinear filtering changes nothing inside a quadrant
    scene = textured_quad(tex, size=2.0)
    be = RaycastBackend(scene)
    intr = intrinsics_from_hfov(200, 200, 90)
    T = camera_to_world_from_yaw([1.0, 1.0, 1.5], math.radians(90), math.radians(-90))  # looking straight down
    r = be.render(intr, T)
    # uv (0,0) is world (0,0) and the bottom-left of the image; u along +x, v along +y
    expect = {(0.5, 0.5): (0, 0, 255), (1.5, 0.5): (255, 255, 255), (0.5, 1.5): (255, 0, 0), (1.5, 1.5): (0, 255, 0)}
    for (x, y), colour in expect.items():
        uv, z = project(np.array([[x, y, 0.0]]), T, intr)
        col, row = int(uv[0, 0]), int(uv[0, 1])
        assert tuple(r.rgb[row, col]) == colour, (x, y)
        assert r.depth[row, col] == pytest.approx(1.5, abs=1e-4)


def test_rgb_bilinear_between_texel_centres():
    tex = np.zeros((1, 2, 3), np.uint8)
    tex[0, 1] = 200
    scene = textured_quad(tex, size=2.0)
    intr = intrinsics_from_hfov(200, 200, 90)
    T = camera_to_world_from_yaw([1.0, 1.0, 1.5], math.radians(90), math.radians(-90))
    r = RaycastBackend(scene).render(intr, T)
    # texel centres at u = 0.25 (0) and u = 0.75 (200); half way (u = 0.5, x = 1.0) is 100 (bilinear, wrapping)
    uv, _ = project(np.array([[1.0, 1.0, 0.0], [0.5, 1.0, 0.0], [1.5, 1.0, 0.0]]), T, intr)
    vals = [int(r.rgb[int(v), int(u), 0]) for u, v in uv]
    assert abs(vals[0] - 100) <= 8 and vals[1] <= 8 and vals[2] >= 192


def _grid_mesh(n: int, size: float = 2.0) -> TexturedMesh:
    """An n x n grid of quads on the square [0, size]^2 (z = 0), uv = xy / size."""
    g = np.linspace(0, size, n + 1)
    X, Y = np.meshgrid(g, g)
    v = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    i = np.arange(n * (n + 1)).reshape(n, n + 1)[:, :n].ravel()
    f = np.concatenate([np.stack([i, i + 1, i + n + 2], 1), np.stack([i, i + n + 2, i + n + 1], 1)])
    return TexturedMesh(vertices=v, faces=f, uv=v[:, :2] / size, face_texture=np.zeros(len(f), np.int32))


def _id_texture_scene(separate_semantic_mesh):
    """An HM3D-style scene: the colour quad is untextured grey; the semantic mesh carries an 8x8 id texture whose
    neighbouring texels all differ."""
    ids = (np.arange(64, dtype=np.int32).reshape(8, 8) * 7 + 3)
    colour = textured_quad(np.full((4, 4, 3), 90, np.uint8), size=2.0)
    m = colour.color
    sem_mesh = m
    if separate_semantic_mesh == "fine":  # every triangle inside one texel: ids per face, exactly
        sem_mesh = _grid_mesh(16)
    elif separate_semantic_mesh:  # a different triangulation of the same square
        v = np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0], [1, 1, 0]], float)
        f = np.array([[0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]])
        uv = v[:, :2] / 2.0
        sem_mesh = TexturedMesh(vertices=v, faces=f, uv=uv, face_texture=np.zeros(4, np.int32), textures=[])
    else:
        sem_mesh = TexturedMesh(vertices=m.vertices, faces=m.faces, uv=m.uv, face_texture=m.face_texture, textures=[])
    return LoadedScene(record=colour.record, color=m, semantic=SemanticLayer(mesh=sem_mesh, id_textures=[ids])), ids


@pytest.mark.parametrize("separate", [False, True, "fine"])
def test_hm3d_style_id_texture_is_sampled_nearest_at_the_pixels_uv(separate):
    scene, ids = _id_texture_scene(separate)
    be = RaycastBackend(scene)
    assert be.sem_shares_hits is (not separate)
    one_texel = (be.sem_face_value >= 0).mean()  # faces inside one texel take the per-face path
    assert (0.2 < one_texel < 1) if separate == "fine" else one_texel == 0
    intr = intrinsics_from_hfov(256, 256, 80)
    T = camera_to_world_from_yaw([1.03, 0.97, 1.2], math.radians(90), math.radians(-90))
    r = be.render(intr, T)
    rows, cols = np.mgrid[0:256, 0:256]
    o, d, axis = _pixel_rays_from_record({"intrinsics": intr, "camera_to_world": T.tolist()}, rows.ravel(),
                                         cols.ravel())
    t = -o[:, 2] / d[:, 2]
    p = o + t[:, None] * d
    u, v = p[:, 0] / 2.0, p[:, 1] / 2.0
    inside = (u > 0) & (u < 1) & (v > 0) & (v < 1)
    fu, fv = u * 8, (1 - v) * 8
    away = inside & (np.abs(fu - np.round(fu)) > 0.02) & (np.abs(fv - np.round(fv)) > 0.02)
    want = ids[np.floor(fv[away]).astype(int), np.floor(fu[away]).astype(int)]
    got = r.instances.ravel()[away]
    assert away.sum() > 20000
    assert (got == want).all(), "nearest texel, not filtered or per-face"
    assert set(np.unique(r.instances[~inside.reshape(256, 256)])) <= {0}


def test_separate_semantic_mesh_with_face_labels():
    colour = box_house(1, furniture=True)
    sem = colour.semantic
    # the same triangles in another order: not "the same triangles", so a second cast is made
    perm = np.random.default_rng(1).permutation(len(sem.mesh.faces))
    sem_mesh = TexturedMesh(vertices=sem.mesh.vertices, faces=sem.mesh.faces[perm])
    scene = LoadedScene(record=colour.record, color=colour.color,
                        semantic=SemanticLayer(mesh=sem_mesh, face_instance=sem.face_instance[perm]))
    be = RaycastBackend(scene)
    assert not be.sem_shares_hits
    intr = intrinsics_from_hfov(96, 72, 60)
    T = camera_to_world_from_yaw([4.0, 3.0, 1.0], math.radians(160))
    a = be.render(intr, T)
    b = RaycastBackend(colour).render(intr, T)
    assert (a.instances == b.instances).mean() > 0.99


def test_vertex_colours_and_no_hit_pixels():
    v = np.array([[0, -1, -1], [0, 1, -1], [0, 0, 1]], float) + [3, 0, 0]
    mesh = TexturedMesh(vertices=v, faces=np.array([[0, 1, 2]]),
                        vertex_colors=np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8))
    scene = LoadedScene(record=Scene(env_id="generic-tri", source="generic", scene_id="tri"), color=mesh)
    be = RaycastBackend(scene)
    assert not be.renders_instances
    intr = intrinsics_from_hfov(64, 64, 90)
    r = be.render(intr, camera_to_world_from_yaw([0, 0, 0], 0.0))
    assert r.instances is None
    assert 0 < r.no_hit_pixels < 64 * 64
    assert r.no_hit_pixels == int((r.depth == 0).sum())
    assert (r.rgb[r.depth == 0] == 0).all()
    assert np.allclose(r.depth[r.depth > 0], 3.0, atol=1e-4)  # z along the optical axis, not the ray length
    top = r.rgb[22:27, 30:34].reshape(-1, 3).mean(0)  # just below the top vertex (row 21.3): mostly blue
    assert top[2] > 150 and top[0] < 100


# -- the command, end to end on a generic mesh ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def rendered_build(tmp_path_factory):
    from ltrrie.cli import main

    root = tmp_path_factory.mktemp("render")
    scene = box_house(2)
    raw = root / "raw"
    write_generic(scene, raw)
    build = root / "build"
    assert main(["scan", str(raw), "--out", str(build)]) == 0
    assert main(["viewpoints", str(build), "--per-floor", "3", "--seed", "4", "--width", "160", "--height", "120",
                 "--quiet"]) == 0
    assert main(["render", str(build), "--quiet"]) == 0  # with the camera the viewpoints were aimed with
    return build, scene


def test_render_command_writes_views_and_files(rendered_build):
    import cv2

    build, _ = rendered_build
    env = build / "scenes" / "generic-house"
    vps = [json.loads(x) for x in (env / "viewpoints.jsonl").read_text().splitlines()]
    views = [json.loads(x) for x in (env / "views.jsonl").read_text().splitlines()]
    assert len(vps) == 6 and len(views) == 18
    assert (env / "topdown_floor0.png").exists() and (env / "topdown_floor1.png").exists()
    for v in views:
        assert {"view_id", "env_id", "viewpoint_id", "yaw_offset_deg", "aimed_instance_id", "intrinsics",
                "camera_to_world", "width", "height", "image", "depth", "instances"} <= set(v)
        img = cv2.imread(str(env / v["image"]))
        assert img.shape == (120, 160, 3)
        assert cv2.imread(str(env / v["depth"]), cv2.IMREAD_UNCHANGED).dtype == np.uint16
        assert v["instances_encoding"] == "uint16" and v["renderer"] == "raycast"
    by_vp: dict = {}
    for v in views:
        by_vp.setdefault(v["viewpoint_id"], {})[v["yaw_offset_deg"]] = v
    for vp in vps:
        three = by_vp[vp["viewpoint_id"]]
        assert sorted(three) == [-60.0, 0.0, 60.0]
        fwd = {k: np.asarray(v["camera_to_world"])[:3, 2] for k, v in three.items()}
        yaw = {k: math.degrees(math.atan2(f[1], f[0])) for k, f in fwd.items()}
        assert yaw[0.0] == pytest.approx(vp["yaw_deg"], abs=1e-6)
        for off in (-60.0, 60.0):
            assert ((yaw[off] - yaw[0.0] - off + 180) % 360 - 180) == pytest.approx(0, abs=1e-6)
        assert np.allclose(np.asarray(three[0.0]["camera_to_world"])[:3, 3], vp["position"])
        assert all(v["aimed_instance_id"] == vp["aimed_instance_id"] for v in three.values())


def test_written_depth_and_ids_match_an_independent_cast(rendered_build):
    build, scene = rendered_build
    env = build / "scenes" / "generic-house"
    views = [json.loads(x) for x in (env / "views.jsonl").read_text().splitlines()]
    rng = np.random.default_rng(3)
    for v in views[::4]:
        depth = read_depth(env / v["depth"])
        ids = read_instances(env / v["instances"], v["instances_encoding"])
        rows, cols = rng.integers(0, v["height"], 80), rng.integers(0, v["width"], 80)
        o, d, axis = _pixel_rays_from_record(v, rows, cols)
        t, f = _trimesh_first_hits(scene.color.vertices, scene.color.faces, o, d)
        hit = np.isfinite(t)
        want = np.where(hit, t * (d @ axis), 0.0)
        assert np.abs(depth[rows, cols] - want).max() <= 0.0011  # millimetre PNG
        assert (ids[rows[hit], cols[hit]] == scene.semantic.face_instance[f[hit]]).mean() > 0.97
        assert (ids[rows[~hit], cols[~hit]] == 0).all()


def test_aimed_view_centre_column_sees_the_aimed_object(rendered_build):
    build, _ = rendered_build
    env = build / "scenes" / "generic-house"
    views = [json.loads(x) for x in (env / "views.jsonl").read_text().splitlines()]
    seen = 0
    for v in views:
        if v["yaw_offset_deg"] != 0:
            continue
        ids = read_instances(env / v["instances"], v["instances_encoding"])
        centre = ids[:, v["width"] // 2 - 2: v["width"] // 2 + 2]
        seen += v["aimed_instance_id"] in centre
    assert seen >= 5  # the aimed object's centre is on the centre column; another object may hide its centre


def test_unknown_backend_is_a_usage_error(rendered_build, capsys):
    from ltrrie.cli import main

    build, _ = rendered_build
    assert main(["render", str(build), "--backend", "nope"]) == 2
    assert "known renderers: filament, raycast" in capsys.readouterr().err


def test_tiling_uvs_and_several_textures_of_two_sizes():
    """Atlas pages: textures of one size share a page, another size gets its own; uvs beyond [0, 1] repeat."""
    quad = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    verts, faces, uvs, ftex = [], [], [], []
    tiles = {0: 3.0, 1: 1.0, 2: 2.0}  # texture k repeated this many times across its quad
    for k, rep in tiles.items():
        verts.append(quad + [1.5 * k, 0, 0])
        faces += [[4 * k, 4 * k + 1, 4 * k + 2], [4 * k, 4 * k + 2, 4 * k + 3]]
        uvs.append(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) * rep - [0, rep - 1])  # v from 1-rep to 1
        ftex += [k, k]

    def quadrants(a, b, n):
        t = np.zeros((n, n, 3), np.uint8)
        t[: n // 2] = a  # top half
        t[n // 2:] = b
        return t

    textures = [quadrants((255, 0, 0), (0, 0, 255), 16), quadrants((0, 255, 0), (255, 255, 0), 16),
                quadrants((255, 0, 255), (0, 255, 255), 8)]
    mesh = TexturedMesh(vertices=np.concatenate(verts), faces=np.array(faces), uv=np.concatenate(uvs),
                        face_texture=np.array(ftex), textures=textures)
    scene = LoadedScene(record=Scene(env_id="generic-tiles", source="generic", scene_id="tiles"), color=mesh)
    be = RaycastBackend(scene)
    assert be.atlas.textures == 3 and be.atlas.wrap
    intr = intrinsics_from_hfov(400, 200, 100)
    T = camera_to_world_from_yaw([2.0, 0.5, 2.5], math.radians(90), math.radians(-90))
    r = be.render(intr, T)
    for k, rep in tiles.items():
        for i in range(int(rep)):
            for frac, half in ((0.25, 1), (0.75, 0)):  # within a period: lower part = bottom half of the image
                y = (i + frac) / rep
                uv, _ = project(np.array([[1.5 * k + 0.5, y, 0.0]]), T, intr)
                want = textures[k][-1 if half else 0, 0]
                assert 0 <= uv[0, 0] < 400 and 0 <= uv[0, 1] < 200
                assert tuple(r.rgb[int(uv[0, 1]), int(uv[0, 0])]) == tuple(want), (k, i, frac)


def test_render_workers_render_environments_in_parallel(rendered_build, tmp_path):
    import shutil

    from ltrrie.cli import main

    build, _ = rendered_build
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    src = copy / "scenes" / "generic-house"
    twin = copy / "scenes" / "generic-twin"
    shutil.copytree(src, twin)
    for name in ("scene.json", "viewpoints.jsonl"):
        (twin / name).write_text((twin / name).read_text().replace('"generic-house"', '"generic-twin"'))
    for d in ("images", "depth", "instances"):
        shutil.rmtree(twin / d)
    (twin / "views.jsonl").unlink()
    assert main(["render", str(copy), "--workers", "2", "--quiet"]) == 0
    for env in (src, twin):
        views = [json.loads(x) for x in (env / "views.jsonl").read_text().splitlines()]
        assert len(views) == 18 and all(v["width"] == 160 for v in views)
        assert all((env / v["image"]).exists() for v in views)


def test_render_takes_the_camera_the_viewpoints_were_aimed_with(rendered_build, tmp_path, capsys):
    import shutil

    from ltrrie.cli import main

    build, _ = rendered_build
    copy = tmp_path / "build"
    shutil.copytree(build, copy)
    env = copy / "scenes" / "generic-house"
    assert json.loads((env / "camera.json").read_text()) == {"width": 160, "height": 120, "hfov_deg": 60.0,
                                                             "above_floor": 1.0, "pitch_deg": 0.0}
    assert main(["render", str(copy), "--width", "160", "--quiet"]) == 0  # a flag that agrees is fine
    before = (env / "views.jsonl").read_bytes()
    capsys.readouterr()
    assert main(["render", str(copy), "--hfov", "90", "--quiet"]) == 2  # one that differs is an error
    err = capsys.readouterr().err
    assert "camera.json" in err and "hfov_deg 90.0 (aimed with 60.0)" in err and "ltrrie viewpoints" in err
    assert (env / "views.jsonl").read_bytes() == before  # nothing was rendered or removed
    # aimed again with 90 degrees: render follows camera.json
    assert main(["viewpoints", str(copy), "--per-floor", "3", "--seed", "4", "--width", "160", "--height", "120",
                 "--hfov", "90", "--quiet"]) == 0
    assert main(["render", str(copy), "--quiet"]) == 0
    views = [json.loads(x) for x in (env / "views.jsonl").read_text().splitlines()]
    assert views and all(v["intrinsics"]["fx"] == pytest.approx(80.0) for v in views)  # 160 / 2 / tan(45 deg)


def test_untextured_faces_beside_textured_ones_use_their_colours():
    tex = np.full((4, 4, 3), 200, np.uint8)
    quad = textured_quad(tex, size=2.0).color
    v = np.concatenate([quad.vertices, quad.vertices + [2.0, 0, 0]])
    f = np.concatenate([quad.faces, quad.faces + 4])
    mesh = TexturedMesh(vertices=v, faces=f, uv=np.concatenate([quad.uv, quad.uv]),
                        face_texture=np.array([0, 0, -1, -1]), textures=[tex],
                        face_colors=np.array([[0, 0, 0], [0, 0, 0], [10, 20, 30], [10, 20, 30]], np.uint8))
    scene = LoadedScene(record=Scene(env_id="generic-mixed", source="generic", scene_id="mixed"), color=mesh)
    intr = intrinsics_from_hfov(200, 100, 100)
    T = camera_to_world_from_yaw([2.0, 1.0, 1.5], math.radians(90), math.radians(-90))
    be = RaycastBackend(scene)
    r = be.render(intr, T)
    (left, right), _ = project(np.array([[1.0, 1.0, 0.0], [3.0, 1.0, 0.0]]), T, intr)
    assert tuple(r.rgb[int(left[1]), int(left[0])]) == (200, 200, 200)
    assert tuple(r.rgb[int(right[1]), int(right[0])]) == (10, 20, 30)
    # every pixel on an untextured face
    T2 = camera_to_world_from_yaw([3.0, 1.0, 0.5], math.radians(90), math.radians(-90))
    r2 = be.render(intrinsics_from_hfov(32, 32, 60), T2)
    assert (r2.rgb.reshape(-1, 3) == (10, 20, 30)).all()


def test_far_fine_texture_is_averaged_by_mip_levels_near_one_keeps_its_texels():
    """A 1-texel black/white checkerboard: seen up close (under a texel per pixel) the full-size texture is sampled
    (bilinear: black and white texel centres with ramps between); seen from far away (many texels per pixel) the
    pixels take a mip level's average (grey), not an aliased mix of black and white pixels."""
    from ltrrie.stages.render.textures import mip_chain

    n = 256
    checker = ((np.indices((n, n)).sum(0) % 2) * 255).astype(np.uint8)
    tex = np.repeat(checker[..., None], 3, axis=2)
    chain = mip_chain(tex)
    assert [c.shape[0] for c in chain] == [256, 128, 64, 32, 16, 8, 4, 2, 1]
    assert abs(int(chain[3].mean()) - 127) <= 1

    scene = textured_quad(tex, size=2.0)  # 128 texels per metre
    be = RaycastBackend(scene)
    intr = intrinsics_from_hfov(64, 64, 60)  # focal ~55 px
    near = be.render(intr, camera_to_world_from_yaw([1.0, 1.0, 0.2], math.radians(90), math.radians(-90)))
    far = be.render(intr, camera_to_world_from_yaw([1.0, 1.0, 1.9], math.radians(90), math.radians(-90)))
    # near: 0.2 m away, 128 * 0.2 / 55 = 0.46 texels per pixel: level 0, near-black and near-white pixels
    centre = near.rgb[16:48, 16:48, 0].astype(int)
    assert centre.min() < 40 and centre.max() > 215 and centre.std() > 25
    # far: 1.9 m away, 4.4 texels per pixel: level 2, every pixel close to the average
    body = far.rgb[8:56, 8:56, 0].astype(int)
    assert np.abs(body - 127).max() <= 12, np.abs(body - 127).max()


def test_raycast_rays_equal_open3d_pinhole_rays():
    """The compiled pinhole rays are open3d's create_rays_pinhole (pixel centres at +0.5, camera-frame z = 1)."""
    import open3d as o3d

    from ltrrie.core.frames import K_matrix

    be = RaycastBackend(box_house(1))
    intr = intrinsics_from_hfov(96, 64, 70)
    T = camera_to_world_from_yaw([2.0, 1.5, 1.0], math.radians(35), math.radians(-10))
    ours = be.rays(intr, T).numpy()
    ref = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
        o3d.core.Tensor(K_matrix(intr)), o3d.core.Tensor(np.linalg.inv(T)), 96, 64).numpy()
    assert ours.shape == ref.shape == (64, 96, 6)
    assert np.abs(ours - ref).max() < 1e-5


def test_texture_filter_bilinear_samples_the_full_size_texture_far_away():
    """render.options.texture_filter = bilinear: no mip levels, so the far checkerboard aliases (pixels far from the
    mean); an unknown filter is refused."""
    n = 256
    checker = ((np.indices((n, n)).sum(0) % 2) * 255).astype(np.uint8)
    tex = np.repeat(checker[..., None], 3, axis=2)
    scene = textured_quad(tex, size=2.0)
    intr = intrinsics_from_hfov(64, 64, 60)
    T = camera_to_world_from_yaw([1.0, 1.0, 1.9], math.radians(90), math.radians(-90))
    body = RaycastBackend(scene, texture_filter="bilinear").render(intr, T).rgb[8:56, 8:56, 0].astype(int)
    assert np.abs(body - 127).max() > 60
    with pytest.raises(InputError, match="key 'texture_filter'"):
        RaycastBackend(scene, texture_filter="trilinear")


def test_mip_level_counts_how_slanted_the_surface_is():
    """shade_rgb on two hand-made pixels of one face (2 texels per metre, depth 0.6 m, focal 1 px: 1.2 texels per
    pixel head-on): seen head-on the full-size texel (red) is sampled; seen at a slant (cos 0.25) the footprint's
    geometric mean is 2.4 texels, so level 1 (the 2x2 texture's average, grey) is."""
    from ltrrie.stages.render import kernels
    from ltrrie.stages.render.textures import TextureAtlas

    tex = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    uv = np.array([[0.25, 0.75], [0.75, 0.75], [0.25, 0.25]])  # texel coordinates (0, 0), (1, 0), (0, 1)
    verts = np.array([[0, 0, 0], [0.5, 0, 0], [0, 0.5, 0]], float)  # 0.125 m^2 for 0.5 texel^2: 2 texels/m
    atlas = TextureAtlas([tex], uv, np.array([[0, 1, 2]]), np.array([0]), verts, mipmaps=True)
    assert atlas.face_density[0] == pytest.approx(2.0)
    t_hit = np.full((1, 2), 0.6, np.float32)
    prim = np.zeros((1, 2), np.uint32)
    bary = np.zeros((1, 2, 2), np.float32)  # corner 0: texel (0, 0)
    normals = np.array([[[0, 0, 1], [0, 0, 1]]], np.float32)
    rays = np.zeros((1, 2, 6), np.float32)
    rays[0, 0, 3:] = (0, 0, 1)
    rays[0, 1, 3:] = (1, 0, 0.2582)  # cos = 0.25
    out = np.zeros((1, 2, 3), np.uint8)
    n = kernels.shade_rgb(t_hit, prim, bary, normals, rays, atlas.faces, np.float32(1.0), *atlas.mip_args(),
                          kernels.GREY, np.zeros((1, 3), np.uint8), np.zeros((1, 9), np.float32),
                          np.zeros(3, np.uint8), out)
    assert n == 0
    assert tuple(out[0, 0]) == (255, 0, 0)
    assert np.abs(out[0, 1].astype(int) - 128).max() <= 1
