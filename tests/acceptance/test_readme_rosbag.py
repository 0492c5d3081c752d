"""The README's ``rosbag`` path, as a user types it: ``ltrrie bench ingest --keep`` writes a small HSR-style ROS 1 bag
and a ROS 2 bag folder (block ``logs``), ``ltrrie ingest rosbag`` ingests them, a wrong ``--image-topic`` is an
error (block ``ingest``); run with readme_blocks.run_block, each command's exit status as the README says. What they
wrote is read back: the bags with rosbags, the environments by the pydantic models of ``ltrrie.core.records``, the
images with PIL. About 15 s here."""
from __future__ import annotations

import json
from pathlib import Path

from PIL import Image

import readme_blocks as rb
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.records import Scene, View


def test_rosbag_path(tmp_path):
    blocks = rb.path_blocks("rosbag")
    assert list(blocks) == ["logs", "ingest"]
    rb.run_block(blocks["logs"], tmp_path)
    from rosbags.highlevel import AnyReader

    with AnyReader([tmp_path / "logs" / "hsr.bag"]) as r:
        topics = r.topics
    assert topics["/hsrb/head_rgbd_sensor/rgb/image_rect_color"].msgcount == 300
    assert "/hsrb/hand_camera/image_raw" in topics and "/tf_static" in topics
    assert (tmp_path / "logs2" / "hsr" / "metadata.yaml").exists()

    ran = rb.run_block(blocks["ingest"], tmp_path)
    assert "--image-topic /hsrb/hand_camera/camera_info is a sensor_msgs/msg/CameraInfo topic" in ran[-1].stderr
    assert "Traceback" not in ran[-1].stderr
    for env, n in (("hsr", None), ("hsr2", 30)):
        folder = tmp_path / "robot-bag" / "scenes" / env
        scene = read_json(folder / "scene.json", Scene)
        assert scene.source == "robot"
        views = read_jsonl(folder / "views.jsonl", View)
        report = json.loads((folder / "ingest_report.json").read_text())
        assert report["image_topic"] == "/hsrb/head_rgbd_sensor/rgb/image_rect_color"
        assert report["depth_topic"] == "/hsrb/head_rgbd_sensor/depth_registered/image_rect_raw"
        assert len(views) == (n or report["kept"]) and all(v.depth for v in views)
        if n is None:  # keyframes: fewer views than frames, each 0.3 m or 15 degrees from the last
            assert 1 < len(views) < report["frames_read"] == 300
        with Image.open(folder / views[0].image) as im:
            assert im.size == (views[0].width, views[0].height)
    assert not Path(tmp_path / "robot-bag" / "scenes" / "bad").exists()
