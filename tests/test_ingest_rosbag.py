"""ltrrie ingest rosbag on ROS 1 bags and ROS 2 bag folders written with rosbags' own writers
(ltrrie.synth.hsr_log: HSR's topics and tf tree) of a robot driving through a rendered demo home."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from ltrrie.cli import main
from ltrrie.core.frames import intrinsics_from_hfov
from ltrrie.core.io import read_jsonl
from ltrrie.core.layout import env_dir
from ltrrie.core.records import View
from ltrrie.core.views import read_depth_mm
from ltrrie.synth import hsr_log
from ltrrie.synth.hsr_log import Motion, rt, write_hsr_log

from test_ingest_fixtures import home  # noqa: F401  (home is a fixture)
from test_ingest_mcap import assert_same_picture

W, H = 160, 120
EVERY = ["--min-translation", "0", "--min-rotation", "0"]


def _log(tmp_path, home, name="hsr.bag", **kw):
    motion = Motion(rt(math.radians(10.0), 0.0, home.at(0.15, 0.1, 0.0)))
    intr = intrinsics_from_hfov(W, H, 60.0)
    kw.setdefault("n_frames", 8)
    files, truth = write_hsr_log(tmp_path / name, home.render, motion, intrinsics=intr, **kw)
    return files, truth, intr


def _ingest(tmp_path, inputs, env="e", *extra):
    return main(["ingest", "rosbag", *map(str, inputs), "--out", str(tmp_path / "b"), "--env", env, "--quiet",
                 *extra])


def _views(tmp_path, env="e"):
    return read_jsonl(env_dir(tmp_path / "b", env) / "views.jsonl", View)


def _report(tmp_path, env="e"):
    return json.loads((env_dir(tmp_path / "b", env) / "ingest_report.json").read_text())


def _check_views(tmp_path, truth, intr, env="e", depth=True):
    views = _views(tmp_path, env)
    assert views
    for v in views:
        T, rgb, dep = truth[v.timestamp_ns]
        np.testing.assert_allclose(np.asarray(v.camera_to_world), T, atol=1e-9)  # the tf chain at the image stamp
        assert v.intrinsics.model_dump() == pytest.approx(intr)
        assert_same_picture(env_dir(tmp_path / "b", env) / v.image, rgb)
        if depth:
            np.testing.assert_array_equal(read_depth_mm(env_dir(tmp_path / "b", env) / v.depth),
                                          np.round(dep * 1000).astype(np.uint16))  # the logged millimetres
        else:
            assert v.depth is None
    return views


def test_ros1_bag_with_hsr_topics(tmp_path, home):
    """lz4 chunks; the hand camera is in the log and never chosen; blurred frames dropped, the rest exact."""
    files, truth, intr = _log(tmp_path, home, compression="lz4", blurred=(2, 5))
    assert _ingest(tmp_path, files, "e", *EVERY) == 0
    views = _check_views(tmp_path, truth, intr)
    stamps = sorted(truth)
    assert [v.timestamp_ns for v in views] == [s for i, s in enumerate(stamps) if i not in (2, 5)]
    rep = _report(tmp_path)
    assert rep["image_topic"] == hsr_log.HEAD_RGB and rep["camera_info_topic"] == hsr_log.HEAD_INFO
    assert rep["depth_topic"] == hsr_log.HEAD_DEPTH
    assert rep["world_frame"] == "map" and rep["camera_frame"] == "head_rgbd_sensor_rgb_frame"
    assert [d["reason"].split(" (")[0] for d in rep["dropped"]] == ["blurred", "blurred"] and rep["notes"] == []


def test_split_bz2_files_of_one_recording_with_compressed_images(tmp_path, home):
    """rosbag record --split: /tf_static (latched) only in the first file; JPEGs are kept as they are."""
    files, truth, intr = _log(tmp_path, home, compression="bz2", split=2, compressed=True)
    assert len(files) == 2
    assert _ingest(tmp_path, files, "e", *EVERY) == 0
    views = _check_views(tmp_path, truth, intr)
    assert len(views) == len(truth)
    assert all((env_dir(tmp_path / "b", "e") / v.image).read_bytes()[:2] == b"\xff\xd8" for v in views)
    assert _report(tmp_path)["image_topic"] == hsr_log.HEAD_RGB + "/compressed"
    # the second file alone has no /tf_static: the camera is not in its tf tree
    assert _ingest(tmp_path, files[1:], "f", *EVERY) == 2


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_folder_or_its_metadata_yaml(tmp_path, home, storage):
    files, truth, intr = _log(tmp_path, home, name="run", storage=storage, n_frames=5)
    (folder,) = files
    assert _ingest(tmp_path, [folder], "e", *EVERY) == 0
    _check_views(tmp_path, truth, intr)
    assert _ingest(tmp_path, [folder / "metadata.yaml"], "m", *EVERY, "--no-depth") == 0
    _check_views(tmp_path, truth, intr, env="m", depth=False)


@pytest.mark.parametrize("kind", ["swapped", "jitter"])
@pytest.mark.parametrize("storage", ["ros1", "sqlite3"])
def test_each_frame_gets_its_own_depth_whatever_the_order_of_stamps(tmp_path, storage, kind):
    """Image header stamps out of log order (test_ingest_mcap's logs, written with rosbags' writers)."""
    from test_ingest_mcap import T0, SMALL, check_stamped_views, frame_pictures, stamped_events, stamped_frames

    frames = stamped_frames(kind)
    intr = intrinsics_from_hfov(*SMALL, 60.0)
    out = tmp_path / ("s.bag" if storage == "ros1" else "s")
    bag = hsr_log._Bag(out, storage, None, 1, 10**9, None)
    m = hsr_log._Msgs(bag.ts, bag.ros1)
    for log_t, topic, what, t, x in stamped_events(frames):
        assert t >= T0
        if what in ("tf", "tf_static"):
            msg = m.tf(t, x)
        elif what == "info":
            msg = m.camera_info(t, "head_camera_optical", intr)
        else:
            rgb, mm = frame_pictures(x)
            msg = m.image(t, "head_camera_optical", rgb, "rgb8") if what == "image" \
                else m.image(t, "head_camera_optical", mm, "16UC1")
        bag.write(log_t, topic, msg)
    bag.close()
    assert _ingest(tmp_path, [out], "s", *EVERY) == 0
    check_stamped_views(env_dir(tmp_path / "b", "s"), frames)


def test_motion_thresholds_decode_only_the_frames_they_keep(tmp_path, home, monkeypatch):
    from ltrrie.sources.robot import log_ingest

    files, truth, _ = _log(tmp_path, home, n_frames=12)
    decoded = []
    real = log_ingest.decode_colour
    monkeypatch.setattr(log_ingest, "decode_colour", lambda msg, meta: decoded.append(1) or real(msg, meta))
    assert _ingest(tmp_path, files, "e", "--min-translation", "0.12", "--min-rotation", "90") == 0
    views = _views(tmp_path)
    # the camera moves about 0.034 m per frame: every 4th frame is kept, and only those images are decoded
    assert 2 <= len(views) <= 4 and len(decoded) == len(views)
    assert _report(tmp_path)["frames_read"] == 12


def test_stops_keep_the_sharpest_frame_per_heading(tmp_path, home):
    files, truth, _ = _log(tmp_path, home, n_frames=10, depth=False)
    stamps = sorted(truth)
    p = truth[stamps[5]][0][:3, 3]
    heading = math.degrees(math.atan2(truth[stamps[5]][0][1, 2], truth[stamps[5]][0][0, 2]))
    stops = tmp_path / "stops.json"
    stops.write_text(json.dumps([{"id": "s", "x": float(p[0]), "y": float(p[1]), "yaw_deg": [heading]}]))
    assert _ingest(tmp_path, files, "e", "--stops", str(stops), "--stop-radius", "0.1") == 0
    views = _views(tmp_path)
    assert len(views) == 1 and views[0].viewpoint_id == "s"


def test_given_the_hand_camera_its_own_info_is_used_and_head_depth_is_not(tmp_path, home):
    files, _, _ = _log(tmp_path, home, n_frames=3)
    assert _ingest(tmp_path, files, "e", *EVERY, "--image-topic", hsr_log.HAND_RGB, "--blur-threshold", "0") == 0
    views = _views(tmp_path)
    assert len(views) == 3 and (views[0].width, views[0].height) == (160, 120) and views[0].depth is None
    rep = _report(tmp_path)
    assert rep["camera_info_topic"] == hsr_log.HAND_INFO and rep["camera_frame"] == "hand_camera_frame"
    assert rep["depth_topic"] is None and "not the colour camera's 'hand_camera_frame'" in rep["notes"][0]


def test_build_config_kind_rosbag_with_split_files(tmp_path, home):
    files, truth, _ = _log(tmp_path, home, n_frames=4, split=2, depth=False)
    cfg = {"seed": 0, "robot": [{"kind": "rosbag", "path": [str(f) for f in files], "env": "hsr",
                                 "options": {"min_translation": 0.0, "min_rotation": 0.0}}],
           "detect": {"detector": "coco-json", "options": {"results": str(tmp_path / "boxes.json")}},
           "executor": {"kind": "local", "workers": 1}}
    images = [{"id": i + 1, "file_name": f"frame{i:05d}.jpg", "width": W, "height": H} for i in range(4)]
    anns = [{"id": i + 1, "image_id": i + 1, "category_id": 1, "bbox": [40.0, 30.0, 50.0, 40.0], "score": 0.9}
            for i in range(4)]
    (tmp_path / "boxes.json").write_text(json.dumps({"images": images, "annotations": anns,
                                                    "categories": [{"id": 1, "name": "cup"}]}))
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["build", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert len(_views(tmp_path, "hsr")) == 4
    cfg["robot"][0]["kind"] = "mcap"
    (tmp_path / "c.yaml").write_text(yaml.safe_dump(cfg))
    assert main(["build", str(tmp_path / "c.yaml"), "--out", str(tmp_path / "b2"), "--quiet"]) == 2


# -- bad input -------------------------------------------------------------------------------------------------
def _cut(bag, into, fraction=0.0, size=0):
    """The bag as a recording cut off while writing it: no index (index_pos 0), the file ending mid-chunk (at
    ``fraction`` of the chunks, or after ``size`` bytes)."""
    data = bytearray(bag.read_bytes())
    i = data.find(b"index_pos=") + len(b"index_pos=")
    index_pos = int.from_bytes(data[i:i + 8], "little")
    data[i:i + 8] = bytes(8)
    into.write_bytes(bytes(data[: size or int(index_pos * fraction)]))
    return into


@pytest.mark.parametrize("compression", ["lz4", None])
def test_bag_cut_off_while_recording_gives_the_frames_before_the_cut(tmp_path, home, capsys, compression):
    files, truth, intr = _log(tmp_path, home, n_frames=10, compression=compression, chunk_threshold=60_000)
    cut = _cut(files[0], tmp_path / "cut.bag", 0.6)
    rc = main(["ingest", "rosbag", str(cut), "--out", str(tmp_path / "b"), "--env", "e", *EVERY])
    assert rc == 0
    views = _check_views(tmp_path, truth, intr)
    assert 3 <= len(views) < len(truth)
    note = _report(tmp_path)["notes"][0]
    assert "not indexed" in note and "rosbag reindex cut.bag" in note and str(cut) in note
    assert "note: " in capsys.readouterr().out


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_with_a_damaged_metadata_yaml_is_read_through_its_storage_files(tmp_path, home, storage):
    """A metadata.yaml rosbags cannot read (cut off, bytes lost) beside intact storage: the storage files are read
    directly, as for a folder without one, and the report says so."""
    files, truth, intr = _log(tmp_path, home, name="run", storage=storage, n_frames=5)
    (folder,) = files
    meta = folder / "metadata.yaml"
    meta.write_bytes(meta.read_bytes()[:200] + b"\x00\x89 cut")
    assert _ingest(tmp_path, [folder], "e", *EVERY) == 0
    assert len(_check_views(tmp_path, truth, intr)) == len(truth)
    note = _report(tmp_path)["notes"][0]
    assert f"{meta}: not readable" in note and "read directly" in note and "ros2 bag reindex" in note


@pytest.mark.parametrize("split", [False, True])
def test_ros2_mcap_bag_cut_off_while_recording_gives_the_frames_before_the_cut(tmp_path, home, capsys, split):
    """A ROS 2 recording cut off (a crash, the power lost): no metadata.yaml, the last MCAP storage file without
    summary or footer, which rosbags refuses. Its storage files are read as MCAP logs: the complete one through its
    index, the cut one up to the cut; split files in their numbered order, run_2 before run_10."""
    files, truth, intr = _log(tmp_path, home, name="run", storage="mcap", n_frames=10)
    (folder,) = files
    (folder / "metadata.yaml").unlink()
    (storage,) = folder.glob("*.mcap")
    data = storage.read_bytes()
    if split:  # the same recording as a complete first file and a cut second one (ROS 2 numbers them)
        from mcap.reader import make_reader
        from mcap.writer import Writer

        first, second = folder / "run_2.mcap", folder / "run_10.mcap"
        stamps = sorted(truth)
        with open(storage, "rb") as f:
            msgs = list(make_reader(f).iter_messages())
        for out, keep in ((first, lambda t: t < stamps[4]), (second, lambda t: t >= stamps[4])):
            with open(out, "wb") as f:
                w = Writer(f, chunk_size=200_000)  # several chunks: the cut leaves some whole
                w.start("ros2", "ltrrie-test")
                ids: dict = {}
                for schema, channel, message in msgs:
                    if channel.id not in ids:
                        sid = w.register_schema(schema.name, schema.encoding, schema.data)
                        ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, sid)
                    if keep(message.log_time) or channel.topic == "/tf_static":
                        w.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
                w.finish()
        storage.unlink()
        data = second.read_bytes()
        second.write_bytes(data[: int(len(data) * 0.5)])
    else:  # rosbags closes a chunk at 1 MiB: the first one is whole, the second cut
        storage.write_bytes(data[: int(len(data) * 0.9)])
    assert _ingest(tmp_path, [folder], "e", *EVERY) == 0
    views = _check_views(tmp_path, truth, intr)
    stamps = sorted(truth)
    assert 3 <= len(views) < len(truth) and [v.timestamp_ns for v in views] == stamps[:len(views)]
    if split:
        assert len(views) > 4  # the first file's frames and some of the cut one's
    notes = " | ".join(_report(tmp_path)["notes"])
    assert "no metadata.yaml and rosbags cannot read this ROS 2 bag" in notes and str(folder) in notes
    assert "truncated MCAP" in notes and "up to the cut" in notes and "mcap recover" in notes


def test_unreadable_bags_are_one_error_naming_the_file_and_the_fix(tmp_path, home, capsys):
    files, _, _ = _log(tmp_path, home, n_frames=3)
    early = _cut(files[0], tmp_path / "early.bag", size=4200)  # cut in the first chunk's header: nothing to read
    assert _ingest(tmp_path, [early]) == 2
    err = capsys.readouterr().err
    assert str(early) in err and "rosbag reindex early.bag" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    lz4, _, _ = _log(tmp_path, home, name="lz4.bag", n_frames=3, compression="lz4")
    from rosbags.rosbag1 import Reader

    with Reader(lz4[0]) as r:
        pos = r.chunk_infos[0].pos  # the first chunk, which holds every frame: its data no longer decompresses
    data = bytearray(lz4[0].read_bytes())
    data[pos + 2000:pos + 22000] = bytes(20000)
    lz4[0].write_bytes(bytes(data))
    assert _ingest(tmp_path, lz4) == 2
    err = capsys.readouterr().err
    assert "has no messages that can be read" in err and "damaged, read as far as it goes" in err
    ros2, _, _ = _log(tmp_path, home, name="r2", storage="sqlite3", n_frames=3)
    db = next(ros2[0].glob("*.db3"))
    db.write_bytes(db.read_bytes()[:3000])  # a copy cut off: SQLite finds the database malformed
    assert _ingest(tmp_path, ros2) == 2
    err = capsys.readouterr().err
    assert "malformed" in err and f"sqlite3 {db.name} .recover" in err and "reindex" not in err
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    assert _ingest(tmp_path, [junk]) == 2
    assert "not a ROS bag" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _ingest(tmp_path, [empty]) == 2
    assert "no metadata.yaml" in capsys.readouterr().err
    assert not (tmp_path / "b" / "scenes" / "e").exists()


def test_missing_or_mistyped_topics_are_named_with_the_candidates(tmp_path, home, capsys):
    files, _, _ = _log(tmp_path, home, n_frames=2)
    assert _ingest(tmp_path, files, "e", "--image-topic", "/hsrb/head_rgbd_sensor/rgb/image_raw") == 2
    err = capsys.readouterr().err
    assert "no such topic" in err and hsr_log.HEAD_RGB in err and hsr_log.HAND_RGB in err
    assert _ingest(tmp_path, files, "e", "--image-topic", hsr_log.HEAD_INFO) == 2
    err = capsys.readouterr().err
    assert "is a sensor_msgs/msg/CameraInfo topic, not a image topic" in err and hsr_log.HEAD_RGB in err
    assert _ingest(tmp_path, files, "e", "--depth-topic", "/tf") == 2
    assert "/tf is a tf2_msgs/msg/TFMessage topic" in capsys.readouterr().err
    nocam = _log(tmp_path, home, name="nodepth.bag", n_frames=2, hand_camera=False, depth=False)[0]
    assert _ingest(tmp_path, nocam, "e", "--camera-info-topic", hsr_log.HAND_INFO) == 2
    assert hsr_log.HEAD_INFO in capsys.readouterr().err


def test_tf_buffer_prunes_and_says_when_it_covers_a_time():
    from ltrrie.sources.robot.tf import TfBuffer

    b = TfBuffer()
    b.add("map", "odom", 0, [0, 0, 0], [0, 0, 0, 1], static=True)
    for k in range(100):
        b.add("odom", "base", k * 10, [k, 0, 0], [0, 0, 0, 1])
    assert b.covers("base", 990) and not b.covers("base", 991) and b.covers("map", 10 ** 9)
    assert not b.covers("nowhere", 0)
    b.prune(500)
    assert b.samples() == 1 + 50  # the static edge, and the odom samples from t=500 on
    np.testing.assert_allclose(b.lookup("map", "base", 505)[:3, 3], [50.5, 0, 0])


def test_bench_ingest_prints_both_rates_and_peak_memory():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "ltrrie", "bench", "ingest", "--frames", "60", "--width", "80",
                          "--height", "60", "--distinct", "4", "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    assert r["ingest_frames_read"] == 60 and r["rosbags_messages"] > 60 * 5 and r["ingest_kept"] >= 1
    assert r["ingest_frames_per_s"] > 0 and r["rosbags_frames_per_s"] > 0 and 0 < r["ingest_peak_rss_mb"] < 1024
    assert r["ingest_vs_rosbags"] == pytest.approx(r["ingest_frames_per_s"] / r["rosbags_frames_per_s"], rel=0.01)
