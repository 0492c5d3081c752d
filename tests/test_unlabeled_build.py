"""Scenes without labels through `ltrrie build`: pipelines/hm3d.yaml on a folder mixing a labelled and an
unlabelled HM3D home (its semantic files removed): the labelled one aims at its objects with `semantic`, the other
aims by geometry with the configured boxes-only detector (coco-json, boxes made from ground truth the build never
sees), gets 3D instances, and report.html says which aim and which instances each environment used; only the changed
detector reruns. (A robot log of a demo home: test_unlabeled_robot.py.)
"""
import json
import shutil
from pathlib import Path

from ltrrie.bench.unlabeled import Noise, box_key, noisy_detections, pairwise, write_coco
from ltrrie.cli import main
from ltrrie.core import layout
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.records import Detection, View, Viewpoint
from ltrrie.synth import demo

PIPELINES = Path(__file__).resolve().parent.parent / "pipelines"


def _oracle_boxes(truth_build: Path, build: Path, env_id: str) -> tuple[list[Detection], dict]:
    """The semantic detector's boxes of ``build``'s views of ``env_id``, rendered again with the labelled scene of
    ``truth_build`` (the build itself never sees them)."""
    from ltrrie.stages.detect import DetectOptions, detect_env
    from ltrrie.stages.render.stage import render_env

    oracle = truth_build.parent / f"oracle-{env_id}"
    dst = layout.env_dir(oracle, env_id)
    dst.mkdir(parents=True)
    shutil.copy2(layout.env_dir(truth_build, env_id) / layout.SCENE_JSON, dst / layout.SCENE_JSON)
    for name in (layout.VIEWPOINTS, layout.CAMERA):
        if (layout.env_dir(build, env_id) / name).exists():
            shutil.copy2(layout.env_dir(build, env_id) / name, dst / name)
    render_env(oracle, env_id)
    detect_env(oracle, env_id, DetectOptions(detector="semantic"))
    return read_jsonl(dst / layout.DETECTIONS, Detection), {v.view_id: v for v in read_jsonl(dst / layout.VIEWS, View)}


def test_hm3d_pipeline_on_a_folder_mixing_labelled_and_unlabelled_scenes(tmp_path):
    homes = demo.generate(tmp_path / "raw", hm3d=2, mp3d=0, seed=1, size="small")
    labelled, unlabelled = homes
    # the truth of the unlabelled home is kept apart; its folder loses the semantic files, as most of HM3D
    keep = tmp_path / "truth" / "hm3d" / unlabelled.folder.name
    shutil.copytree(unlabelled.folder, keep)
    for p in unlabelled.folder.iterdir():
        if ".semantic." in p.name:
            p.unlink()
    assert main(["scan", str(tmp_path / "truth"), "--out", str(tmp_path / "truth-build"), "--quiet"]) == 0

    empty = tmp_path / "none.json"  # a detector run that found nothing yet
    empty.write_text(json.dumps({"images": [{"id": 1, "file_name": "nothing.jpg"}], "annotations": [],
                                 "categories": [{"id": 1, "name": "cup"}]}))
    build = tmp_path / "build"
    base = ["build", str(PIPELINES / "hm3d.yaml"), "--out", str(build), "--quiet",
            "--set", f"scenes.0.root={tmp_path / 'raw'}", "--set", "viewpoints.per_floor=10",
            "--set", "detect.unlabeled=coco-json", "--set", "executor.workers=1"]
    assert main(base + ["--set", f"detect.unlabeled_options.results={empty}"]) == 0

    lab_env, un_env = layout.env_dir(build, labelled.env_id), layout.env_dir(build, unlabelled.env_id)
    assert {v.aim_source for v in read_jsonl(lab_env / layout.VIEWPOINTS, Viewpoint)} == {"labels"}
    assert {v.aim_source for v in read_jsonl(un_env / layout.VIEWPOINTS, Viewpoint)} == {"geometry"}
    assert (un_env / layout.SEGMENTS).exists() and not (lab_env / layout.SEGMENTS).exists()
    assert {d.detector for d in read_jsonl(lab_env / layout.DETECTIONS, Detection)} == {"semantic"}
    assert read_jsonl(un_env / layout.DETECTIONS, Detection) == []

    # the boxes-only detector's results for the unlabelled home's views; the build runs again, from detect on there
    dets, views = _oracle_boxes(tmp_path / "truth-build", build, unlabelled.env_id)
    results, truth = noisy_detections(dets, views, unlabelled.env_id, Noise())
    coco = write_coco(results, tmp_path / "detic.json")
    assert main(base + ["--set", f"detect.unlabeled_options.results={coco}"]) == 0
    marker = read_json(un_env / ".ltrrie-done.json")
    assert marker["reused_stages"] == ["viewpoints", "render"]  # the detect section changed: detect on reran
    counts = marker["counts"]
    assert counts["aim"] == {"geometry": counts["viewpoints"]} and counts["detector"] == {"coco-json": len(results)}
    assert counts["instances"].get("associated", 0) >= 0.95 * counts["candidates"]
    lab_counts = read_json(lab_env / ".ltrrie-done.json")["counts"]
    assert lab_counts["aim"] == {"labels": lab_counts["viewpoints"]} and lab_counts["instances"] == {
        "scene": lab_counts["candidates"]}

    kept = [c for c in read_jsonl(un_env / layout.CANDIDATES, Detection) if c.instance_id is not None]
    sa, st, both = pairwise([c.instance_id for c in kept], [truth.get(box_key(c.view_id, c.bbox)) for c in kept])
    # a few dozen pairs of boxes here (10 viewpoints): looser than the bench's targets, checked in test_unlabeled.py
    assert sa > 20 and both / sa >= 0.9 and both / st >= 0.85, (sa, both / sa, both / st)
    pairs = read_jsonl(un_env / layout.PAIRS)
    assert pairs and all(p["target"]["instance_source"] == "associated" for p in pairs)

    html = (build / "report.html").read_text()
    row = next(line for line in html.split("<tr") if unlabelled.env_id in line and "<td>" in line)
    assert "geometry" in row and "coco-json" in row and "associated in 3D" in row and "segments" in row
    row = next(line for line in html.split("<tr") if labelled.env_id in line and "<td>" in line)
    assert "labels" in row and "semantic" in row and "scene labels" in row
