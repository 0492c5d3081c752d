"""The .house parser on hand-written files in the Matterport3D .house format (ASCII 1.1)."""
from __future__ import annotations

import numpy as np
import pytest

import scene_fixtures as fx
from ltrrie.core.errors import InputError
from ltrrie.sources.formats.house import parse_house

EYE = " ".join(["1 0 0 0", "0 1 0 0", "0 0 1 0", "0 0 0 1"])
K = "500 0 320 0 500 240 0 0 1"

FULL = f"""ASCII 1.1
H  full house  2 2 1 1 1 1 2 2 1 1  0 0 0 0 0  -1 -2 -0.2 7 8 3.1  0 0 0 0 0
L  0 2 -  3 3 0.05  -1 -2 -0.2 7 8 3.1  0 0 0 0 0
R  0 0 0 0 k  1 1 0.05  -1 -2 -0.2 3 4 2.7  2.65 0 0 0 0
R  1 0 0 0 l  5 5 0.05  3 4 -0.2 7 8 2.7  2.65 0 0 0 0
P  0 0 1 door  2.9 3.9 0 3.1 4.1 2.1  0 0 0 0
S  0 0 0 floor  1 1 0.05  0 0 1  -1 -2 -0.2 3 4 0.1  0 0 0 0 0
V  0 0 corner  -1 -2 0.05  0 0 1  0 0 0
P  pano_a 0 0 0  1 1 1.5  0 0 0 0 0
P  pano_b 1 1 0  5 5 1.5  0 0 0 0 0
I  0 0 img_a_0 0 0  {EYE}  {K}  640 480  1 1 1.5  0 0 0 0 0
I  1 1 img_b_0 1 2  {EYE}  {K}  1280 1024  5 5 1.5  0 0 0 0 0
C  0 3 dining#chair 3 chair 0 0 0 0 0
C  1 1 wall 1 wall 0 0 0 0 0
O  0 1 0  2 3 0.4  0 1 0  -1 0 0  0.3 0.2 0.4  0 0 0 0 0 0 0 0
E  0 0 7 0.5  2 3 0.4  1.8 2.7 0 2.2 3.3 0.8  0 0 0 0 0
"""


def _write(tmp_path, text, name="x.house"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_parses_every_record_kind(tmp_path):
    h = parse_house(_write(tmp_path, FULL))
    assert (h.name, h.label) == ("full", "house")
    assert h.counts == {"images": 2, "panoramas": 2, "vertices": 1, "surfaces": 1, "segments": 1, "objects": 1,
                        "categories": 2, "regions": 2, "portals": 1, "levels": 1}
    assert h.bbox == (-1, -2, -0.2, 7, 8, 3.1)
    assert [r.label for r in h.regions] == ["k", "l"] and h.regions[0].height == 2.65
    assert len(h.portals) == 1 and h.portals[0].label == "door" and (h.portals[0].region0, h.portals[0].region1) == (0, 1)
    assert [p.name for p in h.panoramas] == ["pano_a", "pano_b"] and h.panoramas[1].region_index == 1
    assert h.surfaces[0].normal == (0, 0, 1) and h.vertices[0].label == "corner"
    assert h.images[1].name == "img_b_0" and (h.images[1].width, h.images[1].height) == (1280, 1024)
    assert np.allclose(h.images[0].extrinsics, np.eye(4)) and h.images[0].intrinsics[0, 2] == 320
    assert h.categories[0].mapping_name == "dining chair" and h.categories[0].mpcat40_name == "chair"
    assert h.segments[0].id == 7 and h.segment_to_object() == {7: 0}
    assert h.warnings == []


def test_object_oriented_box(tmp_path):
    h = parse_house(_write(tmp_path, FULL))
    o = h.objects[0]
    assert np.allclose(o.axes, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # a2 = a0 x a1
    assert np.allclose(o.aabb(), [[2 - 0.2, 3 - 0.3, 0.0], [2 + 0.2, 3 + 0.3, 0.8]])
    assert h.category_name(o.category_index) == "dining chair"
    obb = o.obb()
    assert obb.half_extents == [0.3, 0.2, 0.4] and obb.center == [2, 3, 0.4]


def test_portals_and_panoramas_told_apart_without_surfaces(tmp_path):
    text = "\n".join(l for l in FULL.splitlines() if not l.startswith(("S ", "V "))) + "\n"
    h = parse_house(_write(tmp_path, text))
    assert len(h.portals) == 1 and [p.name for p in h.panoramas] == ["pano_a", "pano_b"]


def test_floors_from_levels(tmp_path):
    h = parse_house(_write(tmp_path, fx.HOUSE))
    floors = h.floors()
    assert [(f.index, f.height, f.z_min, f.z_max, f.source) for f in floors] == [
        (0, 0.0, -0.1, 2.9, "house"), (1, 3.0, 2.9, 6.0, "house")]


def test_rotated_object_box(tmp_path):
    h = parse_house(_write(tmp_path, fx.HOUSE))
    o = h.objects[1]
    half = 1 * np.sqrt(0.5) + 0.5 * np.sqrt(0.5)
    assert np.allclose(o.aabb(), [[2 - half, 1 - half, 3.0], [2 + half, 1 + half, 4.0]])


def test_count_mismatch_is_a_warning(tmp_path):
    text = FULL.replace("H  full house  2 2 1 1 1 1 2 2 1 1", "H  full house  2 2 1 1 1 1 2 3 1 1")
    h = parse_house(_write(tmp_path, text))
    assert any("3 regions" in w for w in h.warnings)


@pytest.mark.parametrize("old,new,line,reason", [
    ("C  0 3 dining#chair 3 chair", "C  0 3 dining#chair x chair", 13, "field 4 should be an integer"),
    ("O  0 1 0  2 3 0.4", "O  0 1 0  2 3 abc", 15, "field 6 should be a number"),
    ("O  0 1 0  2 3 0.4", "O  0 1 0  2 3 nan", 15, "field 6 is 'nan'"),
    ("E  0 0 7 0.5  2 3 0.4  1.8 2.7 0 2.2 3.3 0.8  0 0 0 0 0", "E  0 0 7", 16, "segment line has 4 fields"),
    ("V  0 0 corner", "X  0 0 corner", 8, "unknown record type 'X'"),
    ("O  0 1 0  2 3", "O  0 1 5  2 3", 15, "category_index 5 is not a C line"),
    ("E  0 0 7", "E  0 3 7", 16, "object_index 3 is not an O line"),
    ("R  1 0 0 0 l", "R  2 0 0 0 l", 5, "region index 2, expected 1"),
])
def test_bad_line_names_file_and_line(tmp_path, old, new, line, reason):
    assert old in FULL
    p = _write(tmp_path, FULL.replace(old, new))
    with pytest.raises(InputError) as e:
        parse_house(p)
    assert e.value.path == str(p) and e.value.line == line
    assert reason in e.value.reason


def test_not_a_house_file(tmp_path):
    with pytest.raises(InputError) as e:
        parse_house(_write(tmp_path, "hello\n"))
    assert e.value.line == 1
    with pytest.raises(InputError) as e:
        parse_house(_write(tmp_path, "ASCII 1.1\nL  0 1 -  2 2 0.0  -1 -1 -0.1 6 5 2.9\n"))
    assert "no H line" in e.value.reason
