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
