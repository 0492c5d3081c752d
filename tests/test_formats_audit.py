"""An audit of the scene readers against the HM3D v0.2 and Matterport3D release formats (the glb, semantic.txt,
.house and PLY files those releases ship): every file here is written by hand from the spec (plain text for
.house / .semantic.txt, struct for binary PLY, pygltflib for glb), never by the project's demo generator, and each
test checks what the readers return for one variant the spec allows (or that a bad file gets an InputError naming
the file and line)."""
from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import scene_fixtures as fx
from ltrrie.core.errors import InputError
from ltrrie.sources import hm3d, mp3d, registry
from ltrrie.sources.formats.gltf import load_mesh
from ltrrie.sources.formats.house import parse_house
from ltrrie.sources.formats.ply import read_ply

EYE = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"
K = "500 0 320 0 500 240 0 0 1"


def _write(path: Path, text: str, newline: str = "\n") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text.replace("\n", newline).encode("ascii"))
    return path


# ---- .house ------------------------------------------------------------------------------------------------
def _house(portals=1, panoramas=2, surfaces=True, h_portals=None, extra_objects="") -> str:
    """A house with 2 levels (listed higher one first), 3 regions, ``portals`` portal lines, optional S/V lines,
    ``panoramas`` panorama lines (each with one image), 3 categories and 3 objects (one with category -1)."""
    n_obj = 3 + extra_objects.count("\nO")
    lines = ["ASCII 1.1",
             f"H  audit_house  house  {panoramas} {panoramas} {1 if surfaces else 0} {1 if surfaces else 0} 3 "
             f"{n_obj} 3 3 {portals if h_portals is None else h_portals} 2  0 0 0 0 0  "
             "-1 -1 -0.1 9 6 6.0  0 0 0 0 0",
             # level 0 is the upper storey, level 1 the ground floor: floors must come out sorted by height
             "L  0 1 -  4 2 3.0  -1 -1 2.9 9 6 6.0  0 0 0 0 0",
             "L  1 2 -  4 2 0.0  -1 -1 -0.1 9 6 2.9  0 0 0 0 0",
             "R  0 1 0 0 k  1 1 0.0  -1 -1 -0.1 3 5 2.8  2.8 0 0 0 0",
             "R  1 1 0 0 l  5 1 0.0  3 -1 -0.1 9 5 2.8  2.8 0 0 0 0",
             "R  2 0 0 0 b  1 1 3.0  -1 -1 2.9 3 5 5.8  2.8 0 0 0 0"]
    for i in range(portals):
        lines.append(f"P  {i} 0 1 door  2.9 0.4 0.0 3.1 1.4 2.1  0 0 0 0")
    if surfaces:
        lines.append("S  0 0 0 floor  1 1 0.0  0 0 1  -1 -1 -0.1 3 5 0.1  0 0 0 0 0")
        lines.append("V  0 0 -  -1 -1 0.0  0 0 1  0 0 0")
    for i in range(panoramas):
        lines.append(f"P  pano{i}x  {i} {i % 3} 0  {1 + i} 1 1.5  0 0 0 0 0")
    for i in range(panoramas):
        lines.append(f"I  {i} {i} img{i}_d1_0 1 0  {EYE}  {K}  1280 1024  {1 + i} 1 1.5  0 0 0 0 0")
    lines += ["C  0 3 chair 3 chair 0 0 0 0 0",
              "C  1 24 kitchen#lower#cabinet 7 cabinet 0 0 0 0 0",
              "C  2 40 tv#stand 39 objects 0 0 0 0 0",
              "O  0 0 0  1 1 0.5  1 0 0  0 1 0  0.25 0.5 0.5  0 0 0 0 0 0 0 0",
              "O  1 1 1  6 2 0.4  0 1 0  -1 0 0  1.0 0.3 0.4  0 0 0 0 0 0 0 0",
              "O  2 2 -1  2 2 3.5  1 0 0  0 1 0  0.1 0.1 0.1  0 0 0 0 0 0 0 0"]
    lines += [l for l in extra_objects.split("\n") if l]
    lines += ["E  0 0 41 1.0  1 1 0.5  0.75 0.5 0 1.25 1.5 1  0 0 0 0 0",
              "E  1 1 17 1.0  6 2 0.4  5.7 1 0 6.3 3 0.8  0 0 0 0 0",
              "E  2 -1 5 1.0  0 0 0  0 0 0 1 1 0  0 0 0 0 0"]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("portals,surfaces,h_portals", [
    (1, True, None),   # the usual order: portals, S/V lines, panoramas
    (1, False, None),  # no S/V lines between the two kinds of P line
    (2, False, None),
    (1, False, 0),     # the H line understates the portals (counts mismatches are only warnings)
    (1, False, 4),     # ... or overstates them
    (0, False, 2),     # no portals at all although H says 2: every P line is a panorama
    (0, True, None),
])
def test_house_portal_and_panorama_p_lines_told_apart(tmp_path, portals, surfaces, h_portals):
    h = parse_house(_write(tmp_path / "a.house", _house(portals=portals, surfaces=surfaces, h_portals=h_portals)))
    assert [(p.index, p.region0, p.region1, p.label) for p in h.portals] == [(i, 0, 1, "door") for i in range(portals)]
    assert all(p.bbox == (2.9, 0.4, 0.0, 3.1, 1.4, 2.1) for p in h.portals)
    assert [(p.name, p.index, p.region_index, p.position) for p in h.panoramas] == [
        ("pano0x", 0, 0, (1, 1, 1.5)), ("pano1x", 1, 1, (2, 1, 1.5))]
    assert [i.panorama_index for i in h.images] == [0, 1]
    assert len(h.surfaces) == (1 if surfaces else 0)


