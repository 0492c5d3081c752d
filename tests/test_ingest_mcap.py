"""ltrrie ingest mcap on real ROS 2 MCAP logs (written with mcap_ros2.writer) of a robot in a rendered home."""
from __future__ import annotations

import json

import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core.frames import intrinsics_from_hfov
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.sources.robot.mcap_ros2 import ingest_mcap
from ltrrie.sources.robot.options import McapIngestOptions
from ltrrie.core.layout import env_dir
from ltrrie.core.records import Scene, View
from ltrrie.core.views import read_depth_mm, read_rgb

from test_ingest_fixtures import home, write_robot_log  # noqa: F401  (home is a fixture)

KEEP_ALL = McapIngestOptions(min_translation=0.0, min_rotation=0.0)


def assert_same_picture(path, rgb):
    """The JPEG at ``path`` shows ``rgb``: close, and much closer than with its channels swapped."""
    img = read_rgb(path).astype(int)
    err = np.abs(img - rgb).mean()
    assert err < 10 and err < 0.5 * np.abs(img[:, :, ::-1] - rgb).mean()


def _views(build, env):
    return read_jsonl(env_dir(build, env) / "views.jsonl", View)


def test_poses_intrinsics_and_depth_equal_the_known_ones(tmp_path, home):
    log = tmp_path / "robot.mcap"
    truth, intr = write_robot_log(log, home, n_images=10, blurred=(3, 7))
    rc = main(["ingest", "mcap", str(log), "--out", str(tmp_path / "b"), "--env", "lab", "--quiet",
               "--min-translation", "0", "--min-rotation", "0"])
    assert rc == 0
    env = env_dir(tmp_path / "b", "lab")
    scene = read_json(env / "scene.json", Scene)
    assert scene.source == "robot" and scene.env_id == "lab" and not scene.has_semantics and not scene.objects
    views = _views(tmp_path / "b", "lab")
    stamps = sorted(truth)
    kept_stamps = [s for i, s in enumerate(stamps) if i not in (3, 7)]
    assert [v.timestamp_ns for v in views] == kept_stamps  # the two blurred frames are dropped, the rest kept
    for v in views:
        T, rgb, dep = truth[v.timestamp_ns]
        np.testing.assert_allclose(np.asarray(v.camera_to_world), T, atol=1e-9)  # interpolated tf == known pose
        assert v.intrinsics.model_dump() == pytest.approx(intr)
        assert (v.width, v.height) == (320, 240) and v.scale_known
        assert_same_picture(env / v.image, rgb)
        d = read_depth_mm(env / v.depth)
        np.testing.assert_array_equal(d, np.round(dep * 1000).astype(np.uint16))
    report = json.loads((env / "ingest_report.json").read_text())
    assert report["world_frame"] == "map" and report["camera_frame"] == "head_camera_optical"
    assert report["depth_topic"] == "/head_camera/depth/image_raw"
    assert [d["reason"].split(" (")[0] for d in report["dropped"]] == ["blurred", "blurred"]


def test_nearest_tf_sample_would_be_wrong(tmp_path, home):
    """The tf stream runs at 30 Hz and images sit between samples: interpolation is what makes poses exact."""
    from test_ingest_fixtures import T_BASE_HEAD, T_HEAD_OPTICAL, Robot

    truth, _ = write_robot_log(tmp_path / "r.mcap", home, n_images=3, depth=False)
    t = sorted(truth)[1] / 1e9
    robot = Robot(home)
    nearest = robot.T_map_odom @ robot.odom_base(round(t * 30) / 30) @ T_BASE_HEAD @ T_HEAD_OPTICAL
    assert np.linalg.norm(nearest[:3, 3] - truth[sorted(truth)[1]][0][:3, 3]) > 0.005


def test_frames_outside_the_tf_stream_are_dropped_with_a_reason(tmp_path, home):
    log = tmp_path / "r.mcap"
    truth, _ = write_robot_log(log, home, n_images=6, depth=False, tf_end_s=0.45)  # odom -> base_link ends early
    ingest_mcap(log, tmp_path / "b", "e", KEEP_ALL, quiet=True)
    assert [v.timestamp_ns for v in _views(tmp_path / "b", "e")] == sorted(truth)[:4]
    report = json.loads((env_dir(tmp_path / "b", "e") / "ingest_report.json").read_text())
    assert [d["t_ns"] for d in report["dropped"]] == sorted(truth)[4:]
    assert all("no transform odom -> base_link" in d["reason"] for d in report["dropped"])


