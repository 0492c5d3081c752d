"""The skybox conventions of the Matterport3DSimulator (peteanderson80/Matterport3DSimulator, src/lib/MatterSim.cpp
and NavGraph.cpp): the 36 views, the face table, the cube-map lookup (compiled kernel and the plain-numpy
formula), and the real connectivity poses."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ltrrie.sources.formats import skybox as sb
from ltrrie.sources.formats.connectivity import read_connectivity
from ltrrie.stages.render.skybox_lookup import lookup, lookup_numpy

REFERENCE = Path(__file__).resolve().parent / "data" / "reference" / "mp3d_connectivity"  # the released files

# The face table the simulator's cube-map targets give, written out again (not taken from the module under test):
# face: (looks along, image right, image down) in the panorama frame P (x right, y down, z towards face 3)
DOC_FACES = {3: ("+z", "+x", "+y"), 4: ("+x", "-z", "+y"), 1: ("-z", "-x", "+y"), 2: ("-x", "+z", "+y"),
             0: ("-y", "-x", "-z"), 5: ("+y", "-x", "+z")}


def _axis(s: str) -> np.ndarray:
    v = np.zeros(3)
    v["xyz".index(s[1])] = 1.0 if s[0] == "+" else -1.0
    return v


def _doc_lookup_coords(d_P: np.ndarray, n: int):
    """(face, u, v) of a panorama-frame ray by the document's table and formula."""
    best = max(DOC_FACES, key=lambda f: float(_axis(DOC_FACES[f][0]) @ d_P))
    look, right, down = (_axis(s) for s in DOC_FACES[best])
    cz = look @ d_P
    u = n / 2 * (right @ d_P / cz + 1) - 0.5
    v = n / 2 * (down @ d_P / cz + 1) - 0.5
    return best, min(max(u, 0), n - 1), min(max(v, 0), n - 1)


def _pose_facing(heading_deg: float, tilt_deg: float = 0.0, position=(1.0, 2.0, 1.5)) -> np.ndarray:
    """A connectivity pose whose face 3 looks along world heading ``heading_deg`` (y down = world -z), optionally
    tilted about its x axis."""
    h = math.radians(heading_deg)
    z = np.array([math.sin(h), math.cos(h), 0.0])
    y = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    R = np.stack([x, y, z], axis=1)
    t = math.radians(tilt_deg)
    tilt = np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])
    T = np.eye(4)
    T[:3, :3] = R @ tilt
    T[:3, 3] = position
    return T


def _gradient_faces(n: int) -> np.ndarray:
    """Face i: red = 40 i, green = column * 255 / (n - 1), blue = row * 255 / (n - 1) (bilinear keeps a linear ramp)."""
    ramp = np.linspace(0, 255, n)
    faces = np.empty((6, n, n, 3), np.uint8)
    for i in range(6):
        faces[i, ..., 0] = 40 * i
        faces[i, ..., 1] = np.rint(ramp)[None, :]
        faces[i, ..., 2] = np.rint(ramp)[:, None]
    return faces


