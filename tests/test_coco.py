"""`ltrrie export-coco`: COCO of the kept detections that pycocotools loads, boxes as xywh, vocabulary categories."""
import json

import pytest

from ltrrie.core import layout
from ltrrie import vocab
from ltrrie.cli import main
from ltrrie.stages.detect import detect_env
from ltrrie.synth import rooms as synthetic
from ltrrie.stages.filters import filter_env
from ltrrie.core.io import read_jsonl
from ltrrie.core.records import Detection

pycocotools = pytest.importorskip("pycocotools.coco")


def test_export_coco_loads_in_pycocotools(tmp_path, capsys):
    for env in ("e0", "e1"):
        synthetic.write_env(tmp_path, env)
        detect_env(tmp_path, env)
        filter_env(tmp_path, env)
    out = tmp_path / "coco.json"
    assert main(["export-coco", str(tmp_path), "--out", str(out)]) == 0
    assert "6 images" in capsys.readouterr().out
    coco = pycocotools.COCO(str(out))
    assert len(coco.getCatIds()) == len(vocab.targets()) + len(vocab.receptacles()) == 169
    kept = [d for env in ("e0", "e1") for d in read_jsonl(layout.env_dir(tmp_path, env) / layout.CANDIDATES, Detection)]
    assert len(coco.getAnnIds()) == len(kept) > 0
    data = json.loads(out.read_text())
    names = {c["id"]: (c["name"], c["supercategory"]) for c in data["categories"]}
    images = {im["id"]: im for im in data["images"]}
    for ann, d in zip(data["annotations"], kept):
        im = images[ann["image_id"]]
        assert im["view_id"] == d.view_id and (tmp_path / im["file_name"]).exists()
        assert (im["width"], im["height"]) == (320, 240)
        x0, y0, x1, y1 = d.bbox
        assert ann["bbox"] == [x0, y0, x1 - x0, y1 - y0] and ann["area"] == (x1 - x0) * (y1 - y0)
        assert ann["iscrowd"] == 0 and names[ann["category_id"]] == (d.class_, d.role)
    # pycocotools' own indexing agrees
    img0 = data["annotations"][0]["image_id"]
    assert coco.imgToAnns[img0] and coco.loadImgs([img0])[0]["file_name"].startswith("scenes/")


def test_export_coco_rejects_unknown_class(tmp_path):
    synthetic.write_env(tmp_path, "e0")
    env = layout.env_dir(tmp_path, "e0")
    (env / layout.CANDIDATES).write_text(Detection(view_id="e0_v000", class_="spaceship", role="target",
                                                   bbox=[0, 0, 10, 10], score=1).to_json() + "\n")
    assert main(["export-coco", str(tmp_path), "--out", str(tmp_path / "c.json")]) == 2
