"""Units of the ingest: tf buffer (chains, interpolation, errors), keyframe selection (blur, motion, stops),
image and camera-info decoding (encodings, padding, byte order, depth formats, distortion)."""
from __future__ import annotations

import math
import struct

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ltrrie.core.errors import InputError
from ltrrie.sources.robot import keyframes as kf
from ltrrie.sources.robot.options import McapIngestOptions
from ltrrie.sources.robot.messages import (
    MessageError, Undistorter, camera_model, decode_colour, decode_depth, image_meta, transforms,
)
from ltrrie.sources.robot.tf import TfBuffer, TfExtrapolation, TfNoPath, matrix_to_pose, pose_matrix


def _T(yaw_deg=0.0, t=(0, 0, 0), axis="z"):
    return pose_matrix(t, Rotation.from_euler(axis, yaw_deg, degrees=True).as_quat())


def _add(buf, parent, child, t_ns, T, static=False):
    tr, q = matrix_to_pose(T)
    buf.add(parent, child, t_ns, tr, q, static=static)


# -- tf ---------------------------------------------------------------------------------------------------------
def test_tf_chains_and_interpolates():
    b = TfBuffer()
    _add(b, "map", "odom", 0, _T(90, (1, 0, 0)), static=True)
    _add(b, "odom", "base", 0, _T(0, (0, 0, 0)))
    _add(b, "odom", "base", 1_000_000_000, _T(40, (2, 0, 0)))
    _add(b, "base", "cam", 0, _T(0, (0, 0, 1)), static=True)
    T = b.lookup("map", "cam", 250_000_000)
    want = _T(90, (1, 0, 0)) @ _T(10, (0.5, 0, 0)) @ _T(0, (0, 0, 1))
    np.testing.assert_allclose(T, want, atol=1e-12)
    np.testing.assert_allclose(b.lookup("cam", "map", 250_000_000), np.linalg.inv(want), atol=1e-12)
    # siblings: base relative to a static frame hanging under map
    _add(b, "map", "dock", 0, _T(0, (5, 5, 0)), static=True)
    np.testing.assert_allclose(b.lookup("dock", "base", 0), np.linalg.inv(_T(0, (5, 5, 0))) @ _T(90, (1, 0, 0)),
                               atol=1e-12)
    assert b.default_world("cam") == "map" and b.roots() == ["map"]


def test_tf_samples_may_arrive_out_of_order_and_never_extrapolate():
    b = TfBuffer()
    _add(b, "odom", "base", 2_000_000_000, _T(0, (2, 0, 0)))
    _add(b, "odom", "base", 1_000_000_000, _T(0, (1, 0, 0)))
    np.testing.assert_allclose(b.lookup("odom", "base", 1_500_000_000)[:3, 3], [1.5, 0, 0])
    with pytest.raises(TfExtrapolation, match="only from 1.000000s to 2.000000s"):
        b.lookup("odom", "base", 2_100_000_000)


def test_tf_errors_name_the_frames():
    b = TfBuffer()
    _add(b, "map", "a", 0, np.eye(4), static=True)
    _add(b, "other", "cam", 0, np.eye(4), static=True)
    with pytest.raises(TfNoPath, match="'cam' hangs under 'other'"):
        b.lookup("map", "cam", 0)
    with pytest.raises(TfNoPath, match="not in the tf tree"):
        b.lookup("map", "nope", 0)
    with pytest.raises(Exception, match="quaternion"):
        b.add("map", "x", 0, [0, 0, 0], [0, 0, 0, 0])
    assert b.default_world("cam") == "other"  # no map/odom above the camera: its tree's root


# -- keyframes ------------------------------------------------------------------------------------------------
def _frames(poses, sharp=None):
    sharp = sharp or [100.0] * len(poses)
    return [kf.FrameInfo(i, i * 100, T, s) for i, (T, s) in enumerate(zip(poses, sharp))]


def test_blur_and_motion_thresholds():
    poses = [_T(0, (0.1 * i, 0, 0)) for i in range(10)]
    frames = _frames(poses, [100, 5, 100, 100, 100, 100, 100, 100, 100, 100])
    kept, why = kf.select(frames, McapIngestOptions(blur_threshold=30, min_translation=0.25, min_rotation=90))
    assert [k.index for k in kept] == [0, 3, 6, 9]
    assert why[1].startswith("blurred") and why[2].startswith("too close")
    rot = [_T(7 * i) for i in range(6)]
    kept, _ = kf.select(_frames(rot), McapIngestOptions(min_translation=1.0, min_rotation=20))
    assert [k.index for k in kept] == [0, 3]


def test_sharpness_falls_with_blur():
    rng = np.random.default_rng(0)
    img = (rng.random((240, 320, 3)) * 255).astype(np.uint8)
    img = cv2.resize(cv2.resize(img, (80, 60), interpolation=cv2.INTER_AREA), (320, 240),
                     interpolation=cv2.INTER_NEAREST)
    assert kf.sharpness(img) > 10 * kf.sharpness(cv2.GaussianBlur(img, (0, 0), 3))
    big = cv2.resize(img, (1280, 960), interpolation=cv2.INTER_NEAREST)
    assert kf.sharpness(big) == pytest.approx(kf.sharpness(cv2.resize(big, (640, 480), interpolation=cv2.INTER_AREA)))