def test_house_categories_hash_names_and_category_minus_one(tmp_path):
    h = parse_house(_write(tmp_path / "a.house", _house()))
    assert [c.mapping_name for c in h.categories] == ["chair", "kitchen lower cabinet", "tv stand"]
    assert [c.mpcat40_index for c in h.categories] == [3, 7, 39]
    assert [h.category_name(o.category_index) for o in h.objects] == ["chair", "kitchen lower cabinet", None]
    # a category index past the C lines is a clear error on the O line
    text = _house().replace("O  2 2 -1", "O  2 2 3")
    p = _write(tmp_path / "b.house", text)
    with pytest.raises(InputError) as e:
        parse_house(p)
    assert e.value.path == str(p) and e.value.line == text.splitlines().index(
        next(l for l in text.splitlines() if l.startswith("O  2 2 3"))) + 1


def test_house_objects_boxes_and_segments(tmp_path):
    h = parse_house(_write(tmp_path / "a.house", _house()))
    o = h.objects[1]  # a0 = +y, a1 = -x: a2 = a0 x a1 = +z; r0 (1.0) along y, r1 (0.3) along x
    assert np.allclose(o.axes, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    assert np.allclose(o.aabb(), [[6 - 0.3, 2 - 1.0, 0.0], [6 + 0.3, 2 + 1.0, 0.8]])
    # the E line's third field is the segment id (what face_segment holds), not the segment index
    assert h.segment_to_object() == {41: 0, 17: 1, 5: -1}


def test_house_levels_are_the_floors_ordered_by_height(tmp_path):
    h = parse_house(_write(tmp_path / "a.house", _house()))
    floors = h.floors()
    assert [(f.index, f.height, f.z_min, f.z_max) for f in floors] == [(0, 0.0, -0.1, 2.9), (1, 3.0, 2.9, 6.0)]
    assert [h.object_level(o) for o in h.objects] == [1, 1, 0]  # object -> region -> L line index


def test_house_counts_whitespace_tabs_and_crlf(tmp_path):
    base = parse_house(_write(tmp_path / "ref.house", _house()))
    text = "\n".join("\t" + l.replace("  ", " \t  ") + "   " for l in _house().splitlines()) + "\n\n"
    h = parse_house(_write(tmp_path / "a.house", text, newline="\r\n"))
    assert h.counts == {"images": 2, "panoramas": 2, "vertices": 1, "surfaces": 1, "segments": 3, "objects": 3,
                        "categories": 3, "regions": 3, "portals": 1, "levels": 2}
    assert h.warnings == []
    assert h.bbox == (-1, -1, -0.1, 9, 6, 6.0)
    for kind in ("levels", "regions", "portals", "panoramas", "images", "categories", "objects", "segments"):
        a, b = getattr(base, kind), getattr(h, kind)
        assert len(a) == len(b) and all(
            {k: v for k, v in vars(x).items() if k not in ("extrinsics", "intrinsics")}
            == {k: v for k, v in vars(y).items() if k not in ("extrinsics", "intrinsics")} for x, y in zip(a, b))
    # no trailing newline at all
    h2 = parse_house(_write(tmp_path / "b.house", _house().rstrip("\n")))
    assert len(h2.segments) == 3


def test_house_bad_lines_name_file_and_line(tmp_path):
    text = _house()
    lines = text.splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith("P  pano1x"))
    lines[k] = "P  pano1x  1 1 0  2 abc 1.5  0 0 0 0 0"
    p = _write(tmp_path / "a.house", "\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        parse_house(p)
    assert e.value.path == str(p) and e.value.line == k + 1 and "panorama" in e.value.reason
    lines = text.splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith("P  0 0 1 door"))
    lines[k] = "P  0 0 1 door  2.9 0.4"  # a portal cut short
    p = _write(tmp_path / "b.house", "\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        parse_house(p)
    assert e.value.path == str(p) and e.value.line == k + 1 and "portal" in e.value.reason
    lines = text.splitlines()
    lines.insert(k + 1, "P")  # a bare letter
    p = _write(tmp_path / "c.house", "\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        parse_house(p)
    assert e.value.path == str(p) and e.value.line == k + 2 and "fields" in e.value.reason


# ---- .semantic.txt -----------------------------------------------------------------------------------------
TXT_ROWS = [(1, "ff0000", "Kitchen  Cabinet, Lower", 0), (2, "00Ff00", "chair", 3),
            (313, "23694C", "refrigerator cabinet", 9), (40, "0000fe", " rug , ,  x ", -1)]


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
@pytest.mark.parametrize("trailing", [True, False])
@pytest.mark.parametrize("blank", [True, False])
@pytest.mark.parametrize("bom", [False, True])
def test_semantic_txt_variants(tmp_path, newline, trailing, blank, bom):
    rows = [f'{i},{hx},"{name}",{r}' for i, hx, name, r in TXT_ROWS]
    if blank:
        rows = rows[:2] + ["", "   "] + rows[2:]
    text = newline.join(["HM3D Semantic Annotations"] + rows) + (newline if trailing else "")
    p = tmp_path / "x.semantic.txt"
    p.write_bytes(text.encode("utf-8-sig" if bom else "utf-8"))
    entries = hm3d.read_semantic_txt(p)
    assert [(e.instance_id, e.name, e.region_id) for e in entries] == [(i, n, r) for i, _, n, r in TXT_ROWS]
    assert [e.rgb for e in entries] == [int(hx, 16) for _, hx, _, _ in TXT_ROWS]


def test_semantic_txt_bad_line_names_file_and_line(tmp_path):
    p = _write(tmp_path / "x.semantic.txt", 'HM3D Semantic Annotations\n\n1,FF0000,"a",0\n2,00FF00,"b"\n')
    with pytest.raises(InputError) as e:
        hm3d.read_semantic_txt(p)
    assert e.value.path == str(p) and e.value.line == 4


# ---- .semantic.glb -----------------------------------------------------------------------------------------
def _png(img) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _srgb_to_linear(c):
    c = np.asarray(c, float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _hm3d_scene(root: Path, folder="00801-HaxA7YrQdEC", split="val", semantics=True, basis_only=False,
                txt_rows=None) -> Path:
    hash_ = folder.split("-", 1)[1]
    d = root / split / folder
    pos = np.array([[0, 0, 0], [4, 0, 0], [4, 1, 0], [0, 1, 0]], float)
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)  # glTF v down
    colour = {"positions": pos, "indices": tri, "uv": uv, "image": _png(np.full((2, 2, 3), 100)),
              "mime": "image/png"}
    fx.write_glb(d / (f"{hash_}.basis.glb" if basis_only else f"{hash_}.glb"), [colour])
    if semantics:
        # one 4x1 texture over the whole quad: texels red | green | grey (unlisted) | blue; ONE face spans
        # several colours, so ids must come from the texels, not one colour per face
        sem = np.array([[[255, 0, 0], [0, 255, 0], [128, 128, 128], [0, 0, 255]]], np.uint8)
        # vertex colours say something else entirely (a linear grey): identity is in the texture only
        fx.write_glb(d / f"{hash_}.semantic.glb", [{"positions": pos, "indices": tri, "uv": uv, "image": _png(sem),
                                                    "colors": np.full((4, 3), 0.2)}])
        rows = txt_rows if txt_rows is not None else [(5, "ff0000", "bed", 0), (9, "00FF00", "Sofa,  big", 1),
                                                      (12, "0000ff", "lamp", 2), (20, "abcdef", "ghost", 2)]
        _write(d / f"{hash_}.semantic.txt", "HM3D Semantic Annotations\n"
               + "".join(f'{i},{hx},"{n}",{r}\n' for i, hx, n, r in rows))
    return d


def test_semantic_glb_ids_are_texture_colours_sampled_per_texel(tmp_path):
    _hm3d_scene(tmp_path)
    (ref,) = hm3d.discover(tmp_path)
    loaded = ref.load()
    ids = loaded.semantic.id_textures[0]
    assert ids.tolist() == [[5, 9, 0, 12]]  # lowercase hex matches; grey is not in the txt -> 0
    objs = {o.instance_id: o for o in loaded.record.objects}
    assert objs[9].raw_category == "Sofa,  big" and objs[9].region_id == 1
    # every instance shown by some texel gets an object, though both faces span several colours; 20 is listed
    # but painted nowhere: no invented box
    assert set(objs) == {5, 9, 12}
    # texel k covers x in [k, k+1) (u = x / 4): each box stays inside its own texel's strip of the quad
    for iid, (x0, x1) in {5: (0, 1), 9: (1, 2), 12: (3, 4)}.items():
        lo, hi = np.array(objs[iid].aabb)
        assert x0 <= lo[0] <= hi[0] <= x1 and 0 <= lo[1] <= hi[1] <= 1 and lo[2] == hi[2] == 0, (iid, lo, hi)


def test_vertex_colours_linear_to_srgb(tmp_path):
    hx = np.array([[0x23, 0x69, 0x4C], [255, 0, 0], [10, 128, 250]])
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    p = fx.write_glb(tmp_path / "c.glb", [{"positions": pos, "indices": [[0, 1, 2]], "colors": _srgb_to_linear(hx)}])
    mesh, _ = load_mesh(p)
    assert mesh.vertex_colors.tolist() == hx.tolist()


# ---- _semantic.ply -----------------------------------------------------------------------------------------
def _ply(path: Path, vprops, vrows, fprops, frows, fmt="binary_little_endian", header_extra=(), newline="\n",
         list_name="vertex_indices", list_types=("uchar", "int")) -> Path:
    """vprops / fprops: [(type, name)]; the face list is written where ("list", name) appears in fprops."""
    codes = {"float": "f", "double": "d", "uchar": "B", "int": "i", "uint": "I", "short": "h", "ushort": "H",
             "char": "b", "float32": "f", "uint8": "B", "int32": "i"}
    head = ["ply", f"format {fmt} 1.0", *header_extra, f"element vertex {len(vrows)}"]
    head += [f"property {t} {n}" for t, n in vprops]
    head += [f"element face {len(frows)}"]
    for t, n in fprops:
        head.append(f"property list {list_types[0]} {list_types[1]} {list_name}" if t == "list" else f"property {t} {n}")
    out = bytearray((newline.join(head + ["end_header"]) + newline).encode("ascii"))
    for row in vrows:
        out += struct.pack("<" + "".join(codes[t] for t, _ in vprops), *row)
    for row in frows:
        for (t, _), val in zip(fprops, row):
            if t == "list":
                out += struct.pack(f"<{codes[list_types[0]]}{len(val)}{codes[list_types[1]]}", len(val), *val)
            else:
                out += struct.pack("<" + codes[t], val)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(out))
    return path


VERTS = [(0, 0, 0), (2, 0, 0), (2, 2, 0), (0, 2, 0), (0, 0, 2)]
FACES = [(0, 1, 2), (0, 2, 3), (0, 1, 4)]
OBJ_IDS = [1, -1, 0]


@pytest.mark.parametrize("variant", ["plain", "comments", "normals_first", "normals_between", "vertex_index",
                                     "object_id_first", "crlf_header", "uint8_int32"])
def test_semantic_ply_variants(tmp_path, variant):
    vprops = [("float", "x"), ("float", "y"), ("float", "z"), ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]
    vrows = [(*v, 10 * i, 20, 30) for i, v in enumerate(VERTS)]
    fprops, frows = [("list", "vertex_indices"), ("int", "object_id")], [(f, o) for f, o in zip(FACES, OBJ_IDS)]
    kw = {}
    if variant == "comments":
        kw["header_extra"] = ["comment written by hand", "obj_info num_cols 1"]
    elif variant == "normals_first":
        vprops = [("float", "nx"), ("float", "ny"), ("float", "nz")] + vprops
        vrows = [(0.0, 0.0, 1.0, *r) for r in vrows]
    elif variant == "normals_between":
        vprops = vprops[:3] + [("float", "nx"), ("float", "ny"), ("float", "nz")] + vprops[3:] + [("uchar", "alpha")]
        vrows = [(*r[:3], 0.0, 0.0, 1.0, *r[3:], 255) for r in vrows]
    elif variant == "vertex_index":
        kw["list_name"] = "vertex_index"
    elif variant == "object_id_first":
        fprops, frows = fprops[::-1], [r[::-1] for r in frows]
    elif variant == "crlf_header":
        kw["newline"] = "\r\n"
    elif variant == "uint8_int32":
        kw["list_types"] = ("uint8", "int32")
    p = _ply(tmp_path / "s_semantic.ply", vprops, vrows, fprops, frows, **kw)
    warnings: list = []
    layer = mp3d.load_semantic_ply(p, None, warnings)
    assert np.allclose(layer.mesh.vertices, VERTS)
    assert layer.mesh.faces.tolist() == [list(f) for f in FACES]
    assert layer.face_instance.tolist() == [2, 0, 1]  # O index + 1; -1 -> 0
    assert layer.mesh.vertex_colors[:, 0].tolist() == [0, 10, 20, 30, 40]


def test_semantic_ply_comment_mentioning_end_header(tmp_path):
    vprops = [("float", "x"), ("float", "y"), ("float", "z"), ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]
    p = _ply(tmp_path / "s_semantic.ply", vprops, [(*v, 1, 2, 3) for v in VERTS],
             [("list", ""), ("int", "object_id")], [(f, o) for f, o in zip(FACES, OBJ_IDS)],
             header_extra=["comment this line says end_header but is a comment"])
    ply = read_ply(p)
    assert ply["face"]["object_id"].tolist() == OBJ_IDS


def test_semantic_ply_truncated_names_file(tmp_path):
    vprops = [("float", "x"), ("float", "y"), ("float", "z"), ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]
    p = _ply(tmp_path / "s_semantic.ply", vprops, [(*v, 1, 2, 3) for v in VERTS],
             [("list", ""), ("int", "object_id")], [(f, o) for f, o in zip(FACES, OBJ_IDS)])
    p.write_bytes(p.read_bytes()[:-6])
    with pytest.raises(InputError) as e:
        read_ply(p)
    assert e.value.path == str(p) and "truncated" in e.value.reason


# ---- MP3D layouts ------------------------------------------------------------------------------------------
def _jpeg(img) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, np.uint8)).save(buf, format="JPEG", quality=95)
    return buf.getvalue()