def test_view_index_heading_elevation():
    seen = set()
    for k in range(36):
        h, e = sb.view_heading_elevation(k)
        assert h == (k % 12) * 30 and e == (k // 12 - 1) * 30
        assert sb.view_index(int(h // 30), int(e // 30)) == k
        seen.add((h, e))
    assert len(seen) == 36
    assert sb.view_heading_elevation(12) == (0.0, 0.0) and sb.view_heading_elevation(0) == (0.0, -30.0)
    assert sb.view_heading_elevation(35) == (330.0, 30.0)
    with pytest.raises(ValueError):
        sb.view_heading_elevation(36)
    assert sb.lab_image_name(7) == "id07.jpg" and sb.lab_image_name(35) == "id35.jpg"


def test_view_rotation_world_directions():
    for k in range(36):
        h, e = sb.view_heading_elevation(k)
        R = sb.view_rotation(h, e)
        assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        hr, er = math.radians(h), math.radians(e)
        forward = [math.sin(hr) * math.cos(er), math.cos(hr) * math.cos(er), math.sin(er)]
        assert np.allclose(R[:, 2], forward)
        assert abs(R[2, 0]) < 1e-12  # image rows stay level
        assert R[2, 1] < 0  # image down points down
    assert np.allclose(sb.view_rotation(0, 0)[:, 2], [0, 1, 0])  # heading 0: world +y
    assert np.allclose(sb.view_rotation(90, 0)[:, 2], [1, 0, 0])  # heading 90: world +x (turning right)
    assert np.allclose(sb.view_rotation(0, 0)[:, 0], [1, 0, 0])  # looking along +y, +x is to the right


def test_intrinsics_and_yaw_heading():
    K = sb.view_intrinsics()
    assert (K["width"], K["height"], K["cx"], K["cy"]) == (640, 480, 320.0, 240.0)
    assert K["fx"] == K["fy"] == pytest.approx(415.692, abs=1e-3)
    for yaw in (-179.0, -90.0, 0.0, 37.5, 90.0, 180.0):
        assert sb.yaw_of_heading(sb.heading_of_yaw(yaw)) == pytest.approx(yaw if yaw != -179.0 else -179.0)
    assert sb.heading_of_yaw(90.0) == 0.0 and sb.heading_of_yaw(0.0) == 90.0  # +y is heading 0, +x heading 90
    assert sb.nearest_heading_step(90.0) == 0 and sb.nearest_heading_step(0.0) == 3
    assert sb.nearest_heading_step(90.0 - 44.0) == 1 and sb.nearest_heading_step(90.0 - 46.0) == 2
    assert sb.nearest_heading_step(100.0) == 0 and sb.nearest_heading_step(120.0 - 0.1) == 11


def test_face_table_is_the_documents():
    for f, (look, right, down) in DOC_FACES.items():
        L, Rt, D = sb.FACE_AXES[f]
        assert np.array_equal(L, _axis(look)) and np.array_equal(Rt, _axis(right)) and np.array_equal(D, _axis(down))
        assert np.array_equal(np.cross(Rt, D), L)  # a non-mirrored pinhole image: right x down = look
    for k, f in enumerate(sb.FACE_OF_AXIS):
        want = np.zeros(3)
        want[k // 2] = -1.0 if k % 2 else 1.0
        assert np.array_equal(sb.FACE_AXES[f][0], want)


@pytest.mark.parametrize("fn", [lookup, lookup_numpy], ids=["kernel", "numpy"])
def test_lookup_follows_the_document_pixel_by_pixel(fn):
    n = 64
    faces = _gradient_faces(n)
    pose = _pose_facing(37.0, tilt_deg=2.0)
    K = sb.view_intrinsics(160, 120)
    rng = np.random.default_rng(1)
    for k in (0, 5, 12, 15, 18, 21, 26, 35):
        T = sb.view_camera_to_world(*sb.view_heading_elevation(k), pose[:3, 3])
        img = fn(faces, pose, T, K)
        for col, row in rng.integers(0, [160, 120], size=(40, 2)):
            d = np.array([(col + 0.5 - K["cx"]) / K["fx"], (row + 0.5 - K["cy"]) / K["fy"], 1.0])
            d_P = pose[:3, :3].T @ (T[:3, :3] @ d)
            face, u, v = _doc_lookup_coords(d_P, n)
            px = img[row, col].astype(float)
            assert px[0] == 40 * face, (k, col, row)
            assert px[1] == pytest.approx(u * 255 / (n - 1), abs=1.01)
            assert px[2] == pytest.approx(v * 255 / (n - 1), abs=1.01)


def test_known_pose_faces_and_orientation():
    """Face 3 looking along world +y: heading 0, 90, 180, 270 see faces 3, 4, 1, 2; up and down views reach faces
    0 and 5; within face 3 the image right is world +x and image down world -z."""
    n = 32
    faces = _gradient_faces(n)
    pose = _pose_facing(0.0)
    K = sb.view_intrinsics()
    for k, face in ((12, 3), (15, 4), (18, 1), (21, 2)):
        img = lookup(faces, pose, sb.view_camera_to_world(*sb.view_heading_elevation(k), pose[:3, 3]), K)
        assert img[240, 320, 0] == 40 * face
    img = lookup(faces, pose, sb.view_camera_to_world(0, 0, pose[:3, 3]), K)
    assert img[240, 600, 1] > img[240, 40, 1] and img[440, 320, 2] > img[40, 320, 2]
    up = lookup(faces, pose, sb.view_camera_to_world(0, 30, pose[:3, 3]), K)
    assert up[0, 320, 0] == 0  # 60 degrees up: face 0
    assert up[0, 320, 2] < 128  # near the edge face 0 shares with face 3: its top half (image down = -z)
    down = lookup(faces, pose, sb.view_camera_to_world(0, -30, pose[:3, 3]), K)
    assert down[479, 320, 0] == 200  # face 5
    assert down[479, 320, 2] > 128  # face 5's image down is +z: the edge it shares with face 3 is its bottom


def test_face_camera_round_trip_is_exact():
    """Seen through a face's own camera (90 degrees, f = N/2), the lookup gives that face back texel for texel."""
    rng = np.random.default_rng(2)
    faces = rng.integers(0, 256, (6, 48, 48, 3), dtype=np.uint8)
    pose = _pose_facing(123.0, tilt_deg=3.0)
    for f in range(6):
        T = sb.face_camera_to_world(pose, f)
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
        out = lookup(faces, pose, T, sb.face_intrinsics(48))
        assert np.array_equal(out, faces[f]), f
        assert np.array_equal(lookup_numpy(faces, pose, T, sb.face_intrinsics(48)), faces[f])


def test_kernel_agrees_with_numpy():
    rng = np.random.default_rng(3)
    faces = rng.integers(0, 256, (6, 128, 128, 3), dtype=np.uint8)
    K = sb.view_intrinsics()
    diffs = []
    for _ in range(6):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        pose = np.eye(4)
        pose[:3, :3] = R
        k = int(rng.integers(36))
        T = sb.view_camera_to_world(*sb.view_heading_elevation(k), (0, 0, 0))
        diffs.append(np.abs(lookup(faces, pose, T, K).astype(int) - lookup_numpy(faces, pose, T, K)).max(-1))
    d = np.stack(diffs)
    assert d.max() <= 1 and (d == 0).mean() >= 0.999


def _world_direction_faces(pose: np.ndarray, n: int) -> np.ndarray:
    """Faces whose texels hold the world direction they look along, as 128 + 127 * direction."""
    faces = np.empty((6, n, n, 3), np.uint8)
    c = (np.arange(n) + 0.5) / (n / 2) - 1.0
    cu, cv = np.meshgrid(c, c)
    for f in range(6):
        T = sb.face_camera_to_world(pose, f)
        d = np.stack([cu, cv, np.ones_like(cu)], -1) @ T[:3, :3].T
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        faces[f] = np.rint(128 + 127 * d).astype(np.uint8)
    return faces


@pytest.mark.parametrize("scan", ["17DRP5sb8fy", "zsNo4HB9uLZ"])
def test_real_connectivity_poses_heading_0_is_world_y(scan):
    conn = read_connectivity(REFERENCE / f"{scan}_connectivity.json")
    assert not conn.errors and conn.size == len(conn.panoramas)
    assert len(conn.included()) == {"17DRP5sb8fy": 44, "zsNo4HB9uLZ": 53}[scan]
    K = sb.view_intrinsics()
    for pano in conn.included()[:6]:
        # the panorama frame's y axis points down in the world: the faces' up is world up
        assert pano.pose[:3, 1] @ [0, 0, -1] > 0.99
        faces = _world_direction_faces(pano.pose, 64)
        for k, want in ((12, [0, 1, 0]), (15, [1, 0, 0]), (18, [0, -1, 0]), (21, [-1, 0, 0])):
            T = sb.view_camera_to_world(*sb.view_heading_elevation(k), pano.position)
            assert np.allclose(T[:3, 3], [pano.pose[0, 3], pano.pose[1, 3], pano.pose[2, 3]])
            centre = lookup(faces, pano.pose, T, K)[238:242, 318:322].reshape(-1, 3).mean(0)
            got = (centre - 128) / 127
            assert np.allclose(got, want, atol=0.03), (pano.image_id, k, got)