def _cam(x, y, heading_deg):
    """A level camera at (x, y, 1) looking along world heading."""
    from ltrrie.core.frames import camera_to_world_from_yaw

    return camera_to_world_from_yaw((x, y, 1.0), math.radians(heading_deg))


def test_stops_with_headings_keep_the_sharpest_frame_per_heading():
    # the robot drives to (2, 0), turns there through -70..70 degrees, then drives on
    poses = [_cam(0.5 * i, 0, 0) for i in range(4)]
    headings = list(range(-70, 75, 5))
    poses += [_cam(2.0 + 0.01 * (j % 2), 0, h) for j, h in enumerate(headings)]
    poses += [_cam(2.5, 0, 0), _cam(3.0, 0, 0)]
    sharp = [100.0] * len(poses)
    i60 = 4 + headings.index(60)
    sharp[i60 + 1] = 150.0  # heading 65: sharper, still within tolerance of 60
    stops = [kf.Stop("s1", 2.0, 0.0, [0.0, -60.0, 60.0])]
    kept, why = kf.select(_frames(poses, sharp), McapIngestOptions(stop_radius=0.3, stop_yaw_tolerance=10), stops)
    got = {k.yaw_offset_deg: k.index for k in kept}
    assert set(got) == {0.0, -60.0, 60.0} and all(k.viewpoint == "s1" for k in kept)
    assert got[60.0] == i60 + 1 and got[0.0] == 4 + headings.index(0)
    assert "not within 0.3 m of a stop point" in why[0]
    assert "sharper frame" in why[i60]


def test_stops_without_headings_use_the_motion_thresholds():
    poses = [_cam(1.0, 1.0, h) for h in range(0, 180, 10)]
    kept, _ = kf.select(_frames(poses), McapIngestOptions(min_rotation=45), [kf.Stop("a", 1.0, 1.0)])
    assert [k.yaw_offset_deg for k in kept] == [0.0, 50.0, 100.0, 150.0]


def test_read_stops(tmp_path):
    j = tmp_path / "s.json"
    j.write_text('{"stops": [{"id": "kitchen", "x": 1, "y": 2, "yaw_deg": [0, 60]}, {"x": 3, "y": 4}]}')
    s = kf.read_stops(j)
    assert [(x.stop_id, x.x, x.y, x.yaws_deg) for x in s] == [("kitchen", 1.0, 2.0, [0.0, 60.0]),
                                                              ("stop001", 3.0, 4.0, [])]
    t = tmp_path / "s.txt"
    t.write_text("# x y yaw\n1, 2, 90\n\n3 4\n")
    assert [(x.x, x.y, x.yaws_deg) for x in kf.read_stops(t)] == [(1.0, 2.0, [90.0]), (3.0, 4.0, [])]
    t.write_text("1 2\nfoo\n")
    with pytest.raises(InputError, match=r"s.txt:2: expected numbers"):
        kf.read_stops(t)


# -- images ---------------------------------------------------------------------------------------------------
def _raw(img, enc, step=None, big=0):
    h = img.shape[0]
    data = np.ascontiguousarray(img).tobytes()
    row = len(data) // h
    step = step or row
    padded = b"".join(data[r * row:(r + 1) * row] + b"\0" * (step - row) for r in range(h))
    return {"header": {"stamp": {"sec": 1, "nanosec": 5}, "frame_id": "/cam"}, "height": h, "width": img.shape[1],
            "encoding": enc, "is_bigendian": big, "step": step, "data": padded}


def test_raw_colour_encodings_with_row_padding():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    for enc, img in [("rgb8", rgb), ("bgr8", rgb[:, :, ::-1]),
                     ("rgba8", np.dstack([rgb, np.full((5, 7), 9, np.uint8)])),
                     ("bgra8", np.dstack([rgb[:, :, ::-1], np.full((5, 7), 9, np.uint8)]))]:
        msg = _raw(img, enc, step=img.shape[1] * img.shape[2] + 3)
        meta = image_meta(msg, "sensor_msgs/msg/Image")
        assert meta.t_ns == 1_000_000_005 and meta.frame_id == "cam"
        np.testing.assert_array_equal(decode_colour(msg, meta), rgb)
    mono = rgb[:, :, 0]
    out = decode_colour(_raw(mono, "mono8"), image_meta(_raw(mono, "mono8"), "sensor_msgs/msg/Image"))
    assert out.shape == (5, 7, 3) and (out[:, :, 1] == mono).all()


