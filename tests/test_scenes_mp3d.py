"""MP3D loader (habitat and original layouts) and the PLY reader, on hand-written files in the release formats."""
from __future__ import annotations

import struct

import numpy as np
import pytest

import scene_fixtures as fx
from ltrrie.core.errors import InputError
from ltrrie.sources import mp3d
from ltrrie.sources.formats.ply import read_ply, triangles

SCAN = "17DRP5sb8fy"


def habitat_scan(root, scan=SCAN, house=fx.HOUSE):
    d = root / scan
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{scan}.house").write_text(house)
    pos, tri, uv = fx.quad(0, 0, 4, 4)
    fx.write_glb(d / f"{scan}.glb", [{"positions": pos, "indices": tri, "uv": uv,
                                     "image": fx.jpeg_bytes(np.full((4, 4, 3), 90, np.uint8)), "mime": "image/jpeg"}])
    fx.write_ply(d / f"{scan}_semantic.ply", pos, tri, [1, -1])
    return d


def original_scan(root, scan="2azQ1b91cZZ"):
    """v1/scans/<scan>/ with matterport_mesh/<id>/<id>.obj + .mtl + JPEG and house_segmentations/."""
    d = root / "v1" / "scans" / scan
    mesh_dir = d / "matterport_mesh" / "abc123"
    mesh_dir.mkdir(parents=True)
    img = np.zeros((8, 8, 3), np.uint8)
    img[:4] = (220, 10, 10)  # top half red
    img[4:] = (10, 10, 220)
    (mesh_dir / "tex_0.jpg").write_bytes(fx.jpeg_bytes(img))
    (mesh_dir / "abc123.mtl").write_text("newmtl mat0\nKd 1 1 1\nmap_Kd tex_0.jpg\n")
    (mesh_dir / "abc123.obj").write_text(
        "mtllib abc123.mtl\n"
        "v 0 0 0\nv 2 0 0\nv 2 2 0\nv 0 2 0\nv 0 0 2.5\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "usemtl mat0\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 1/1 2/2 5/1\n")
    hs = d / "house_segmentations"
    hs.mkdir()
    (hs / f"{scan}.house").write_text(fx.HOUSE)
    verts = [[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0], [0, 0, 2.5]]
    faces = [[0, 1, 2], [0, 2, 3], [0, 1, 4]]
    fx.write_ply(hs / f"{scan}.ply", verts, faces, None,
                 face_props={"face_material": [0, 0, 0], "face_segment": [11, 12, 99], "face_category": [0, 1, 2]})
    return d


def _one(root):
    refs = list(mp3d.discover(root))
    assert len(refs) == 1
    return refs[0], refs[0].load()


def test_habitat_layout(tmp_path):
    habitat_scan(tmp_path / "mp3d")
    ref, loaded = _one(tmp_path)
    assert ref.env_id == f"mp3d-{SCAN}" and ref.split_hint == "train"  # the standard split lists
    rec = loaded.record
    assert rec.source == "mp3d" and rec.scene_id == SCAN and rec.has_semantics and rec.triangle_count == 2
    assert loaded.semantic.face_instance.tolist() == [2, 0]  # object_id 1 -> instance 2; -1 -> 0
    objs = {o.instance_id: o for o in rec.objects}
    assert objs[1].raw_category == "chair" and objs[2].raw_category == "kitchen cabinet"  # '#' -> space
    assert objs[1].aabb == [[0.75, 0.5, 0.0], [1.25, 1.5, 1.0]]
    assert objs[1].obb is not None and objs[1].floor_index == 0 and objs[2].floor_index == 1
    assert objs[2].class_ is not None and objs[2].role == "receptacle"
    assert [(f.height, f.source) for f in rec.floors] == [(0.0, "house"), (3.0, "house")]
    assert loaded.extras["house"].levels[1].position[2] == 3.0
    assert np.allclose(loaded.color.vertices[:, 2], 0)


def test_original_layout(tmp_path):
    original_scan(tmp_path)
    ref, loaded = _one(tmp_path)
    assert ref.env_id == "mp3d-2azQ1b91cZZ" and ref.split_hint == "val"
    assert set(loaded.record.files) == {"house", "obj", "segmentation_ply"}
    assert loaded.record.triangle_count == 3 and loaded.color.vertices[:, 2].max() == pytest.approx(2.5)  # Z-up kept
    # face_segment 11 -> E line id 11 -> object 0 -> instance 1; 12 -> object 1 -> 2; 99 -> no segment -> 0
    assert loaded.semantic.face_instance.tolist() == [1, 2, 0]
    m = loaded.color
    tex = m.textures[0]
    assert tex.shape == (8, 8, 3)
    from ltrrie.sources.base import texel_index

    # vertex 4 (0,2,0) has vt (0,1): OBJ v is up, so the image's top row: red
    r, c = texel_index(m.uv[m.faces[1, 2]][None] + [[0.05, -0.05]], 8, 8)
    assert tex[r[0], c[0], 0] > 150 and tex[r[0], c[0], 2] < 100


def test_a_scan_still_zipped_is_found_and_says_unzip(tmp_path):
    """The original download is v1/scans/<scan>/house_segmentations.zip, matterport_mesh.zip, ...: the scan is
    discovered, and loading it names the zips to unzip instead of passing it over in silence."""
    import zipfile

    d = tmp_path / "v1" / "scans" / "2azQ1b91cZZ"
    d.mkdir(parents=True)
    for name in ("house_segmentations.zip", "matterport_mesh.zip"):
        with zipfile.ZipFile(d / name, "w") as z:
            z.writestr("2azQ1b91cZZ/placeholder.txt", "x")
    refs = list(mp3d.discover(tmp_path))
    assert [r.env_id for r in refs] == ["mp3d-2azQ1b91cZZ"]
    with pytest.raises(InputError) as e:
        refs[0].load()
    assert e.value.path.endswith("house_segmentations.zip")
    assert "unzip house_segmentations.zip and matterport_mesh.zip" in e.value.reason


def test_missing_house(tmp_path):
    d = habitat_scan(tmp_path)
    (d / f"{SCAN}.house").unlink()
    with pytest.raises(InputError) as e:
        _one(tmp_path)
    assert e.value.path.endswith(f"{SCAN}.house") and "missing" in e.value.reason


def test_bad_house_line(tmp_path):
    habitat_scan(tmp_path, house=fx.HOUSE.replace("C  0 3 chair 3 chair", "C  0 3 chair three chair"))
    with pytest.raises(InputError) as e:
        _one(tmp_path)
    assert e.value.path.endswith(f"{SCAN}.house") and e.value.line == 7


def test_truncated_semantic_ply(tmp_path):
    d = habitat_scan(tmp_path)
    p = d / f"{SCAN}_semantic.ply"
    p.write_bytes(p.read_bytes()[:-10])
    with pytest.raises(InputError) as e:
        _one(tmp_path)
    assert e.value.path == str(p) and "truncated" in e.value.reason


def test_ply_reader_formats(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 1.5]], np.float32)
    p = fx.write_ply(tmp_path / "a.ply", v, [[0, 1, 2], [0, 2, 3]], [5, -1])
    ply = read_ply(p)
    assert np.allclose(np.stack([ply["vertex"][k] for k in "xyz"], 1), v)
    assert ply["vertex"]["red"].dtype == np.uint8
    assert ply["face"]["vertex_indices"].tolist() == [[0, 1, 2], [0, 2, 3]]
    assert ply["face"]["object_id"].tolist() == [5, -1]
    # ascii with a quad (fanned into two triangles) and big-endian binary
    (tmp_path / "b.ply").write_text("ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty float x\n"
                                    "property float y\nproperty float z\nelement face 2\n"
                                    "property list uchar int vertex_indices\nproperty int object_id\nend_header\n"
                                    "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3 7\n3 0 1 2 8\n")
    b = read_ply(tmp_path / "b.ply")
    tri, src = triangles(tmp_path / "b.ply", b["face"]["vertex_indices"])
    assert tri.tolist() == [[0, 1, 2], [0, 2, 3], [0, 1, 2]] and src.tolist() == [0, 0, 1]
    assert b["face"]["object_id"].tolist() == [7, 8]
    head = ("ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty double x\nproperty double y\n"
            "property double z\nend_header\n").encode()
    (tmp_path / "c.ply").write_bytes(head + struct.pack(">ddd", 1.5, -2.0, 3.25))
    c = read_ply(tmp_path / "c.ply")
    assert (c["vertex"]["x"][0], c["vertex"]["y"][0], c["vertex"]["z"][0]) == (1.5, -2.0, 3.25)


def test_ply_reader_rejects_garbage(tmp_path):
    (tmp_path / "x.ply").write_bytes(b"not a ply at all")
    with pytest.raises(InputError):
        read_ply(tmp_path / "x.ply")


def test_nan_in_semantic_ply(tmp_path):
    d = habitat_scan(tmp_path)
    pos, tri, _ = fx.quad(0, 0, 4, 4)
    pos[1, 0] = np.nan
    fx.write_ply(d / f"{SCAN}_semantic.ply", pos, tri, [0, -1])
    with pytest.raises(InputError) as e:
        _one(tmp_path)
    assert e.value.path.endswith("_semantic.ply") and "NaN" in e.value.reason
