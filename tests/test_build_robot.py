"""`ltrrie build` with robot sources: a ROS 2 MCAP log (written with mcap_ros2.writer) ingested in place of scan,
viewpoints and render, then detect (coco-json: boxes computed elsewhere), filter and pair, with markers and reruns
like a scanned scene's."""
from __future__ import annotations

import json
import re

import yaml

from ltrrie.cli import main
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.layout import env_dir

from test_ingest_fixtures import home, write_robot_log  # noqa: F401  (home is a fixture)


def _results(n: int) -> dict:
    """A COCO dataset file of boxes for the first n kept frames (frame00000.jpg ...): a cup in the even ones, a
    table in the odd ones, inside the 320x240 image and large enough to pass the filters."""
    images = [{"id": i + 1, "file_name": f"frame{i:05d}.jpg", "width": 320, "height": 240} for i in range(n)]
    anns = [{"id": i + 1, "image_id": i + 1, "category_id": 1 + i % 2, "bbox": [100.0, 60.0, 80.0, 70.0],
             "score": 0.9} for i in range(n)]
    return {"images": images, "annotations": anns, "categories": [{"id": 1, "name": "cup"}, {"id": 2, "name": "table"}]}


def _config(tmp_path, log, extra_robot=()) -> str:
    res = tmp_path / "dets.json"
    res.write_text(json.dumps(_results(12)))
    cfg = {"seed": 0,
           "robot": [{"kind": "mcap", "path": str(log), "env": "lab-run1",
                      "options": {"min_translation": 0.0, "min_rotation": 0.0}}, *extra_robot],
           "detect": {"detector": "coco-json", "options": {"results": str(res)}},
           "executor": {"kind": "local", "workers": 1}}
    p = tmp_path / "robot.yaml"
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


def test_robot_log_through_the_build_runner(tmp_path, home):
    log = tmp_path / "robot.mcap"
    write_robot_log(log, home, n_images=6, depth=False)
    cfg = _config(tmp_path, log)
    out = tmp_path / "build"
    assert main(["build", cfg, "--out", str(out), "--quiet"]) == 0
    env = env_dir(out, "lab-run1")
    views = read_jsonl(env / "views.jsonl")
    assert len(views) == 6 and (env / "ingest_report.json").exists()
    assert not (env / "viewpoints.jsonl").exists()  # the log's frames are the views: nothing rendered
    marker = read_json(env / ".ltrrie-done.json")
    assert list(marker["stage_hashes"]) == ["scan", "detect", "filter", "pair"]
    assert "ingest" in marker["stage_seconds"]
    pairs = read_jsonl(env / "pairs.jsonl")
    assert pairs and all(p["target"]["class"] == "cup" and p["receptacle"]["class"] == "table" for p in pairs)
    assert read_jsonl(out / "pairs.jsonl") == pairs
    # a rerun does nothing; a pair option change reruns only pair, on the ingested views
    assert main(["build", cfg, "--out", str(out), "--quiet"]) == 0
    assert read_json(env / ".ltrrie-done.json") == marker
    assert main(["build", cfg, "--out", str(out), "--quiet", "--set", "pair.per_env=1"]) == 0
    again = read_json(env / ".ltrrie-done.json")
    assert again["reused_stages"] == ["detect", "filter"] and len(read_jsonl(env / "pairs.jsonl")) == 1
    # the log changes: ingested again
    write_robot_log(log, home, n_images=4, depth=False)
    assert main(["build", cfg, "--out", str(out), "--quiet"]) == 0
    assert len(read_jsonl(env / "views.jsonl")) == 4


def test_a_missing_or_broken_robot_source_is_reported_and_the_others_run(tmp_path, home, capsys):
    log = tmp_path / "robot.mcap"
    write_robot_log(log, home, n_images=4, depth=False)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(log.read_bytes()[:300])
    cfg = _config(tmp_path, log, extra_robot=[{"kind": "mcap", "path": str(tmp_path / "nope.mcap"), "env": "gone"},
                                              {"kind": "mcap", "path": str(broken), "env": "broken"}])
    out = tmp_path / "build"
    assert main(["build", cfg, "--out", str(out), "--log-json", str(tmp_path / "events.jsonl")]) == 1
    # the progress display (stderr, not a terminal here) counts the source that was not found as the closing line
    # does: 1 ok, 2 failed, nothing remaining
    err = capsys.readouterr()
    assert re.search(r"environments\s+1 done\s+2 failed\s+0 up to date\s+0 remaining", err.err), err.err
    assert "1 environments ok, 2 failed" in err.out
    report = read_json(out / "report.json")
    text = json.dumps(report)
    assert "nope.mcap" in text and "broken.mcap" in text
    assert read_jsonl(env_dir(out, "lab-run1") / "pairs.jsonl")
    assert not env_dir(out, "broken").exists()  # nothing half-written is left as a finished environment
