"""Scenes without object labels, end to end on demo homes (HM3D and MP3D format): labels hidden at scan, geometry
aim, a boxes-only noisy detector (coco-json) made from ground truth the build never sees, 3D instances in the
filter stage, pairs and the exported relevant images, all checked against the labels (ltrrie.bench.unlabeled)."""
import json

import numpy as np
import pytest

from ltrrie.bench.unlabeled import Noise, box_key, middle_fifth_hits, noisy_detections, pairwise, run_homes
from ltrrie.core import layout
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.records import Detection, Instance, Scene, View, Viewpoint


@pytest.fixture(scope="module")
def homes(tmp_path_factory):
    root = tmp_path_factory.mktemp("unlabeled")
    # 10 viewpoints per floor (the bench's default is 20): 30 viewpoints, 90 views per build, the bench's targets
    # still met with the same margins (P 0.98, R 0.94, relevant images F1 0.93, aim 0.97) at half the render time
    result = run_homes(root, hm3d=1, mp3d=1, size="small", per_floor=10, noise=Noise())
    return root, result


def _envs(root):
    return sorted(p.name for p in (root / "unlabelled" / layout.SCENES).iterdir() if p.is_dir())


def test_labels_hidden_at_scan(homes):
    root, _ = homes
    for env_id in _envs(root):
        hidden = read_json(layout.env_dir(root / "unlabelled", env_id) / layout.SCENE_JSON, Scene)
        labelled = read_json(layout.env_dir(root / "labelled", env_id) / layout.SCENE_JSON, Scene)
        assert labelled.objects and labelled.has_semantics and not labelled.semantics_hidden
        assert hidden.objects == [] and not hidden.has_semantics and hidden.semantics_hidden
        assert not {"semantic_glb", "semantic_txt", "semantic_ply"} & set(hidden.files)
        assert [f.height for f in hidden.floors] == [f.height for f in labelled.floors]  # geometry, not labels
        views = read_jsonl(layout.env_dir(root / "unlabelled", env_id) / layout.VIEWS, View)
        assert views and all(v.instances is None for v in views)  # no instance ids rendered
        from ltrrie.sources import load_scene

        assert load_scene(hidden).semantic is None and load_scene(labelled).semantic is not None


def test_geometry_aim_against_the_labelled_aim(homes):
    root, result = homes
    o = result["overall"]
    assert o["viewpoints_ratio"] >= 0.9
    assert o["aimed_on_object_fraction"] >= 0.8 and o["aimed_on_object_fraction_labels"] >= 0.8
    for env_id in _envs(root):
        vps = read_jsonl(layout.env_dir(root / "unlabelled", env_id) / layout.VIEWPOINTS, Viewpoint)
        assert vps and {v.aim_source for v in vps} == {"geometry"} and all(v.aimed_segment_id for v in vps)
        lab = read_jsonl(layout.env_dir(root / "labelled", env_id) / layout.VIEWPOINTS, Viewpoint)
        assert {v.aim_source for v in lab} == {"labels"} and all(v.aimed_instance_id for v in lab)


def test_middle_fifth_measure():
    ids = np.zeros((480, 640), np.uint16)
    ids[100:120, 250:260] = 7  # 200 px, left of the band [256, 384)
    ids[200:230, 300:310] = 5  # 300 px inside it
    assert middle_fifth_hits(ids, {5}) and not middle_fifth_hits(ids, {7})
    ids[200:230, 300:310] = 0
    ids[200:229, 300:310] = 5  # 290 px: too few
    assert not middle_fifth_hits(ids, {5})


def test_every_kept_box_has_an_associated_instance_checked_against_truth(homes):
    root, result = homes
    o = result["overall"]
    assert o["association_pairwise_precision"] >= 0.95 and o["association_pairwise_recall"] >= 0.9
    for env_id in _envs(root):
        env = layout.env_dir(root / "unlabelled", env_id)
        cands = read_jsonl(env / layout.CANDIDATES, Detection)
        assert cands and all(c.detector == "coco-json" for c in cands)
        placed = [c for c in cands if c.instance_id is not None]
        assert len(placed) >= 0.97 * len(cands)
        for c in cands:
            if c.instance_id is None:
                assert c.instance_note  # says why
                continue
            assert c.instance_source == "associated" and len(c.position) == 3 and c.visible_method == "depth"
            lo, hi = np.asarray(c.world_box)
            assert np.all(lo <= np.asarray(c.position) + 1e-6) and np.all(np.asarray(c.position) <= hi + 1e-6)
        instances = read_jsonl(env / layout.INSTANCES, Instance)
        assert {i.instance_id for i in instances} == {c.instance_id for c in placed}
        for inst in instances:  # one instance never holds two boxes of one view
            views = [c.view_id for c in placed if c.instance_id == inst.instance_id]
            assert len(views) == len(set(views)) == inst.detections and sorted(set(views)) == inst.views
        # the figures are what the files say
        views = {v.view_id: v for v in read_jsonl(layout.env_dir(root / "oracle", env_id) / layout.VIEWS, View)}
        _, truth = noisy_detections(read_jsonl(layout.env_dir(root / "oracle", env_id) / layout.DETECTIONS,
                                               Detection), views, env_id, Noise())
        sa, st, both = pairwise([c.instance_id for c in placed], [truth.get(box_key(c.view_id, c.bbox))
                                                                   for c in placed])
        assert result["per_home"][env_id]["association_pairwise_precision"] == round(both / sa, 4)
        assert result["per_home"][env_id]["association_pairwise_recall"] == round(both / st, 4)


