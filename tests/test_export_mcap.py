"""ltrrie export-mcap: read the file back with the mcap reader (poses, images, calibration) and round-trip it
through ltrrie ingest mcap."""
from __future__ import annotations

import base64
import json

import numpy as np
from scipy.spatial.transform import Rotation

from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from ltrrie.core.layout import env_dir
from ltrrie.core.records import View
from ltrrie.core.views import read_depth_mm

from test_ingest_fixtures import home, write_rendered_env  # noqa: F401  (home is a fixture)


def _read(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        msgs = []
        for schema, channel, message in r.iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            msgs.append((channel.topic, schema.name, message.log_time, json.loads(message.data)))
        metadata = {m.name: m.metadata for m in r.iter_metadata()}
    return msgs, schemas, metadata


def test_mcap_has_foxglove_image_calibration_and_tf(tmp_path, home):
    build = tmp_path / "b"
    poses = write_rendered_env(build, "home", home, n=4)
    out = tmp_path / "home.mcap"
    assert main(["export-mcap", str(build), "home", "--out", str(out)]) == 0
    msgs, schemas, metadata = _read(out)
    for s in schemas.values():
        assert json.loads(s.data)["title"] == s.name  # valid JSON Schema text titled like the Foxglove type
    by_topic = {}
    for topic, schema, t, m in msgs:
        by_topic.setdefault(topic, []).append((schema, t, m))
    assert {t: {s for s, _, _ in v} for t, v in by_topic.items()} == {
        "/camera/image": {"foxglove.CompressedImage"}, "/camera/calibration": {"foxglove.CameraCalibration"},
        "/camera/depth": {"foxglove.RawImage"}, "/tf": {"foxglove.FrameTransform"}}
    views = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    env = env_dir(build, "home")
    for k, v in enumerate(views):
        _, t_img, img = by_topic["/camera/image"][k]
        _, t_tf, tf = by_topic["/tf"][k]
        _, _, cal = by_topic["/camera/calibration"][k]
        _, _, dep = by_topic["/camera/depth"][k]
        assert t_img == t_tf == (k + 1) * 1_000_000_000
        assert img["format"] == "jpeg" and base64.b64decode(img["data"]) == (env / v.image).read_bytes()
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([tf["rotation"][a] for a in "xyzw"]).as_matrix()
        T[:3, 3] = [tf["translation"][a] for a in "xyz"]
        np.testing.assert_allclose(T, poses[k], atol=1e-9)
        assert tf["child_frame_id"] == img["frame_id"] == cal["frame_id"] == "camera_optical_frame"
        assert (cal["width"], cal["height"]) == (320, 240)
        i = v.intrinsics
        assert cal["K"] == [i.fx, 0.0, i.cx - 0.5, 0.0, i.fy, i.cy - 0.5, 0.0, 0.0, 1.0]  # ROS pixel-centre convention
        assert len(cal["P"]) == 12 and cal["D"] == [0.0] * 5
        assert dep["encoding"] == "16UC1" and dep["step"] == 640
    assert metadata["ltrrie"]["env_id"] == "home"
    assert json.loads(metadata["ltrrie"]["view_ids"]) == [v.view_id for v in views]


def test_exported_mcap_ingests_to_the_same_views(tmp_path, home):
    build = tmp_path / "b"
    poses = write_rendered_env(build, "home", home, n=5)
    out = tmp_path / "home.mcap"
    assert main(["export-mcap", str(build), "home", "--out", str(out)]) == 0
    assert main(["ingest", "mcap", str(out), "--out", str(build), "--env", "again", "--quiet",
                 "--min-translation", "0", "--min-rotation", "0", "--blur-threshold", "0"]) == 0
    a = read_jsonl(env_dir(build, "home") / "views.jsonl", View)
    b = read_jsonl(env_dir(build, "again") / "views.jsonl", View)
    assert len(b) == len(a) == 5
    for va, vb, T in zip(a, b, poses):
        np.testing.assert_allclose(np.asarray(vb.camera_to_world), T, atol=1e-9)
        assert vb.intrinsics == va.intrinsics
        assert (env_dir(build, "again") / vb.image).read_bytes() == (env_dir(build, "home") / va.image).read_bytes()
        da = read_depth_mm(env_dir(build, "home") / va.depth)
        db = read_depth_mm(env_dir(build, "again") / vb.depth)
        np.testing.assert_array_equal(da, db)
    rep = json.loads((env_dir(build, "again") / "ingest_report.json").read_text())
    assert rep["world_frame"] == "world" and rep["depth_topic"] == "/camera/depth"


def test_export_of_an_unknown_environment_is_a_clear_error(tmp_path, capsys):
    assert main(["export-mcap", str(tmp_path), "nope", "--out", str(tmp_path / "x.mcap")]) == 2
    assert "views.jsonl" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists()
