"""End to end on a small demo home through the real stages (demo-scenes -> scan -> viewpoints -> render), then
detect -> filter -> pair -> preview -> export-coco through the CLI."""
import json

import numpy as np
import pytest

from ltrrie.core import layout
from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from ltrrie.core.records import Detection, DroppedDetection, Pair, View

pytest.importorskip("ltrrie.stages.render.stage")


@pytest.fixture(scope="module")
def demo_build(tmp_path_factory):
    from ltrrie.run.config import BuildConfig, apply_overrides
    from ltrrie.run.runner import run_build

    build = tmp_path_factory.mktemp("demo-build")
    data = apply_overrides({"seed": 0, "demo": {"hm3d": 1, "mp3d": 0}},
                           ["demo.size=small", "viewpoints.per_floor=4", "camera.width=320", "camera.height=240"])
    rr = run_build(BuildConfig.model_validate(data), build, log=lambda *a, **k: None)
    assert not rr.failed, rr.failed
    return build, rr.results[0]["env_id"]


def test_demo_home_detect_filter_pair(demo_build, tmp_path, capsys):
    build, env_id = demo_build
    env = layout.env_dir(build, env_id)
    assert main(["detect", str(build)]) == 0
    dets = read_jsonl(env / layout.DETECTIONS, Detection)
    views = {v.view_id: v for v in read_jsonl(env / layout.VIEWS, View)}
    assert dets and {d.detector for d in dets} == {"semantic"}
    assert {d.visible_method for d in dets} == {"mesh"}  # the demo home's semantic mesh was loaded and used
    from ltrrie.core.views import read_instances

    for d in dets[:40]:
        ids = read_instances(env / views[d.view_id].instances, views[d.view_id].instances_encoding)
        rows, cols = np.nonzero(ids == d.instance_id)
        assert d.bbox == [cols.min(), rows.min(), cols.max() + 1, rows.max() + 1]
        assert 0 < d.visible_fraction <= 1
    # an unoccluded object seen whole is (nearly) fully visible; the renderer and the per-object casts agree
    whole = [d for d in dets if not d.truncated]
    assert whole and max(d.visible_fraction for d in whole) > 0.97

    assert main(["filter", str(build)]) == 0
    kept = read_jsonl(env / layout.CANDIDATES, Detection)
    dropped = read_jsonl(env / layout.DROPPED, DroppedDetection)
    assert len(kept) + len(dropped) == len(dets) and kept

    assert main(["pair", str(build), "--per-env", "5"]) == 0
    pairs = read_jsonl(build / layout.PAIRS, Pair)
    assert pairs and all(p.env_id == env_id and p.source == "hm3d" for p in pairs)
    for p in pairs:
        assert (build / p.target.image).exists() and p.target.view_id != p.receptacle.view_id

    assert main(["preview", str(build)]) == 0
    assert (build / "preview" / "index.html").exists()
    out = tmp_path / "coco.json"
    assert main(["export-coco", str(build), "--out", str(out)]) == 0
    coco = json.loads(out.read_text())
    assert len(coco["annotations"]) == len(kept)
    capsys.readouterr()
