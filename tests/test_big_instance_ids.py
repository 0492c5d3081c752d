"""Instance ids above 65535 (``rgb24`` instance images) through the whole chain: the synthetic box room with every
object's id offset by 70000, rendered by the raycast renderer from its labelled mesh (the real render stage), then
detect (semantic), filter, pair, preview and the exports: COCO, MCAP, COLMAP and the dataset (split + export)."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core import layout
from ltrrie.core.camera import Camera, write_recorded
from ltrrie.core.io import read_jsonl, write_jsonl
from ltrrie.core.records import Detection, Pair, View, Viewpoint
from ltrrie.core.views import ViewData, read_instances
from ltrrie.synth import rooms

OFFSET = 70000
ENVS = ("synth-big0", "synth-big1", "synth-big2")
CAMERA = Camera(width=320, height=240, hfov_deg=90)


def _boxes():
    return [replace(b, instance_id=b.instance_id + OFFSET if b.instance_id else 0) for b in rooms.default_room()]


@pytest.fixture(scope="module")
def big_build(tmp_path_factory):
    from ltrrie.run.runner import merge_pairs
    from ltrrie.stages.detect import DetectOptions, detect_env
    from ltrrie.stages.filters import filter_env
    from ltrrie.stages.pairing import pair_env
    from ltrrie.stages.render.stage import RenderOptions, render_env

    build = tmp_path_factory.mktemp("big-ids") / "build"
    cams = rooms.default_cameras() + [rooms.Camera((0.5, 1.0, 1.0), 40.0), rooms.Camera((1.0, -1.0, 1.0), -40.0)]
    counts = {}
    for env_id in ENVS:
        env = rooms.write_env(build, env_id, boxes=_boxes(), cameras=cams, width=CAMERA.width, height=CAMERA.height,
                              hfov_deg=CAMERA.hfov_deg).env_dir
        vps = [Viewpoint(viewpoint_id=f"vp{k}", env_id=env_id, floor_index=0, position=list(c.position),
                         floor_height=0.0, yaw_deg=c.yaw_deg) for k, c in enumerate(cams)]
        write_jsonl(env / layout.VIEWPOINTS, vps)
        write_recorded(env, CAMERA)
        counts[env_id] = {"render": render_env(build, env_id, RenderOptions(backend="raycast")),
                          "detect": detect_env(build, env_id, DetectOptions(detector="semantic")),
                          "filter": filter_env(build, env_id), "pair": pair_env(build, env_id)}
    merge_pairs(build, list(ENVS))
    return build, counts


def test_rendered_ids_above_65535_are_rgb24_and_read_back(big_build):
    build, counts = big_build
    ids_of_objects = {b.instance_id for b in _boxes() if b.instance_id}
    assert min(ids_of_objects) > 65535
    for env_id in ENVS:
        env = layout.env_dir(build, env_id)
        views = read_jsonl(env / layout.VIEWS, View)
        assert len(views) == counts[env_id]["render"]["views"] == 15 and {v.renderer for v in views} == {"raycast"}
        seen = set()
        for v in views:
            ids = read_instances(env / v.instances, v.instances_encoding)
            present = set(np.unique(ids).tolist()) - {0}
            assert present <= ids_of_objects
            assert v.instances_encoding == ("rgb24" if present else "uint16")
            assert (ViewData(v, env).instances() == ids).all()  # the detectors' reader agrees
            seen |= present
        assert len(seen) >= 5


def test_detect_filter_pair_keep_the_big_ids(big_build):
    build, counts = big_build
    for env_id in ENVS:
        env = layout.env_dir(build, env_id)
        dets = read_jsonl(env / layout.DETECTIONS, Detection)
        assert dets and all(d.instance_id > OFFSET for d in dets)
        assert {d.visible_method for d in dets} == {"mesh"}  # the labelled mesh's triangles of each big id
        views = {v.view_id: v for v in read_jsonl(env / layout.VIEWS, View)}
        for d in dets:  # the box is the tight box of that id's pixels
            v = views[d.view_id]
            rows, cols = np.nonzero(read_instances(env / v.instances, v.instances_encoding) == d.instance_id)
            assert d.bbox == [cols.min(), rows.min(), cols.max() + 1, rows.max() + 1]
        kept = read_jsonl(env / layout.CANDIDATES, Detection)
        assert kept and counts[env_id]["filter"]["kept"] == len(kept)
        assert counts[env_id]["pair"]["pairs"] > 0
    pairs = read_jsonl(build / layout.PAIRS, Pair)
    assert {p.env_id for p in pairs} == set(ENVS)
    for p in pairs:
        assert p.target.instance_id > OFFSET and p.receptacle.instance_id > OFFSET
        assert all(c.instance_id > OFFSET for c in p.target.candidates + p.receptacle.candidates)


def test_preview_and_coco_mcap_colmap_exports(big_build, tmp_path):
    import pycolmap
    from mcap.reader import make_reader

    build, _ = big_build
    assert main(["preview", str(build), "--quiet"]) == 0
    assert (build / "preview" / "index.html").exists()
    coco = tmp_path / "coco.json"
    assert main(["export-coco", str(build), "--out", str(coco)]) == 0
    data = json.loads(coco.read_text())
    kept = [d for e in ENVS for d in read_jsonl(layout.env_dir(build, e) / layout.CANDIDATES, Detection)]
    assert len(data["annotations"]) == len(kept) > 0
    out = tmp_path / "e.mcap"
    assert main(["export-mcap", str(build), ENVS[0], "--out", str(out)]) == 0
    with open(out, "rb") as f:
        topics = [ch.topic for _, ch, _ in make_reader(f).iter_messages()]
    assert topics.count("/camera/depth") == topics.count("/camera/image") == 15
    assert main(["export-colmap", str(build), ENVS[0], "--out", str(tmp_path / "colmap")]) == 0
    assert pycolmap.Reconstruction(tmp_path / "colmap" / "sparse" / "0").num_reg_images() == 15


def test_dataset_split_and_export(big_build, tmp_path):
    build, _ = big_build
    pairs = read_jsonl(build / layout.PAIRS, Pair)
    ann = tmp_path / "annotations.jsonl"
    ann.write_text("".join(json.dumps({
        "annotation_id": f"a{k:03d}", "pair_id": p.pair_id, "env_id": p.env_id,
        "instruction": f"Carry the {p.target.class_} to the {p.receptacle.class_} number {k}.",
        "annotator_hash": f"h{k % 3}", "status": "accepted", "target_bbox": p.target.bbox,
        "receptacle_bbox": p.receptacle.bbox, "target_instance_id": p.target.instance_id,
        "receptacle_instance_id": p.receptacle.instance_id, "target_class": p.target.class_,
        "receptacle_class": p.receptacle.class_}) + "\n" for k, p in enumerate(pairs)))
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps({"val": {"environments": 1}, "test": {"environments": 1}}))
    assert main(["split", str(build), "--annotations", str(ann), "--targets", str(targets)]) == 0
    out = tmp_path / "dataset"
    assert main(["export", str(build), "--out", str(out), "--formats", "jsonl"]) == 0
    records = [r for s in ("train", "val", "test") for r in read_jsonl(out / f"{s}.jsonl")]
    assert len(records) == len(pairs)
    for r in records:
        for side in ("target", "receptacle"):
            assert r[side]["instance_id"] > OFFSET and r[side]["image_id"] in r[side]["relevant_image_ids"]
            assert (out / r[side]["image"]).exists()