def test_compressed_images_keep_their_jpeg_and_world_frame_option(tmp_path, home):
    log = tmp_path / "c.mcap"
    truth, _ = write_robot_log(log, home, n_images=4, compressed=True, depth=False)
    env = ingest_mcap(log, tmp_path / "b", "c", KEEP_ALL.model_copy(update={"frame": "odom"}), quiet=True)
    views = _views(tmp_path / "b", "c")
    assert len(views) == 4
    from test_ingest_fixtures import Robot

    T_odom_map = np.linalg.inv(Robot(home).T_map_odom)
    for v in views:
        np.testing.assert_allclose(np.asarray(v.camera_to_world), T_odom_map @ truth[v.timestamp_ns][0], atol=1e-9)
        assert (env / v.image).read_bytes()[:2] == b"\xff\xd8"
        assert v.depth is None


def test_bgr8_images_come_out_rgb(tmp_path, home):
    log = tmp_path / "bgr.mcap"
    truth, _ = write_robot_log(log, home, n_images=2, encoding="bgr8", depth=False)
    env = ingest_mcap(log, tmp_path / "b", "x", KEEP_ALL, quiet=True)
    v = _views(tmp_path / "b", "x")[0]
    assert_same_picture(env / v.image, truth[v.timestamp_ns][1])


def test_pose_thresholds_thin_out_frames(tmp_path, home):
    log = tmp_path / "r.mcap"
    write_robot_log(log, home, n_images=12, depth=False)
    ingest_mcap(log, tmp_path / "b", "k", McapIngestOptions(min_translation=0.25, min_rotation=30.0), quiet=True)
    views = _views(tmp_path / "b", "k")
    # the robot moves 0.054 m per frame: a frame is kept every 0.25 m, i.e. every 5th frame
    assert 2 <= len(views) <= 3
    for a, b in zip(views, views[1:]):
        d = np.linalg.norm(np.asarray(a.camera_to_world)[:3, 3] - np.asarray(b.camera_to_world)[:3, 3])
        assert d >= 0.25
    report = json.loads((env_dir(tmp_path / "b", "k") / "ingest_report.json").read_text())
    assert report["frames_read"] == 12 and report["kept"] == len(views)
    assert all(d["reason"].startswith("too close") for d in report["dropped"])


def test_stop_points_keep_only_frames_there(tmp_path, home):
    from test_ingest_fixtures import Robot

    log = tmp_path / "r.mcap"
    truth, _ = write_robot_log(log, home, n_images=12, depth=False)
    stamps = sorted(truth)
    p = Robot(home).camera_pose(stamps[6] / 1e9)[:3, 3]
    stops = tmp_path / "stops.txt"
    stops.write_text(f"# x y\n{p[0]:.4f} {p[1]:.4f}\n")
    rc = main(["ingest", "mcap", str(log), "--out", str(tmp_path / "b"), "--env", "s", "--quiet", "--no-depth",
               "--stops", str(stops), "--stop-radius", "0.06", "--min-translation", "0", "--min-rotation", "0"])
    assert rc == 0
    views = _views(tmp_path / "b", "s")
    assert [v.timestamp_ns for v in views] == [stamps[5], stamps[6], stamps[7]]  # within 6 cm of the stop
    assert {v.viewpoint_id for v in views} == {"stop000"}


# -- bad input -------------------------------------------------------------------------------------------------
def _ingest_error(tmp_path, log, capsys, *extra):
    rc = main(["ingest", "mcap", str(log), "--out", str(tmp_path / "b"), "--env", "e", "--quiet", *extra])
    assert rc == 2
    assert not (tmp_path / "b" / "scenes" / "e").exists()
    return capsys.readouterr().err


def _ingest_a_prefix(tmp_path, log, truth, at_least):
    """``ingest mcap`` of a damaged log with every frame kept: it succeeds with the first frames only (at least
    ``at_least``, not all), in order. Returns the environment folder and its views."""
    rc = main(["ingest", "mcap", str(log), "--out", str(tmp_path / "b"), "--env", "e", "--min-translation", "0",
               "--min-rotation", "0"])
    assert rc == 0
    views = _views(tmp_path / "b", "e")
    stamps = sorted(truth)
    assert at_least <= len(views) < len(stamps)
    assert [v.timestamp_ns for v in views] == stamps[:len(views)]  # the frames before the damage, in order
    return env_dir(tmp_path / "b", "e"), views