def _original_scan(root: Path, scan: str, nested: bool = False) -> Path:
    d = root / "v1" / "scans" / scan
    if nested:  # house_segmentations.zip / matterport_mesh.zip unzipped in place keep their <scan>/ prefix
        d = d / scan
    uid = "0f8c3e1b5a7d4c2e9b6a1d3f5e7c9a0b"
    m = d / "matterport_mesh" / uid
    m.mkdir(parents=True)
    (m / f"{uid}_000.jpg").write_bytes(_jpeg(np.full((8, 8, 3), 150)))
    _write(m / f"{uid}.mtl", f"newmtl m0\nKd 1 1 1\nmap_Kd {uid}_000.jpg\n")
    _write(m / f"{uid}.obj", f"mtllib {uid}.mtl\n" + "".join(f"v {x} {y} {z}\n" for x, y, z in VERTS)
           + "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0 0.5\nusemtl m0\n"
           + "".join(f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}\n" for a, b, c in FACES))
    _write(d / "house_segmentations" / f"{scan}.house", _house())
    vprops = [("float", "x"), ("float", "y"), ("float", "z"), ("float", "nx"), ("float", "ny"), ("float", "nz"),
              ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]
    # face_segment holds E-line *ids* (41 -> object 0, 17 -> object 1, 5 -> no object) and one unknown id
    _ply(d / "house_segmentations" / f"{scan}.ply", vprops, [(*v, 0, 0, 1, 9, 9, 9) for v in VERTS],
         [("list", ""), ("int", "face_material"), ("int", "face_segment"), ("int", "face_category")],
         [(FACES[0], 0, 17, 7), (FACES[1], 0, 41, 3), (FACES[2], 1, 5, 0)])
    return d


@pytest.mark.parametrize("nested", [False, True])
def test_mp3d_original_layout_discovered_and_loaded(tmp_path, nested):
    _original_scan(tmp_path, "2azQ1b91cZZ", nested=nested)
    refs = list(mp3d.discover(tmp_path))
    assert [r.env_id for r in refs] == ["mp3d-2azQ1b91cZZ"]
    files = refs[0].files
    assert files["house"].name == "2azQ1b91cZZ.house" and files["segmentation_ply"].name == "2azQ1b91cZZ.ply"
    assert files["obj"].suffix == ".obj"
    loaded = refs[0].load()
    assert loaded.semantic.face_instance.tolist() == [2, 1, 0]
    objs = {o.instance_id: o for o in loaded.record.objects}
    assert {k: o.raw_category for k, o in objs.items()} == {1: "chair", 2: "kitchen lower cabinet", 3: "unknown"}
    assert [objs[k].floor_index for k in (1, 2, 3)] == [0, 0, 1]
    assert np.allclose(objs[2].aabb, [[5.7, 1.0, 0.0], [6.3, 3.0, 0.8]])
    assert [(f.index, f.height) for f in loaded.record.floors] == [(0, 0.0), (1, 3.0)]
    assert loaded.color.vertices[:, 2].max() == pytest.approx(2.0)  # Z-up kept
    assert loaded.color.textures and loaded.color.textures[0].shape == (8, 8, 3)


def test_mp3d_habitat_semantic_ply_and_auto_discovery(tmp_path):
    scan = "17DRP5sb8fy"
    d = tmp_path / "mp3d" / scan
    _write(d / f"{scan}.house", _house())
    fx.write_glb(d / f"{scan}.glb", [{"positions": np.array(VERTS, float), "indices": np.array(FACES)}])
    vprops = [("float", "x"), ("float", "y"), ("float", "z"), ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]
    _ply(d / f"{scan}_semantic.ply", vprops, [(*v, 1, 2, 3) for v in VERTS],
         [("list", ""), ("int", "object_id")], [(FACES[0], 2), (FACES[1], -1), (FACES[2], 1)])
    _hm3d_scene(tmp_path / "hm3d")
    refs = registry.discover(tmp_path)
    assert sorted(r.env_id for r in refs) == ["hm3d-00801-HaxA7YrQdEC", f"mp3d-{scan}"]
    loaded = next(r for r in refs if r.source == "mp3d").load()
    assert loaded.semantic.face_instance.tolist() == [3, 0, 2]
    assert loaded.record.has_semantics and len(loaded.record.objects) == 3


# ---- HM3D discovery ----------------------------------------------------------------------------------------
def test_hm3d_discovery_splits_basis_only_and_unannotated(tmp_path):
    _hm3d_scene(tmp_path, "00005-yPKGKBCyYx8", split="train", semantics=False)
    _hm3d_scene(tmp_path, "00801-HaxA7YrQdEC", split="val")
    _hm3d_scene(tmp_path, "00950-abcdefghijk", split="test", basis_only=True, semantics=False)
    _hm3d_scene(tmp_path, "00803-QaLdnwvtxbs", split="minival", basis_only=True)
    refs = {r.env_id: r for r in hm3d.discover(tmp_path)}
    assert set(refs) == {"hm3d-00005-yPKGKBCyYx8", "hm3d-00801-HaxA7YrQdEC", "hm3d-00950-abcdefghijk",
                         "hm3d-00803-QaLdnwvtxbs"}
    assert {k: r.split_hint for k, r in refs.items()} == {
        "hm3d-00005-yPKGKBCyYx8": "train", "hm3d-00801-HaxA7YrQdEC": "val", "hm3d-00950-abcdefghijk": "test",
        "hm3d-00803-QaLdnwvtxbs": "minival"}
    assert set(refs["hm3d-00005-yPKGKBCyYx8"].files) == {"glb"}
    assert set(refs["hm3d-00950-abcdefghijk"].files) == {"basis_glb"}
    assert set(refs["hm3d-00803-QaLdnwvtxbs"].files) == {"basis_glb", "semantic_glb", "semantic_txt"}
    assert refs["hm3d-00950-abcdefghijk"].files["basis_glb"].name == "abcdefghijk.basis.glb"
    # an unannotated scene loads, with no semantics and no objects
    loaded = refs["hm3d-00005-yPKGKBCyYx8"].load()
    assert loaded.semantic is None and loaded.record.objects == [] and not loaded.record.has_semantics
    # a basis-only scene loads from its .basis.glb (here its images are PNG, which the reader also decodes)
    loaded = refs["hm3d-00803-QaLdnwvtxbs"].load()
    assert "basis_glb" in loaded.record.files and {o.instance_id for o in loaded.record.objects} == {5, 9, 12}
