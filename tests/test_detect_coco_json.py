"""`coco-json`: detections computed elsewhere (a Detic-style COCO results file) mapped to views and vocabulary."""
import json

import pytest

from ltrrie.core import layout
from ltrrie.cli import main
from ltrrie.stages.detect import DetectOptions, detect_env
from ltrrie.synth import rooms as synthetic
from ltrrie.core.errors import LtrrieError
from ltrrie.core.io import read_jsonl
from ltrrie.core.records import Detection


def write_coco(tmp_path, file_names):
    images = [{"id": i + 1, "file_name": f, "width": 320, "height": 240} for i, f in enumerate(file_names)]
    cats = [{"id": 1, "name": "coffee_cup"}, {"id": 2, "name": "dining_table"}, {"id": 3, "name": "spaceship"}]
    results = [
        {"image_id": 1, "category_id": 1, "bbox": [10, 20, 30, 40], "score": 0.9},
        {"image_id": 1, "category_id": 2, "bbox": [300, 200, 50, 60], "score": 0.6},  # clipped to the image
        {"image_id": 2, "category_id": 3, "bbox": [0, 0, 10, 10], "score": 0.8},  # no vocabulary class
        {"image_id": 2, "category_id": 1, "bbox": [5, 5, 10, 10], "score": 0.05},
    ]
    (tmp_path / "images.json").write_text(json.dumps({"images": images, "categories": cats}))
    (tmp_path / "results.json").write_text(json.dumps(results))
    return tmp_path / "results.json", tmp_path / "images.json"


@pytest.mark.parametrize("names", [
    ["scenes/e0/images/e0_v000.jpg", "scenes/e0/images/e0_v001.jpg"],  # relative to the BUILD folder
    ["/data/detic/e0_v000.jpg", "e0_v001.png"],  # elsewhere: base name, then stem = view id
])
def test_coco_results_to_detections(tmp_path, names):
    synthetic.write_env(tmp_path, "e0")
    synthetic.write_env(tmp_path, "e1")  # its views match none of the results
    results, images = write_coco(tmp_path, names)
    opts = DetectOptions(detector="coco-json", options={"results": str(results), "images": str(images),
                                                        "min_score": 0.1})
    s = detect_env(tmp_path, "e0", opts)
    dets = read_jsonl(layout.env_dir(tmp_path, "e0") / layout.DETECTIONS, Detection)
    assert [(d.view_id, d.class_, d.role, d.bbox, d.score) for d in dets] == [
        ("e0_v000", "cup", "target", [10.0, 20.0, 40.0, 60.0], 0.9),
        ("e0_v000", "dining table", "receptacle", [300.0, 200.0, 320.0, 240.0], 0.6),
    ]
    assert "spaceship (1)" in s["note"]
    assert detect_env(tmp_path, "e1", opts)["detections"] == 0


def test_mapping_file_and_dataset_dict(tmp_path, capsys):
    synthetic.write_env(tmp_path, "e0")
    results, images = write_coco(tmp_path, ["a.jpg", "b.jpg"])
    whole = json.loads(images.read_text())
    whole["annotations"] = json.loads(results.read_text())
    (tmp_path / "all.json").write_text(json.dumps(whole))
    (tmp_path / "map.json").write_text(json.dumps({"a.jpg": "e0_v002", "b.jpg": "e0_v001"}))
    assert main(["detect", str(tmp_path), "--detector", "coco-json", "--options", f"results={tmp_path / 'all.json'}",
                 f"mapping={tmp_path / 'map.json'}"]) == 0
    assert "skipped: spaceship" in capsys.readouterr().out
    dets = read_jsonl(layout.env_dir(tmp_path, "e0") / layout.DETECTIONS, Detection)
    assert [d.view_id for d in dets] == ["e0_v001", "e0_v002", "e0_v002"]


def test_missing_inputs_are_named(tmp_path):
    synthetic.write_env(tmp_path, "e0")
    (tmp_path / "r.json").write_text("[]")
    with pytest.raises(LtrrieError, match="images"):
        detect_env(tmp_path, "e0", DetectOptions(detector="coco-json", options={"results": str(tmp_path / "r.json")}))
    with pytest.raises(LtrrieError, match="file not found"):
        detect_env(tmp_path, "e0", DetectOptions(detector="coco-json", options={"results": str(tmp_path / "x")}))
    with pytest.raises(LtrrieError, match="results"):
        DetectOptions(detector="coco-json", options={})


