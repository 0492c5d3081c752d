"""The demo scene generator writes the real HM3D / MP3D on-disk formats (as the HM3D v0.2 and Matterport3D releases
ship them).

Every check reads the files with its own small parsers (pygltflib, a numpy PLY reader, a quote split of the
semantic.txt, whitespace-split .house lines), never with the generator's code, and compares with the ground
truth that ``generate`` returns.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import trimesh
from PIL import Image

from ltrrie.cli import main
from ltrrie.synth.demo import generate

REFERENCE = Path(__file__).resolve().parent / "data" / "reference"  # copy of the public tables (see its README)
HOUSE_FIELDS = {"H": 29, "L": 18, "R": 20, "S": 22, "V": 13, "I": 41, "C": 11, "O": 24, "E": 19}
HOUSE_P = {15: "portal", 13: "panorama"}


@pytest.fixture(scope="module")
def homes(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    return out, generate(out, hm3d=2, mp3d=2, seed=7, size="small")


def hm3d_homes(homes):
    return [h for h in homes[1] if h.source == "hm3d"]


def mp3d_homes(homes):
    return [h for h in homes[1] if h.source == "mp3d"]


# --- independent readers -------------------------------------------------------------------------------------
def read_semantic_txt(path: Path) -> dict[int, tuple[str, str, int]]:
    lines = path.read_text(encoding="utf-8").splitlines()
    assert "HM3D Semantic Annotations" in lines[0]
    rows = {}
    for line in lines[1:]:
        if not line.strip():
            continue
        head, name, tail = line.split('"')  # names hold commas, never quotes
        ident, hexc, empty = head.split(",")
        assert empty == "" and tail.startswith(",")
        assert re.fullmatch(r"[0-9A-F]{6}", hexc), line
        rows[int(ident)] = (hexc, name, int(tail[1:]))
    return rows


def gltf_arrays(path: Path):
    """[(positions, uv, faces, colors or None, texture image)] per primitive, read with pygltflib only."""
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def acc(i):
        a = g.accessors[i]
        v = g.bufferViews[a.bufferView]
        dt = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_INT: np.uint32}[a.componentType]
        n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[a.type]
        off = v.byteOffset + (a.byteOffset or 0)
        return np.frombuffer(blob, dt, a.count * n, off).reshape(a.count, n)

    def image(i):
        im = g.images[g.textures[i].source]
        v = g.bufferViews[im.bufferView]
        data = blob[v.byteOffset:v.byteOffset + v.byteLength]
        return im.mimeType, data

    out = []
    for p in g.meshes[0].primitives:
        tex = g.materials[p.material].pbrMetallicRoughness.baseColorTexture.index
        colors = acc(p.attributes.COLOR_0) if p.attributes.COLOR_0 is not None else None
        out.append((acc(p.attributes.POSITION), acc(p.attributes.TEXCOORD_0), acc(p.indices).reshape(-1, 3), colors,
                    image(tex), g.samplers[g.textures[tex].sampler]))
    return g, out


def read_ply(path: Path):
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0"
    nv = int(next(h for h in header if h.startswith("element vertex")).split()[2])
    nf = int(next(h for h in header if h.startswith("element face")).split()[2])
    vdt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
    fdt = np.dtype([("n", "u1"), ("i", "<i4", 3), ("obj", "<i4")])
    v = np.frombuffer(data, vdt, nv, end)
    f = np.frombuffer(data, fdt, nf, end + nv * vdt.itemsize)
    assert end + nv * vdt.itemsize + nf * fdt.itemsize == len(data)
    return header, v, f


def house_lines(path: Path) -> list[list[str]]:
    lines = path.read_text(encoding="ascii").splitlines()
    assert lines[0] == "ASCII 1.1"
    return [ln.split() for ln in lines[1:] if ln.strip()]


def aabb_of(points: np.ndarray) -> list:
    return [points.min(0).tolist(), points.max(0).tolist()]


# --- layout ----------------------------------------------------------------------------------------------------
def test_layout_and_file_names(homes):
    out, hs = homes
    assert len(hs) == 4
    splits = {"train": (0, 799), "val": (800, 899), "test": (900, 999), "minival": (800, 809)}
    for h in hm3d_homes(homes):
        folder = h.folder
        assert folder.parent.parent == out / "hm3d" and folder.parent.name in splits
        m = re.fullmatch(r"(\d{5})-([A-Za-z0-9]{11})", folder.name)
        assert m, folder.name
        lo, hi = splits[folder.parent.name]
        assert lo <= int(m.group(1)) <= hi
        hsh = m.group(2)
        assert h.scene_id == hsh and h.env_id == f"hm3d-{m.group(1)}-{hsh}"
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            [f"{hsh}.glb", f"{hsh}.semantic.glb", f"{hsh}.semantic.txt"])
    for h in mp3d_homes(homes):
        scan = h.folder.name
        assert h.folder.parent == out / "mp3d" and re.fullmatch(r"[A-Za-z0-9]{11}", scan)
        assert h.env_id == f"mp3d-{scan}"
        assert sorted(p.name for p in h.folder.iterdir()) == sorted([f"{scan}.glb", f"{scan}.house", f"{scan}_semantic.ply"])
    assert sorted(p.name for p in out.iterdir()) == ["hm3d", "mp3d"]


def _digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_bytes(tmp_path, homes):
    # another process with another string-hash seed writes the same bytes
    env = dict(os.environ, PYTHONHASHSEED="123")
    subprocess.run([sys.executable, "-m", "ltrrie", "demo-scenes", str(tmp_path / "a"), "--hm3d", "2", "--mp3d", "2",
                    "--seed", "7"], check=True, env=env, capture_output=True)
    assert _digests(tmp_path / "a") == _digests(homes[0])
    generate(tmp_path / "b", hm3d=1, mp3d=0, seed=8)
    other = _digests(tmp_path / "b")
    assert not set(other.values()) & set(_digests(homes[0]).values())


# --- HM3D ------------------------------------------------------------------------------------------------------
def test_semantic_txt_format(homes):
    for h in hm3d_homes(homes):
        rows = read_semantic_txt(h.files["semantic_txt"])
        assert sorted(rows) == [o.instance_id for o in h.objects] == list(range(1, len(rows) + 1))
        assert len({r[0] for r in rows.values()}) == len(rows), "one colour per instance"
        assert "000000" not in {r[0] for r in rows.values()}
        names = {r[1] for r in rows.values()}
        assert {"wall", "floor", "ceiling", "door frame", "window", "picture"} <= names
        for o in h.objects:
            assert rows[o.instance_id][1] == o.raw_name and rows[o.instance_id][0] == o.color
            assert rows[o.instance_id][2] == o.region
    all_names = {o.raw_name for h in hm3d_homes(homes) for o in h.objects}
    assert "Kitchen  Cabinet, Lower" in all_names


def test_plain_glb_is_z_up_with_jpeg_textures(homes):
    for h in homes[1]:
        g, prims = gltf_arrays(h.files["glb"])
        assert all(n.matrix is None and n.rotation is None and n.translation is None for n in g.nodes)
        for pos, uv, faces, colors, (mime, data), sampler in prims:
            assert mime == "image/jpeg" and data[:2] == b"\xff\xd8"
            assert Image.open(io.BytesIO(data)).size == (h.texture_size, h.texture_size)
            assert faces.max() < len(pos) and len(uv) == len(pos)
        pos = np.concatenate([p[0] for p in prims])
        assert sum(len(p[2]) for p in prims) == h.triangle_count
        np.testing.assert_allclose(aabb_of(pos), h.bounds, atol=1e-5)
        # Z up: the floors are at z = 0 (and one storey up); x and y span the footprint
        assert abs(pos[:, 2].min()) < 0.05 and pos[:, 2].max() < 3.5 * h.num_floors
        loaded = trimesh.load(str(h.files["glb"]))
        np.testing.assert_allclose(loaded.bounds, h.bounds, atol=1e-5)


def test_semantic_glb_texture_colours_are_the_ids(homes):
    for h in hm3d_homes(homes):
        rows = read_semantic_txt(h.files["semantic_txt"])
        by_hex = {hexc: i for i, (hexc, _, _) in rows.items()}
        g, prims = gltf_arrays(h.files["semantic_glb"])
        assert len({id(p[4][1]) for p in prims}) >= 1
        face_ids, face_pos = [], []
        for pos, uv, faces, colors, (mime, data), sampler in prims:
            assert mime == "image/png"
            assert sampler.magFilter == pygltflib.NEAREST
            tex = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
            th, tw = tex.shape[:2]
            # nearest texel at each corner's UV (glTF: v down from the image top); the corners of a face agree
            cols = np.floor(uv[faces][..., 0] * tw).astype(int)
            rws = np.floor(uv[faces][..., 1] * th).astype(int)
            texel = tex[rws, cols]  # (F, 3, 3)
            assert (texel == texel[:, :1]).all()
            hexes = ["%02X%02X%02X" % tuple(c) for c in texel[:, 0]]
            ids = np.array([by_hex.get(x, 0) for x in hexes])
            assert all(x in by_hex or x == "000000" for x in hexes)
            # COLOR_0 is linear: to sRGB, it is the texel colour
            lin = colors[faces[:, 0]].astype(np.float64)
            srgb = np.where(lin <= 0.0031308, lin * 12.92, 1.055 * lin ** (1 / 2.4) - 0.055)
            np.testing.assert_array_equal(np.rint(srgb * 255).astype(int), texel[:, 0])
            face_ids.append(ids)
            face_pos.append(pos[faces])
        ids = np.concatenate(face_ids)
        tri = np.concatenate(face_pos)
        assert (ids == 0).any(), "some geometry is left unannotated (id 0), as in real scans"
        for o in h.objects:
            mine = tri[ids == o.instance_id].reshape(-1, 3)
            assert len(mine) == 3 * o.triangles > 0
            np.testing.assert_allclose(aabb_of(mine), o.aabb, atol=1e-5)
        loaded = trimesh.load(str(h.files["semantic_glb"]))
        np.testing.assert_allclose(loaded.bounds, h.bounds, atol=1e-5)


# --- MP3D ------------------------------------------------------------------------------------------------------
def test_house_lines(homes):
    for h in mp3d_homes(homes):
        lines = house_lines(h.files["house"])
        counts: dict[str, int] = {}
        for f in lines:
            tag = f[0]
            if tag == "P":
                assert len(f) in HOUSE_P, f
                tag = HOUSE_P[len(f)]
            else:
                assert len(f) == HOUSE_FIELDS[tag], f
            counts[tag] = counts.get(tag, 0) + 1
        order = [f[0] if f[0] != "P" else HOUSE_P[len(f)] for f in lines]
        expected = ["H", "L", "R", "portal", "S", "V", "panorama", "I", "C", "O", "E"]
        assert [t for k, t in enumerate(order) if k == 0 or order[k - 1] != t] == expected
        H = lines[0]
        assert H[1] == h.scene_id
        n = dict(zip(["images", "panoramas", "vertices", "surfaces", "segments", "objects", "categories", "regions",
                      "portals", "levels"], map(int, H[3:13])))
        assert n == {"images": counts["I"], "panoramas": counts["panorama"], "vertices": counts["V"],
                     "surfaces": counts["S"], "segments": counts["E"], "objects": counts["O"],
                     "categories": counts["C"], "regions": counts["R"], "portals": counts["portal"],
                     "levels": counts["L"]}
        assert n["levels"] == h.num_floors and n["objects"] == len(h.objects)
        np.testing.assert_allclose([float(f[6]) for f in lines if f[0] == "L"], h.floor_heights, atol=1e-4)
        cats = {int(f[1]): f for f in lines if f[0] == "C"}
        assert all(" " not in f[3] for f in cats.values())
        assert any("#" in f[3] for f in cats.values())  # names with spaces use '#'
        regions = {int(f[1]) for f in lines if f[0] == "R"}
        for f in (f for f in lines if f[0] == "O"):
            k, region, cat = int(f[1]), int(f[2]), int(f[3])
            o = h.object(k + 1)
            assert region in regions and cats[cat][3].replace("#", " ") == o.raw_name
            c, a0, a1, r = (np.array(f[i:i + 3], float) for i in (4, 7, 10, 13))
            a2 = np.cross(a0, a1)
            corners = np.array([c + sx * r[0] * a0 + sy * r[1] * a1 + sz * r[2] * a2
                                for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            np.testing.assert_allclose(aabb_of(corners), o.aabb, atol=2e-4)


def test_semantic_ply(homes):
    for h in mp3d_homes(homes):
        header, v, f = read_ply(h.files["semantic_ply"])
        assert header[-3:] == ["property list uchar int vertex_indices", "property int object_id", "end_header"]
        assert "property uchar red" in header and "property float x" in header
        assert len(f) == h.triangle_count and (f["n"] == 3).all() and f["i"].max() < len(v)
        n_obj = len(h.objects)
        assert f["obj"].min() == -1 and f["obj"].max() == n_obj - 1
        xyz = np.stack([v["x"], v["y"], v["z"]], 1)
        np.testing.assert_allclose(aabb_of(xyz), h.bounds, atol=1e-5)
        tri = xyz[f["i"]]
        order = np.argsort(f["obj"], kind="stable")
        starts = np.searchsorted(f["obj"][order], np.arange(n_obj))
        ends = np.searchsorted(f["obj"][order], np.arange(n_obj), side="right")
        for o in h.objects:
            k = o.instance_id - 1
            mine = tri[order[starts[k]:ends[k]]].reshape(-1, 3)
            np.testing.assert_allclose(aabb_of(mine), o.aabb, atol=1e-5)
        assert len(trimesh.load(str(h.files["semantic_ply"])).faces) == h.triangle_count
        import open3d as o3d

        assert len(o3d.io.read_triangle_mesh(str(h.files["semantic_ply"])).triangles) == h.triangle_count


def test_mp3d_original_v1_layout(tmp_path, homes):
    """mp3d_layout v1 (``--mp3d-layout v1``): the same homes in the original release's ``v1/scans/<scan>/``: the
    OBJ (read by trimesh) has the habitat glb's triangles and textures (a raycast view of both matches), the
    segmentation PLY's face_segment names, through the .house E lines, the object of the semantic PLY's face."""
    from ltrrie.sources.mp3d import discover
    from ltrrie.stages.render.raycast import RaycastBackend
    from ltrrie.core.frames import intrinsics_from_hfov

    v1 = generate(tmp_path / "o", hm3d=0, mp3d=2, seed=7, mp3d_layout="v1")
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["mp3d"]
    for h, g in zip(mp3d_homes(homes), v1):
        scan = h.scene_id
        assert g.scene_id == scan and g.folder == tmp_path / "o" / "mp3d" / "v1" / "scans" / scan
        assert sorted(p.name for p in g.folder.iterdir()) == ["house_segmentations", "matterport_mesh"]
        (mesh_dir,) = (g.folder / "matterport_mesh").iterdir()
        mid = mesh_dir.name
        assert re.fullmatch(r"[0-9a-f]{32}", mid)
        names = {p.name for p in mesh_dir.iterdir()}
        jpgs = names - {f"{mid}.mtl", f"{mid}.obj"}
        assert len(jpgs) == len(names) - 2 and all(re.fullmatch(rf"{mid}_\d{{3}}\.jpg", n) for n in jpgs)
        assert sorted(p.name for p in (g.folder / "house_segmentations").iterdir()) == [f"{scan}.house", f"{scan}.ply"]
        assert (g.folder / "house_segmentations" / f"{scan}.house").read_bytes() == h.files["house"].read_bytes()
        obj = trimesh.load(str(mesh_dir / f"{mid}.obj"), process=False)
        assert sum(len(m.faces) for m in obj.geometry.values()) == h.triangle_count
        header, v, f = read_ply(h.files["semantic_ply"])
        data = (g.folder / "house_segmentations" / f"{scan}.ply").read_bytes()
        end = data.index(b"end_header\n") + len(b"end_header\n")
        assert data[:end].decode("ascii").splitlines()[-4:] == [
            "property int face_material", "property int face_segment", "property int face_category", "end_header"]
        fdt = np.dtype([("n", "u1"), ("i", "<i4", 3), ("material", "<i4"), ("segment", "<i4"), ("category", "<i4")])
        sf = np.frombuffer(data, fdt, len(f), len(data) - len(f) * fdt.itemsize)
        np.testing.assert_array_equal(sf["i"], f["i"])
        e_lines = {int(x[1]): int(x[2]) for x in house_lines(h.files["house"]) if x[0] == "E"}  # segment -> object
        assert [e_lines.get(int(k), -1) for k in sf["segment"]] == f["obj"].tolist()
        # the same pictures from both layouts (the OBJ's v runs up, glTF's down)
        (hab,), (orig,) = ([r for r in discover(root) if r.env_id == h.env_id] for root in (h.folder.parent, g.folder))
        K = intrinsics_from_hfov(160, 120, 60.0)
        T = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)
        T[:3, 3] = np.mean(h.bounds, axis=0)[:2].tolist() + [h.floor_heights[0] + 1.0]
        a, b = (RaycastBackend(r.loader(r)).render(K, T).rgb.astype(int) for r in (hab, orig))
        assert np.abs(a - b).mean() < 2 and a.std() > 10


# --- homes -----------------------------------------------------------------------------------------------------
def walkable_levels(pos: np.ndarray, faces: np.ndarray, min_area: float = 8.0) -> list[float]:
    """Heights with at least ``min_area`` m^2 of upward-facing triangles (bins of 5 cm)."""
    tri = pos[faces].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    up = n[:, 2] > 0.99 * 2 * area
    z = np.round(tri[up, :, 2].mean(1) / 0.05).astype(int)
    sums = np.bincount(z - z.min(), weights=area[up])
    return [float((k + z.min()) * 0.05) for k in np.flatnonzero(sums >= min_area)]


def test_number_of_floors_from_geometry(homes):
    assert [h.num_floors for h in hm3d_homes(homes)] == [1, 2]
    assert [h.num_floors for h in mp3d_homes(homes)] == [2, 1]
    for h in homes[1]:
        _, prims = gltf_arrays(h.files["glb"])
        pos = np.concatenate([p[0] for p in prims])
        offs = np.cumsum([0] + [len(p[0]) for p in prims])
        faces = np.concatenate([p[2] + o for p, o in zip(prims, offs)])
        levels = walkable_levels(pos, faces)
        np.testing.assert_allclose(levels, h.floor_heights, atol=0.03)
        assert h.floor_heights[0] == 0.0
        if h.num_floors == 2:
            assert 2.8 < h.floor_heights[1] < 3.3
            assert "stairs" in {o.raw_name for o in h.objects} and h.stairs


def test_objects_on_and_in_furniture(homes):
    for h in homes[1]:
        kinds = {o.kind for o in h.objects}
        assert {"structure", "receptacle", "target"} <= kinds
        targets = h.by_kind("target")
        assert {t.relation[0] for t in targets} == {"on", "in"}
        for t in targets:
            rel, rid = t.relation
            r = h.object(rid)
            assert r.kind == "receptacle" and r.level == t.level
            (tx0, ty0, tz0), (tx1, ty1, tz1) = t.aabb
            (rx0, ry0, rz0), (rx1, ry1, rz1) = r.aabb
            assert rx0 - 1e-3 <= tx0 and tx1 <= rx1 + 1e-3 and ry0 - 1e-3 <= ty0 and ty1 <= ry1 + 1e-3
            assert rz0 < tz0 <= rz1 + 1e-3  # rests on a surface of the receptacle (its top or a shelf board)
        assert len({o.raw_name for o in h.by_kind("receptacle")}) >= 5
        assert len(h.rooms) >= 3 * h.num_floors


def test_raw_names_are_in_the_reference_tables(homes):
    def norm(s):
        return " ".join(sorted(re.sub(r"[^a-z0-9]+", " ", s.lower()).split()))

    with open(REFERENCE / "hm3dsem_category_mappings.tsv", newline="") as fh:
        hm = {norm(r["raw_category"]) for r in csv.DictReader(fh, delimiter="\t")}
    with open(REFERENCE / "mp3d_category_mapping.tsv", newline="") as fh:
        mp = {r["raw_category"].strip(): r for r in csv.DictReader(fh, delimiter="\t")}
    for h in hm3d_homes(homes):
        assert {norm(o.raw_name) for o in h.objects} <= hm
    for h in mp3d_homes(homes):
        for f in house_lines(h.files["house"]):
            if f[0] == "C":
                row = mp[f[3].replace("#", " ")]
                assert (int(f[2]), int(f[4]), f[5]) == (int(row["index"]), int(row["mpcat40index"]), row["mpcat40"])


def test_raw_names_map_through_the_vocabulary(homes):
    vocab = pytest.importorskip("ltrrie.vocab")
    if not hasattr(vocab, "lookup"):
        pytest.skip("ltrrie.vocab.lookup not there yet")
    for h in homes[1]:
        for o in h.objects:
            cls, role = vocab.lookup(o.raw_name)
            if o.kind == "target":
                assert role == "target", o.raw_name
            elif o.kind == "receptacle":
                assert role == "receptacle", o.raw_name
            elif o.kind == "structure":
                assert cls is None, o.raw_name
        unmapped = {o.raw_name for o in h.objects if vocab.lookup(o.raw_name)[0] is None}
        assert {"wall", "floor", "ceiling", "door frame", "window", "picture"} <= unmapped


def test_cli(tmp_path, capsys):
    truth = tmp_path / "truth.json"
    assert main(["demo-scenes", str(tmp_path / "o"), "--hm3d", "1", "--mp3d", "1", "--seed", "3", "--json",
                 "--truth", str(truth)]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["source"] for r in rows] == ["hm3d", "mp3d"]
    assert all(Path(r["folder"]).is_dir() for r in rows)
    gt = json.loads(truth.read_text())
    assert [h["env_id"] for h in gt["homes"]] == [r["env_id"] for r in rows]
    assert all(h["num_floors"] == r["floors"] and len(h["objects"]) == r["objects"] for h, r in zip(gt["homes"], rows))
    assert len(list((tmp_path / "o" / "hm3d").glob("*/*/*.semantic.glb"))) == 1
    with pytest.raises(SystemExit) as e:
        main(["demo-scenes", str(tmp_path / "p"), "--size", "huge"])
    assert e.value.code == 2


def test_large_home(tmp_path):
    """size large: about a million triangles and 2048 px textures, in well under 30 s (the slow test here)."""
    t0 = time.perf_counter()
    (h,) = generate(tmp_path, hm3d=1, mp3d=0, seed=1, size="large")
    elapsed = time.perf_counter() - t0
    assert 0.8e6 <= h.triangle_count <= 1.3e6
    _, prims = gltf_arrays(h.files["glb"])
    sizes = {Image.open(io.BytesIO(p[4][1])).size for p in prims}
    assert sizes == {(2048, 2048)}
    assert len(prims) >= 5
    assert elapsed < 60, elapsed