def test_raw_depth_encodings_and_byte_order():
    mm = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    for big in (0, 1):
        msg = _raw(mm.astype(">u2" if big else "<u2"), "16UC1", big=big)
        np.testing.assert_array_equal(decode_depth(msg, image_meta(msg, "sensor_msgs/msg/Image")), mm)
    m = (mm / 1000).astype(np.float32)
    m[0, 0] = np.nan
    msg = _raw(m, "32FC1")
    d = decode_depth(msg, image_meta(msg, "sensor_msgs/msg/Image"))
    assert d.dtype == np.float32 and np.isnan(d[0, 0]) and d[2, 3] == pytest.approx(11.0)
    from ltrrie.sources.robot.writer import depth_metres

    assert depth_metres(d)[0, 0] == 0 and depth_metres(d)[2, 3] == pytest.approx(11.0)
    assert depth_metres(mm)[2, 3] == 11.0


def test_compressed_depth_and_unknown_formats():
    mm = (np.arange(20, dtype=np.uint16).reshape(4, 5) + 1) * 321
    png = cv2.imencode(".png", mm)[1].tobytes()
    msg = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "c"}, "format": "16UC1; compressedDepth png",
           "data": struct.pack("<iff", 0, 0.0, 0.0) + png}
    np.testing.assert_array_equal(decode_depth(msg, image_meta(msg, "sensor_msgs/msg/CompressedImage")), mm)
    msg = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "c"}, "format": "theora", "data": b"x"}
    with pytest.raises(MessageError, match="theora"):
        decode_colour(msg, image_meta(msg, "sensor_msgs/msg/CompressedImage"))
    with pytest.raises(MessageError, match="expected 3 rows"):
        bad = _raw(np.zeros((3, 4, 3), np.uint8), "rgb8")
        bad["data"] = bad["data"][:-1]
        decode_colour(bad, image_meta(bad, "sensor_msgs/msg/Image"))


def test_foxglove_json_messages():
    import base64

    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[:, :3] = (200, 10, 10)
    jpeg = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()
    msg = {"timestamp": {"sec": 2, "nsec": 7}, "frame_id": "cam", "format": "png",
           "data": base64.b64encode(jpeg).decode()}
    meta = image_meta(msg, "foxglove.CompressedImage")
    assert meta.t_ns == 2_000_000_007 and meta.frame_id == "cam"
    np.testing.assert_array_equal(decode_colour(msg, meta), rgb)
    tf = {"timestamp": {"sec": 1, "nsec": 0}, "parent_frame_id": "world", "child_frame_id": "cam",
          "translation": {"x": 1, "y": 2, "z": 3}, "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}
    assert list(transforms(tf, "foxglove.FrameTransform")) == [("world", "cam", 1_000_000_000, [1, 2, 3], [0, 0, 0, 1])]


def test_camera_info_shifts_the_principal_point_to_ltrrie_pixels():
    info = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "cam"}, "width": 640, "height": 480,
            "distortion_model": "plumb_bob", "d": [0.0] * 5, "k": [500, 0, 319.5, 0, 501, 239.5, 0, 0, 1],
            "r": [1, 0, 0, 0, 1, 0, 0, 0, 1], "p": [500, 0, 319.5, 0, 0, 501, 239.5, 0, 0, 0, 1, 0],
            "binning_x": 0, "binning_y": 0, "roi": {"x_offset": 0, "y_offset": 0, "width": 0, "height": 0}}
    cam = camera_model(info)
    assert not cam.distorted
    assert cam.intrinsics() == {"width": 640, "height": 480, "fx": 500.0, "fy": 501.0, "cx": 320.0, "cy": 240.0}
    with pytest.raises(MessageError, match="binning"):
        camera_model({**info, "binning_x": 2})


def test_distorted_images_are_undistorted_to_P():
    """A checkerboard seen through a plumb_bob lens comes out with straight lines at the P intrinsics."""
    W, H = 320, 240
    K = np.array([[260.0, 0, 159.5], [0, 260.0, 119.5], [0, 0, 1]])
    D = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])
    sq = ((np.indices((H, W)) // 20).sum(0) % 2 * 255).astype(np.uint8)
    pinhole = np.dstack([sq] * 3)
    # distort: for every distorted pixel, where it comes from in the pinhole image (same K)
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    pts = cv2.undistortPoints(np.stack([u.ravel(), v.ravel()], 1)[:, None], K, D, P=K).reshape(H, W, 2)
    distorted = cv2.remap(pinhole, pts[..., 0], pts[..., 1], cv2.INTER_LINEAR)
    info = {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "cam"}, "width": W, "height": H,
            "distortion_model": "plumb_bob", "d": D.tolist(), "k": K.ravel().tolist(),
            "r": [1, 0, 0, 0, 1, 0, 0, 0, 1], "p": np.hstack([K, np.zeros((3, 1))]).ravel().tolist()}
    cam = camera_model(info)
    assert cam.distorted
    out = Undistorter()(distorted, cam)
    centre = (slice(40, 200), slice(50, 270))
    err = np.abs(out[centre].astype(int) - pinhole[centre]).mean()
    assert err < 12 and np.abs(distorted[centre].astype(int) - pinhole[centre]).mean() > 3 * err
    assert cam.intrinsics()["fx"] == 260.0 and cam.intrinsics()["cx"] == 160.0