def test_a_log_cut_off_while_recording_gives_the_frames_before_the_cut(tmp_path, home, capsys):
    """No summary or footer, the last chunk unfinished (a crash, the power lost): the complete chunks are read in
    file order, as a ROS 1 bag without its index is, and the report says so and how to make an indexed copy."""
    log = tmp_path / "t.mcap"
    truth, intr = write_robot_log(log, home, n_images=10, truncate=0.6)
    env, views = _ingest_a_prefix(tmp_path, log, truth, at_least=3)
    for v in views:
        T, rgb, dep = truth[v.timestamp_ns]
        np.testing.assert_allclose(np.asarray(v.camera_to_world), T, atol=1e-9)
        assert v.intrinsics.model_dump() == pytest.approx(intr)
        assert_same_picture(env / v.image, rgb)
        np.testing.assert_array_equal(read_depth_mm(env / v.depth), np.round(dep * 1000).astype(np.uint16))
    note = json.loads((env / "ingest_report.json").read_text())["notes"][0]
    assert "truncated MCAP" in note and "up to the cut" in note and "mcap recover t.mcap" in note
    assert str(log) in note and " at t=" in note
    assert "note: " in capsys.readouterr().out


def _damage_chunk(log, which):
    """Zero 64 bytes in the middle of the log's chunk ``which`` (in file order): its zstd data no longer
    decompresses."""
    from mcap.reader import make_reader

    with open(log, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    c = chunks[which]
    data = bytearray(log.read_bytes())
    mid = c.chunk_start_offset + c.chunk_length // 2
    data[mid:mid + 64] = bytes(64)
    log.write_bytes(bytes(data))
    return len(chunks)


def test_a_damaged_chunk_ends_the_log_there_with_a_note(tmp_path, home, capsys):
    """A chunk in the middle that does not decompress (zstd's error, which used to end the ingest with a
    traceback): the messages before it are ingested, as a damaged ROS bag is read as far as it goes, and the note
    names the last good message; a damaged first chunk is one error."""
    log = tmp_path / "d.mcap"
    truth, intr = write_robot_log(log, home, n_images=10)
    assert _damage_chunk(log, 2) >= 3
    env, views = _ingest_a_prefix(tmp_path, log, truth, at_least=2)
    for v in views:
        np.testing.assert_allclose(np.asarray(v.camera_to_world), truth[v.timestamp_ns][0], atol=1e-9)
    note = json.loads((env / "ingest_report.json").read_text())["notes"][0]
    assert "damaged, read as far as it goes" in note and "ZstdError" in note and " at t=" in note
    assert "note: " in capsys.readouterr().out
    (tmp_path / "again").mkdir()
    first = tmp_path / "again" / "f.mcap"
    write_robot_log(first, home, n_images=6)
    _damage_chunk(first, 0)
    err = _ingest_error(tmp_path / "again", first, capsys)
    assert str(first) in err and "is readable" in err and "Traceback" not in err


def test_a_log_cut_before_its_first_message_names_the_file_and_the_fix(tmp_path, home, capsys):
    log = tmp_path / "t.mcap"
    write_robot_log(log, home, n_images=6, truncate=0.05)  # inside the first chunk: no message is readable
    err = _ingest_error(tmp_path, log, capsys)
    assert "truncated" in err and "mcap recover" in err and str(log) in err
    assert "no message is readable" in err and "Traceback" not in err


def test_missing_camera_info(tmp_path, home, capsys):
    log = tmp_path / "noinfo.mcap"
    write_robot_log(log, home, n_images=3, camera_info=False, depth=False)
    err = _ingest_error(tmp_path, log, capsys)
    assert "no camera info topic" in err and "sensor_msgs/msg/CameraInfo" in err


def test_tf_without_a_path_to_the_camera(tmp_path, home, capsys):
    log = tmp_path / "notf.mcap"
    write_robot_log(log, home, n_images=3, static_head=False, depth=False)
    err = _ingest_error(tmp_path, log, capsys)
    assert "/head_camera/image_raw at t=0.113000s" in err and "head_camera_optical" in err
    assert "not in the tf tree" in err


def test_unknown_encoding_names_topic_and_time(tmp_path, home, capsys):
    log = tmp_path / "yuv.mcap"
    write_robot_log(log, home, n_images=2, encoding="yuv422", depth=False)
    err = _ingest_error(tmp_path, log, capsys)
    assert "/head_camera/image_raw at t=0.113000s" in err and "unknown image encoding 'yuv422'" in err


def test_several_image_topics_are_listed(tmp_path, home, capsys):
    log = tmp_path / "two.mcap"
    write_robot_log(log, home, n_images=2, depth=False, extra_image_topic="/front_camera/image_raw")
    err = _ingest_error(tmp_path, log, capsys)
    assert "several image topics" in err and "/front_camera/image_raw" in err and "--image-topic" in err
    rc = main(["ingest", "mcap", str(log), "--out", str(tmp_path / "b"), "--env", "e", "--quiet",
               "--image-topic", "/head_camera/image_raw", "--min-translation", "0", "--min-rotation", "0"])
    assert rc == 0 and len(_views(tmp_path / "b", "e")) == 2


def test_existing_environment_needs_overwrite(tmp_path, home, capsys):
    log = tmp_path / "r.mcap"
    write_robot_log(log, home, n_images=2, depth=False)
    args = ["ingest", "mcap", str(log), "--out", str(tmp_path / "b"), "--env", "e", "--quiet"]
    assert main(args) == 0
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err
    assert main(args + ["--overwrite"]) == 0


def test_protobuf_channels_are_named_not_misread(tmp_path, capsys):
    from mcap.writer import Writer

    log = tmp_path / "pb.mcap"
    with open(log, "wb") as f:
        w = Writer(f)
        w.start()
        for topic, name in [("/cam/image", "foxglove.CompressedImage"),
                            ("/cam/calibration", "foxglove.CameraCalibration"), ("/tf", "foxglove.FrameTransform")]:
            ch = w.register_channel(topic, "protobuf", w.register_schema(name, "protobuf", b"\x00"))
            w.add_message(ch, log_time=1, publish_time=1, data=b"\x00")
        w.finish()
    err = _ingest_error(tmp_path, log, capsys)
    assert "/cam/image: message encoding 'protobuf'" in err


# -- image header stamps out of log order ----------------------------------------------------------------------
T0 = 1_700_000_000_000_000_000  # stamps in wall-clock seconds, as a robot's
SMALL = (64, 48)


def stamped_frames(kind: str) -> list[tuple[int, int, int]]:
    """(log time, image stamp, depth stamp) of 12 frames, in log order, each depth frame logged right after its
    colour frame. 'in order': 10 Hz, the depth 2 ms after the image; 'swapped': neighbours' stamps swapped (100 ms
    apart), the depth carrying exactly its image's stamp; 'jitter': 30 Hz, each two neighbours logged in the other's
    order (a stamp 33 ms off its log time) with up to 6 ms of noise, the depth 1 ms after the image (a neighbour's
    depth may be within 25 ms too)."""
    if kind == "in order":
        return [(T0 + 113_000_000 + k * 100_000_000,) * 2 + (T0 + 115_000_000 + k * 100_000_000,) for k in range(12)]
    if kind == "swapped":
        stamps = [T0 + 200_000_000 + k * 100_000_000 for k in range(12)]
        return [(stamps[j], stamps[j ^ 1], stamps[j ^ 1]) for j in range(12)]
    stamps = [T0 + 200_000_000 + round(k * 1e9 / 30) for k in range(12)]
    noise = np.random.default_rng(3).integers(-6_000_000, 6_000_001, 12)
    return [(stamps[j], stamps[j ^ 1] + int(noise[j]), stamps[j ^ 1] + int(noise[j]) + 1_000_000) for j in range(12)]


def frame_pictures(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame k's picture (a sharp checkerboard of its own colours and offset) and depth (k's own constant, mm)."""
    w, h = SMALL
    yy, xx = np.mgrid[:h, :w]
    board = (((xx + 2 * k) // 8 + yy // 8) % 2).astype(bool)
    rgb = np.where(board[..., None], [40 + 15 * k, 200, 90], [220, 30 + 12 * k, 160]).astype(np.uint8)
    return rgb, np.full((h, w), 1000 + 37 * k, np.uint16)


def stamped_events(frames) -> list[tuple]:
    """The log's messages in log order: (log time, topic, kind, stamp, k or transform)."""
    from test_ingest_fixtures import Robot, T_BASE_HEAD, T_HEAD_OPTICAL

    events = [(T0, 0, "/tf_static", "tf_static", T0, [("base_link", "head_camera", T_BASE_HEAD),
                                                      ("head_camera", "head_camera_optical", T_HEAD_OPTICAL)])]
    end = max(max(f[1], f[2]) for f in frames) + 300_000_000
    for i in range((end - T0) * 30 // 10**9 + 1):
        t = T0 + round(i * 1e9 / 30)
        events.append((t, 1, "/tf", "tf", t, [("odom", "base_link", Robot.odom_base((t - T0) / 1e9))]))
    for k, (log_t, t_img, t_dep) in enumerate(frames):
        events += [(log_t, 2, "/head_camera/image_raw", "image", t_img, k),
                   (log_t, 3, "/head_camera/camera_info", "info", t_img, k),
                   (log_t, 4, "/head_camera/depth/image_raw", "depth", t_dep, k)]
    events.sort(key=lambda e: (e[0], e[1]))
    return [(e[0], *e[2:]) for e in events]


def write_stamped_mcap(path, frames) -> None:
    from mcap_ros2.writer import Writer

    from test_ingest_fixtures import camera_info_msg, image_msg, msgdef, tf_msg

    intr = intrinsics_from_hfov(*SMALL, 60.0)
    with open(path, "wb") as f:
        w = Writer(f)
        schemas = {n: w.register_msgdef(n, msgdef(n)) for n in
                   ("sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "tf2_msgs/msg/TFMessage")}
        for log_t, topic, kind, t, x in stamped_events(frames):
            if kind in ("tf", "tf_static"):
                name, msg = "tf2_msgs/msg/TFMessage", {"transforms": [tf_msg(t, p, c, T) for p, c, T in x]}
            elif kind == "info":
                name, msg = "sensor_msgs/msg/CameraInfo", camera_info_msg(t, "head_camera_optical", intr)
            else:
                name = "sensor_msgs/msg/Image"
                rgb, mm = frame_pictures(x)
                msg = image_msg(t, "head_camera_optical", rgb, "rgb8") if kind == "image" \
                    else image_msg(t, "head_camera_optical", mm, "16UC1")
            w.write_message(topic, schemas[name], msg, log_time=log_t, publish_time=log_t)
        w.finish()


def check_stamped_views(env, frames) -> None:
    """Every frame is kept, in stamp order, with its own pose, picture and depth frame."""
    from test_ingest_fixtures import Robot, T_BASE_HEAD, T_HEAD_OPTICAL

    by_stamp = {t_img: k for k, (_, t_img, _) in enumerate(frames)}
    views = read_jsonl(env / "views.jsonl", View)
    assert [v.timestamp_ns for v in views] == sorted(by_stamp)
    assert [v.view_id for v in views] == [f"frame{i:05d}" for i in range(len(frames))]  # numbered in stamp order
    for v in views:
        k = by_stamp[v.timestamp_ns]
        rgb, mm = frame_pictures(k)
        T = Robot.odom_base((v.timestamp_ns - T0) / 1e9) @ T_BASE_HEAD @ T_HEAD_OPTICAL
        np.testing.assert_allclose(np.asarray(v.camera_to_world), T, atol=1e-9)
        img = read_rgb(env / v.image).astype(int)
        errs = [np.abs(img - frame_pictures(j)[0]).mean() for j in range(len(frames))]
        assert int(np.argmin(errs)) == k  # its own picture (a JPEG of it)
        assert v.depth is not None, f"frame {k} lost its depth"
        np.testing.assert_array_equal(read_depth_mm(env / v.depth), mm)  # its own depth frame, not a neighbour's
    report = json.loads((env / "ingest_report.json").read_text())
    assert report["kept"] == len(frames) and not any("depth" in n for n in report["notes"])


@pytest.mark.parametrize("kind", ["in order", "swapped", "jitter"])
def test_each_frame_gets_its_own_depth_whatever_the_order_of_stamps(tmp_path, kind):
    frames = stamped_frames(kind)
    stamps = [f[1] for f in frames]
    assert (stamps == sorted(stamps)) == (kind == "in order")
    for k, (_, t_img, t_dep) in enumerate(frames):  # its own depth frame is the nearest by far
        others = [abs(f[2] - t_img) for j, f in enumerate(frames) if j != k]
        assert abs(t_dep - t_img) <= 2_000_000 and min(others) > abs(t_dep - t_img) + 10_000_000
        if kind == "swapped":
            assert min(others) > 25_000_000
    if kind == "jitter":  # the nearest one, not the only one within 25 ms
        assert any(abs(f[2] - t_img) <= 25_000_000 for _, t_img, _ in frames for f in frames if f[1] != t_img)
    log = tmp_path / "s.mcap"
    write_stamped_mcap(log, frames)
    env = ingest_mcap(log, tmp_path / "b", "s", KEEP_ALL, quiet=True)
    check_stamped_views(env, frames)