def test_pairs_and_exported_relevant_images(homes):
    root, result = homes
    o = result["overall"]
    assert o["already_on_violations"] == 0 and o["same_instance_violations"] == 0
    assert o["relevant_images_f1"] >= 0.9 and o["exported_records"] == o["pairs"] > 10
    pairs = [json.loads(line) for line in (root / "unlabelled" / "pairs.jsonl").read_text().splitlines()]
    assert all(p["target"]["instance_id"] != p["receptacle"]["instance_id"] for p in pairs)
    assert all(p["target"]["instance_source"] == "associated" for p in pairs)
    # an exported record's relevant images include images of the same associated instance beyond its own
    from ltrrie.dataset.export.dataset import collect

    records = list(collect(root / "unlabelled").all_records())
    assert any(len(r["target"]["relevant_image_ids"]) > 1 for r in records)


def test_speed_figures(homes):
    _, result = homes
    o = result["overall"]
    # The target (< 10 % of the build) is measured by `ltrrie bench unlabeled` (README figures); here, on
    # small homes with 10 viewpoints a floor and a shared CI machine (a fresh CI-style run saw 0.15 with another
    # suite running beside it), only a gross regression fails: lifting and association a quarter of the build or more.
    assert 0 < o["lift_association_share"] < 0.25
    assert o["views_per_s"] > 0 and o["views_per_s_labels"] > 0
    assert result["noise"] == {"shift_px": 3.0, "drop": 0.05, "false_boxes": 0.05, "score_jitter": 0.1, "seed": 0}


def test_views_without_depth_record_what_was_not_checked(homes, tmp_path):
    """The same boxes on views whose depth is gone: occluded and artifact are listed in not_checked, no instance
    is made up, and each kept box says why it has none."""
    import shutil

    from ltrrie.core.io import write_jsonl
    from ltrrie.stages.filters import filter_env

    root, _ = homes
    env_id = _envs(root)[0]
    src = layout.env_dir(root / "unlabelled", env_id)
    dst = layout.env_dir(tmp_path, env_id)
    dst.mkdir(parents=True)
    for name in (layout.SCENE_JSON, layout.DETECTIONS):
        shutil.copy2(src / name, dst / name)
    views = [v.model_copy(update={"depth": None}) for v in read_jsonl(src / layout.VIEWS, View)]
    write_jsonl(dst / layout.VIEWS, views)
    summary = filter_env(tmp_path, env_id)
    kept = read_jsonl(dst / layout.CANDIDATES, Detection)
    assert kept and summary["instances"]["no_depth"] >= len(kept)
    for d in kept:
        assert d.instance_id is None and d.instance_source is None and "no depth" in d.instance_note
        assert any(n.startswith("occluded:") for n in d.not_checked)
        assert any(n.startswith("artifact:") for n in d.not_checked)
    assert not (dst / layout.INSTANCES).exists()


def test_scan_cli_no_semantics(tmp_path):
    from ltrrie.cli import main
    from ltrrie.synth import demo

    demo.generate(tmp_path / "raw", hm3d=1, mp3d=0, seed=3, size="small")
    assert main(["scan", str(tmp_path / "raw"), "--out", str(tmp_path / "b"), "--no-semantics", "--quiet"]) == 0
    (env,) = (tmp_path / "b" / "scenes").iterdir()
    scene = read_json(env / "scene.json", Scene)
    assert scene.semantics_hidden and scene.objects == []
    report = [json.loads(line) for line in (tmp_path / "b" / "scan_report.jsonl").read_text().splitlines()]
    assert report[0]["objects"] == 0 and report[0]["has_semantics"] is False
