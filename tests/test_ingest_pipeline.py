"""An ingested robot environment goes through detect (coco-json, as a real room has no labels) -> filter -> pair
like a rendered one."""
from __future__ import annotations

import json

from ltrrie import vocab
from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from ltrrie.core.layout import env_dir
from ltrrie.core.records import Pair, View

from test_ingest_fixtures import home, write_robot_log  # noqa: F401  (home is a fixture)


def test_detect_filter_pair_on_an_ingested_log(tmp_path, home):
    log = tmp_path / "robot.mcap"
    write_robot_log(log, home, n_images=6, depth=True)
    build = tmp_path / "b"
    assert main(["ingest", "mcap", str(log), "--out", str(build), "--env", "lab", "--quiet",
                 "--min-translation", "0", "--min-rotation", "0"]) == 0
    views = read_jsonl(env_dir(build, "lab") / "views.jsonl", View)
    target, receptacle = vocab.targets()[0], vocab.receptacles()[0]
    images = [{"id": i, "file_name": f"scenes/lab/{v.image}"} for i, v in enumerate(views)]
    cats = [{"id": 1, "name": target}, {"id": 2, "name": receptacle}]
    results = []
    for i, _ in enumerate(views):  # one box of each role per image, well inside the 320x240 frame
        results.append({"image_id": i, "category_id": 1, "bbox": [40 + 5 * i, 60, 60, 50], "score": 0.9})
        results.append({"image_id": i, "category_id": 2, "bbox": [170, 80 + 3 * i, 90, 80], "score": 0.8})
    (tmp_path / "coco.json").write_text(json.dumps({"images": images, "categories": cats, "annotations": results}))
    assert main(["detect", str(build), "--detector", "coco-json",
                 "--options", f"results={tmp_path / 'coco.json'}"]) == 0
    assert main(["filter", str(build)]) == 0
    assert main(["pair", str(build)]) == 0
    pairs = read_jsonl(env_dir(build, "lab") / "pairs.jsonl", Pair)
    assert pairs and all(p.source == "robot" and p.env_id == "lab" for p in pairs)
    assert {p.target.class_ for p in pairs} == {target} and {p.receptacle.class_ for p in pairs} == {receptacle}