def write_frames_env(build, env_id, frames=3):
    """An environment whose views are named as a robot-log ingest names them: frame00000, frame00001, ... (the same
    view ids, image names and base names in every environment of the build)."""
    from ltrrie.core.io import write_jsonl
    from ltrrie.core.records import View

    synthetic.write_env(build, env_id)
    env = layout.env_dir(build, env_id)
    views = read_jsonl(env / layout.VIEWS, View)[:frames]
    for k, v in enumerate(views):
        new = f"frame{k:05d}"
        for field in ("image", "depth", "instances"):
            rel = getattr(v, field)
            if rel:
                renamed = rel.replace(v.view_id, new)
                (env / rel).rename(env / renamed)
                setattr(v, field, renamed)
        v.view_id = new
    write_jsonl(env / layout.VIEWS, views)
    return views


def write_boxes(path, named):
    """A COCO dataset file: ``named`` is [(file name, x)], one cup box at x per image."""
    images = [{"id": i + 1, "file_name": f, "width": 320, "height": 240} for i, (f, _) in enumerate(named)]
    results = [{"image_id": i + 1, "category_id": 1, "bbox": [x, 20, 30, 40], "score": 0.9}
               for i, (_, x) in enumerate(named)]
    path.write_text(json.dumps({"images": images, "annotations": results,
                                "categories": [{"id": 1, "name": "coffee_cup"}]}))
    return path


def boxes_of(build, env_id):
    path = layout.env_dir(build, env_id) / layout.DETECTIONS
    return sorted((d.view_id, d.bbox[0]) for d in read_jsonl(path, Detection)) if path.exists() else None


def test_same_view_ids_in_two_environments(tmp_path, capsys):
    """Robot logs name their frames alike in every environment: an image named by its path under BUILD (or an
    absolute path inside it) gives its boxes to its own environment's view only, whatever its base name, and `--env`
    still limits; a bare base name is looked up in each environment's own views."""
    build = tmp_path / "robot"
    write_frames_env(build, "bag")
    write_frames_env(build, "mc", frames=2)  # frame00002 only in bag
    both = write_boxes(tmp_path / "both.json", [
        ("scenes/bag/images/frame00000.jpg", 10), ("scenes/mc/images/frame00000.jpg", 100),
        (str(build.resolve() / "scenes/mc/images/frame00001.jpg"), 110),  # absolute, inside BUILD
        ("./scenes/bag/images/frame00001.png", 20),  # its own environment's view by the stem
        ("scenes/mc/images/frame00002.jpg", 120),  # mc has no frame00002: not bag's
    ])
    assert main(["detect", str(build), "--detector", "coco-json", "--options", f"results={both}"]) == 0
    assert boxes_of(build, "bag") == [("frame00000", 10.0), ("frame00001", 20.0)]
    assert boxes_of(build, "mc") == [("frame00000", 100.0), ("frame00001", 110.0)]

    mc_only = write_boxes(tmp_path / "mc_only.json", [("scenes/mc/images/frame00000.jpg", 100),
                                                      ("scenes/mc/images/frame00001.jpg", 110)])
    assert main(["detect", str(build), "--env", "bag", "--detector", "coco-json",
                 "--options", f"results={mc_only}"]) == 0
    assert boxes_of(build, "bag") == []
    assert boxes_of(build, "mc") == [("frame00000", 100.0), ("frame00001", 110.0)]  # not run again
    assert "no result image" in capsys.readouterr().out

    # names without an environment are looked up in each environment's own views (the same in any schedule)
    unique = write_boxes(tmp_path / "unique.json", [("/data/detic/frame00002.jpg", 30)])
    detect_env(build, "bag", DetectOptions(detector="coco-json", options={"results": str(unique)}))
    assert boxes_of(build, "bag") == [("frame00002", 30.0)]
    assert detect_env(build, "mc", DetectOptions(detector="coco-json", options={"results": str(unique)}))[
        "detections"] == 0
    bare = write_boxes(tmp_path / "bare.json", [("frame00000.jpg", 10)])
    for env_id in ("bag", "mc"):
        detect_env(build, env_id, DetectOptions(detector="coco-json", options={"results": str(bare)}))
        assert boxes_of(build, env_id) == [("frame00000", 10.0)]
