"""Box filters: each reason on constructed boxes, resolution scaling, depth artifacts, and `ltrrie filter`."""
import json

import pytest

from ltrrie.core import layout
from ltrrie.cli import main
from ltrrie.stages.detect import detect_env
from ltrrie.synth import rooms as synthetic
from ltrrie.core.views import ViewData
from ltrrie.stages.filters import FilterOptions, apply_filters, filter_env
from ltrrie.core.io import read_jsonl
from ltrrie.core.records import Detection, DroppedDetection, View


def det(bbox, **kw):
    base = dict(view_id="v", class_="cup", role="target", bbox=bbox, score=1.0)
    base.update(kw)
    return Detection(**base)


def fake_view(tmp_path, w=640, h=480):
    v = View(view_id="v", env_id="e", viewpoint_id="p", yaw_offset_deg=0, width=w, height=h, image="x.jpg",
             intrinsics=dict(width=w, height=h, fx=w / 2, fy=w / 2, cx=w / 2, cy=h / 2),
             camera_to_world=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    return {"v": ViewData(v, tmp_path)}


def reasons(dets, views, opts=None):
    kept, dropped = apply_filters(dets, views, opts or FilterOptions())
    return [(d.reason, d.detail) for d in dropped], kept


def test_tiny_defaults_and_scaling(tmp_path):
    views = fake_view(tmp_path)
    dets = [det([100, 100, 119, 150]), det([100, 100, 150, 119]), det([100, 100, 120, 120]),
            det([100, 100, 109, 130])]
    dropped, kept = reasons(dets, views)
    assert [r for r, _ in dropped] == ["tiny", "tiny", "tiny"]
    assert dropped[0][1] == "width 19 < 20 px" and dropped[1][1] == "height 19 < 20 px"
    assert kept == [dets[2]]  # 20 x 20 = 400 >= 200
    # at 1280x960 every minimum doubles per axis (area x4)
    dropped, kept = reasons([det([100, 100, 139, 200]), det([100, 100, 140, 140])], fake_view(tmp_path, 1280, 960))
    assert dropped[0] == ("tiny", "width 39 < 40 px") and len(kept) == 1
    opts = FilterOptions.model_validate({"tiny": {"scale_with_resolution": False, "min_image_fraction": 0.01}})
    dropped, _ = reasons([det([100, 100, 140, 140])], fake_view(tmp_path, 1280, 960), opts)
    assert dropped[0][0] == "tiny" and "of the image" in dropped[0][1]


def test_tiny_area(tmp_path):
    opts = FilterOptions.model_validate({"tiny": {"min_width": 5, "min_height": 5}})
    dropped, kept = reasons([det([50, 50, 60, 69]), det([50, 50, 70, 60])], fake_view(tmp_path), opts)
    assert dropped == [("tiny", "area 190 < 200 px^2")] and len(kept) == 1


def test_clipped_margin_and_truncation(tmp_path):
    views = fake_view(tmp_path)
    dets = [det([0, 100, 50, 150]), det([100, 100, 640, 150]), det([1, 1, 639, 479]),
            det([100, 100, 150, 150], truncated=True), det([100, 100, 150, 150], truncated=False)]
    dropped, kept = reasons(dets, views)
    assert dropped[0] == ("clipped", "box within 1 px of the left border")
    assert dropped[1] == ("clipped", "box within 1 px of the right border")
    assert dropped[2] == ("clipped", "projection cut by the image border (truncated)")
    assert kept == [dets[2], dets[4]]
    opts = FilterOptions.model_validate({"clipped": {"margin_px": 5, "use_truncated": False}})
    dropped, kept = reasons(dets, views, opts)
    assert dropped[2] == ("clipped", "box within 5 px of the left/top/right/bottom border")
    assert dets[3] in kept


def test_occluded_thresholds_per_method(tmp_path):
    views = fake_view(tmp_path)
    dets = [det([100, 100, 150, 150], visible_fraction=0.4, visible_method="mesh"),
            det([100, 100, 150, 150], visible_fraction=0.4, visible_method="aabb"),
            det([100, 100, 150, 150], visible_fraction=0.3, visible_method="aabb"),
            det([100, 100, 150, 150])]
    dropped, kept = reasons(dets, views)
    assert dropped == [("occluded", "visible fraction 0.400 < 0.5 (mesh)"),
                       ("occluded", "visible fraction 0.300 < 0.35 (aabb)")]
    assert kept == [dets[1], dets[3]]


def test_score_filter_and_disabling(tmp_path):
    views = fake_view(tmp_path)
    dets = [det([0, 0, 5, 5], score=0.1)]
    assert reasons(dets, views)[0][0][0] == "tiny"
    opts = FilterOptions.model_validate({"score": {"min_score": 0.3}})
    assert reasons(dets, views, opts)[0] == [("score", "score 0.100 < 0.3")]
    off = FilterOptions.model_validate({k: {"enabled": False} for k in ("tiny", "clipped", "occluded", "artifact")})
    assert reasons(dets, views, off)[1] == dets


def test_artifact_no_hit_and_depth_jump(tmp_path):
    env = synthetic.write_env(tmp_path, "art", defects=[synthetic.DepthDefect(0, (140, 120, 200, 170), "nohit"),
                                                        synthetic.DepthDefect(1, (200, 130, 270, 170), "far")])
    detect_env(tmp_path, "art")
    r = filter_env(tmp_path, "art")
    dropped = read_jsonl(env.env_dir / layout.DROPPED, DroppedDetection)
    art = {(d.view_id[-4:], d.class_): d.detail for d in dropped if d.reason == "artifact"}
    assert any(v.startswith("no-hit pixels") and k[0] == "v000" for k, v in art.items())
    assert any(v.startswith("depth-jump pixels") and k == ("v001", "table") for k, v in art.items())
    # the same room without defects: no artifacts (closed room, clean depth, object edges are no pits)
    synthetic.write_env(tmp_path, "clean")
    detect_env(tmp_path, "clean")
    clean = filter_env(tmp_path, "clean")
    assert "artifact" not in clean["reasons"] and r["reasons"]["artifact"] >= 2


def test_every_detection_kept_or_dropped_with_reason(tmp_path):
    env = synthetic.write_env(tmp_path, "room")
    detect_env(tmp_path, "room")
    r = filter_env(tmp_path, "room")
    kept = read_jsonl(env.env_dir / layout.CANDIDATES, Detection)
    dropped = read_jsonl(env.env_dir / layout.DROPPED, DroppedDetection)
    assert len(kept) + len(dropped) == r["detections"] == len(read_jsonl(env.env_dir / layout.DETECTIONS))
    assert all(d.reason in {"tiny", "clipped", "occluded", "artifact", "score"} and d.detail for d in dropped)
    assert {"tiny", "clipped", "occluded"} <= set(r["reasons"])  # the cup, the bottle at the border, the book
    assert kept


def test_cli_filter(tmp_path, capsys):
    synthetic.write_env(tmp_path, "e1")
    detect_env(tmp_path, "e1")
    assert main(["filter", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "e1: kept" in out and "detections:" in out and "tiny" in out
    assert main(["filter", str(tmp_path), "--set", "tiny.enabled=false", "--json"]) == 0
    res = json.loads(capsys.readouterr().out.splitlines()[0])
    assert "tiny" not in res["reasons"]
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("filter:\n  tiny:\n    min_widht: 3\n")
    assert main(["filter", str(tmp_path), "--config", str(cfg)]) == 2
    assert "tiny.min_widht" in capsys.readouterr().err


@pytest.mark.parametrize("section", [{"tiny": {"min_width": -1}}, {"nope": {}}])
def test_filter_options_validated(section):
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        FilterOptions.model_validate(section)


def test_stage_order_errors_name_the_missing_step(tmp_path, capsys):
    synthetic.write_env(tmp_path, "e1")
    assert main(["filter", str(tmp_path)]) == 2
    assert "run `ltrrie detect` first" in capsys.readouterr().err
    assert main(["pair", str(tmp_path)]) == 2
    assert "run `ltrrie filter` first" in capsys.readouterr().err
