"""Reading connectivity files and skybox faces: every bad input is an error naming the file and the panorama, and
the other panoramas still load."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from ltrrie.core.errors import InputError
from ltrrie.sources.formats import skybox as sb
from ltrrie.sources.formats.connectivity import Panorama, connectivity_json, read_connectivity

GOOD = [-0.934268, -0.00147015, -0.35657, -5.48891, 0.356526, -0.0200643, -0.93407, 1.4484, -0.00578122, -0.999798,
        0.0192692, 1.53509, 0, 0, 0, 1]  # entry 0 of the real 17DRP5sb8fy file


def _entry(pid, pose=GOOD, n=3, **kw):
    return {"image_id": pid, "pose": pose, "included": True, "visible": [False] * n, "unobstructed": [False] * n,
            "height": 1.5, **kw}


def _write(path, data):
    path.write_text(json.dumps(data))
    return path


def test_round_trip(tmp_path):
    pano = Panorama("abc", 0, np.array(GOOD, float).reshape(4, 4), True, [False], [False], 1.52)
    p = _write(tmp_path / "s_connectivity.json", connectivity_json([pano]))
    c = read_connectivity(p)
    assert not c.errors and c.panoramas[0].image_id == "abc"
    assert np.array_equal(c.panoramas[0].pose, pano.pose) and c.panoramas[0].height == 1.52
    assert c.panoramas[0].floor_z == pytest.approx(1.53509 - 1.52)


@pytest.mark.parametrize("pose, words", [
    (GOOD[:15], "pose has 15 numbers, expected 16"),
    (GOOD + [1], "pose has 17 numbers"),
    ("identity", "expected a list of 16 numbers"),
    (GOOD[:3] + ["x"] + GOOD[4:], "expected 16 finite numbers"),
    ([2 * v for v in GOOD[:11]] + GOOD[11:], "not a rotation"),  # a scaled matrix
    ([-v for v in GOOD[:3]] + GOOD[3:4] + [-v for v in GOOD[4:7]] + GOOD[7:8] + [-v for v in GOOD[8:11]] + GOOD[11:],
     "not a rotation"),  # a reflection: det -1
    (GOOD[:12] + [0, 0, 1, 1], "last row"),
])
def test_malformed_pose_names_file_and_pano_and_others_load(tmp_path, pose, words):
    p = _write(tmp_path / "scan_connectivity.json", [_entry("good0"), _entry("badpano", pose), _entry("good2")])
    c = read_connectivity(p)
    assert [x.image_id for x in c.panoramas] == ["good0", "good2"]
    assert len(c.errors) == 1
    msg = str(c.errors[0])
    assert str(p) in msg and "panorama badpano" in msg and words in msg, msg


def test_other_entry_errors(tmp_path):
    nan_pose = '[' + ', '.join(['NaN'] + [str(v) for v in GOOD[1:]]) + ']'
    def e(pid, **kw):
        return _entry(pid, n=10, **kw)

    text = json.dumps([e("a"), {"pose": GOOD}, e("c", included="yes"), e("a"), e("e", visible=[True]),
                       e("f", height="tall"), {"image_id": "g"}, "junk", e("i")])
    # NaN is not JSON, but Python's json (and the simulator's jsoncpp) read it: it must not pass as a pose
    text = text[:-1] + ', {"image_id": "n", "pose": ' + nan_pose + ', "included": true}]'
    p = tmp_path / "x_connectivity.json"
    p.write_text(text)
    c = read_connectivity(p)
    assert [x.image_id for x in c.panoramas] == ["a", "i"]
    msgs = [str(e) for e in c.errors]
    assert len(msgs) == 8 and all(str(p) in m for m in msgs)
    want = ["entry 1: no image_id", "panorama c): included is 'yes'", "entry 3 (panorama a): the image_id of entry 0",
            "panorama e): visible has 1 entries, the file has 10", "panorama f): height is 'tall'",
            "panorama g): no pose", "entry 7: str, expected an object", "panorama n): pose holds nan"]
    for w, m in zip(want, msgs):
        assert w in m, (w, m)


def test_whole_file_errors(tmp_path):
    with pytest.raises(InputError, match="connectivity file not found"):
        read_connectivity(tmp_path / "none_connectivity.json")
    p = tmp_path / "a_connectivity.json"
    p.write_text('[\n{"image_id": "x",\n "pose": [1, 2,,]}]')
    with pytest.raises(InputError) as e:
        read_connectivity(p)
    assert e.value.line == 3 and f"{p}:3: not valid JSON (Expecting value at column 16)" in str(e.value)
    p.write_text('[\n{"image_id": "x"')
    with pytest.raises(InputError, match="not valid JSON .* at the end of the file: cut off"):
        read_connectivity(p)
    _write(p, {"image_id": "x"})
    with pytest.raises(InputError, match="JSON array of panoramas"):
        read_connectivity(p)


def _face(n, value, w=None):
    img = np.full((n, w or n, 3), value, np.uint8)
    img[..., 0] = value  # B in the file
    img[..., 2] = 255 - value  # R in the file
    return img


def _write_faces(folder, pano, n=16, sizes=None):
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(6):
        h, w = (sizes or {}).get(i, (n, n))
        cv2.imwrite(str(folder / sb.face_file(pano, i)), _face(h, 40 * i, w))


def test_read_faces_rgb_and_size(tmp_path):
    d = tmp_path / sb.SKYBOX_DIR
    _write_faces(d, "p1", 16)
    files = sb.find_skybox(d, "p1")
    assert files.use() == "faces" and sb.check_skybox(files) == 16
    faces = sb.read_skybox(files)
    assert faces.shape == (6, 16, 16, 3) and faces.dtype == np.uint8
    for i in range(6):  # RGB order: R = 255 - 40 i, B = 40 i (within JPEG noise)
        assert abs(int(faces[i, 8, 8, 0]) - (255 - 40 * i)) <= 3 and abs(int(faces[i, 8, 8, 2]) - 40 * i) <= 3


def test_missing_face_names_file_and_pano(tmp_path):
    d = tmp_path / sb.SKYBOX_DIR
    _write_faces(d, "p2")
    (d / sb.face_file("p2", 4)).unlink()
    files = sb.find_skybox(d, "p2")
    with pytest.raises(InputError) as e:
        sb.check_skybox(files)
    assert e.value.path == str(d / "p2_skybox4_sami.jpg") and "panorama p2" in str(e.value)
    assert "skybox face missing" in str(e.value) and "p2_skybox_small.jpg" in str(e.value)


def test_no_skybox_at_all(tmp_path):
    files = sb.find_skybox(tmp_path, "ghost")
    with pytest.raises(InputError) as e:
        files.use()
    assert "ghost_skybox0_sami.jpg" in e.value.path and "panorama ghost" in str(e.value)
    assert "and 5 more face(s)" in str(e.value)


@pytest.mark.parametrize("sizes, bad, words", [({3: (16, 20)}, 3, "is 20x16, not square"),
                                                ({5: (32, 32)}, 5, "is 32x32, face 0 is 16x16")])
def test_wrong_face_size(tmp_path, sizes, bad, words):
    d = tmp_path / sb.SKYBOX_DIR
    _write_faces(d, "p3", 16, sizes)
    with pytest.raises(InputError) as e:
        sb.check_skybox(sb.find_skybox(d, "p3"))
    assert e.value.path == str(d / sb.face_file("p3", bad)) and "panorama p3" in str(e.value) and words in str(e.value)


def test_not_an_image(tmp_path):
    d = tmp_path / sb.SKYBOX_DIR
    _write_faces(d, "p4")
    (d / sb.face_file("p4", 2)).write_bytes(b"\xff\xd8 truncated")
    with pytest.raises(InputError) as e:
        sb.check_skybox(sb.find_skybox(d, "p4"))
    assert e.value.path.endswith("p4_skybox2_sami.jpg") and "not a readable image" in str(e.value)


def test_small_strip(tmp_path):
    d = tmp_path / sb.SKYBOX_DIR
    d.mkdir()
    rng = np.random.default_rng(0)
    faces = np.stack([np.full((64, 64, 3), 30 * i + 10, np.uint8) for i in range(6)])
    faces[:, :8] = rng.integers(0, 255, (6, 8, 64, 3), dtype=np.uint8)
    strip = sb.small_strip(faces, 32)
    assert strip.shape == (32, 192, 3)
    assert np.array_equal(strip[:, 64:96], cv2.resize(faces[2], (32, 32), interpolation=cv2.INTER_AREA))
    cv2.imwrite(str(d / sb.small_file("s")), strip[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 100])
    files = sb.find_skybox(d, "s")
    assert files.use() == "small" and sb.check_skybox(files) == 32
    got = sb.read_skybox(files)
    assert got.shape == (6, 32, 32, 3)
    for i in range(6):
        assert abs(int(got[i, 20, 20, 0]) - (30 * i + 10)) <= 2
    with pytest.raises(InputError, match="skybox face missing"):
        files.use("faces")
    cv2.imwrite(str(d / sb.small_file("t")), np.zeros((32, 100, 3), np.uint8))
    with pytest.raises(InputError, match=r"strip is 100x32, expected six square faces"):
        sb.check_skybox(sb.find_skybox(d, "t"))
