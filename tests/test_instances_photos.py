"""3D instances for a folder of photos (no depth): a demo home's room photographed on a walk, posed by `ingest
photos` (pycolmap on the CPU: 24 photos of 320x240, one shared fixture), boxes made from ground truth with the bench's
noise; the COLMAP model's points place the boxes in 3D and associate them (ltrrie.stages.model_points,
ltrrie.geometry.lift.lift_points). Without the model the views behave as views without depth always did."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from ltrrie.bench.unlabeled import Noise, box_key, photo_room, room_walk
from ltrrie.core import layout
from ltrrie.core.io import read_json, read_jsonl, write_jsonl
from ltrrie.core.records import Detection, Instance, View

ROOM_ENV = "home-room0"


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    from ltrrie.stages.scan import scan
    from ltrrie.synth import demo

    root = tmp_path_factory.mktemp("photo_room")
    (home,) = demo.generate(root / "raw", hm3d=1, mp3d=0, seed=0, size="small")
    scan(root / "raw", root / "labelled")
    r = max((r for r in home.rooms if r["level"] == 0),
            key=lambda r: (r["rect"][2] - r["rect"][0]) * (r["rect"][3] - r["rect"][1]))
    walk = room_walk(home.env_id, r["rect"], float(home.floor_heights[0]), 0, 24)
    out = photo_room(root / "labelled", root / "work", home.env_id, ROOM_ENV, walk, 320, Noise(), threads=2)
    return root / "work", out["room"]


def _env(work):
    return layout.env_dir(work / "photos-build", ROOM_ENV)


def test_photo_boxes_get_instances_from_the_model_points(room):
    work, figures = room
    env = _env(work)
    views = read_jsonl(env / layout.VIEWS, View)
    assert views and not any(v.depth or v.scale_known for v in views)
    assert figures["registered"] >= 22 and figures["camera_error_m"] < 0.05
    kept = read_jsonl(env / layout.CANDIDATES, Detection)
    placed = [c for c in kept if c.instance_id is not None]
    assert len(placed) >= 0.4 * len(kept)  # small things in small photos hold few features: the rest say why
    assert {c.instance_source for c in placed} == {"associated"} and {c.visible_method for c in placed} == {"points"}
    assert all(c.position and c.world_box for c in placed)
    assert all(c.not_checked == ["artifact: the view has no depth"] for c in placed)
    assert all(c.instance_note and "model points" in c.instance_note for c in kept if c.instance_id is None)
    instances = read_jsonl(env / layout.INSTANCES, Instance)
    assert {c.instance_id for c in placed} == {i.instance_id for i in instances}
    assert any(len(i.views) > 1 for i in instances)
    # association against the labelled build of the same photos (the bench's goal: P >= 0.9, R >= 0.8)
    assert figures["association_pairwise_precision"] >= 0.9 and figures["association_pairwise_recall"] >= 0.8
    # the model's units: unknown scale, estimated from the cameras' height (1.2-1.3 m here, 1.3 m assumed)
    assert 0.8 < figures["units_per_metre"] / figures["units_per_metre_true"] < 1.2
    # ... and recorded with the instances, for the pairing's metric margins
    assert {round(i.units_per_metre, 4) for i in instances} == {figures["units_per_metre"]}
    # the instances' boxes are where the true objects are, in the model's frame: compare with the oracle's
    assert figures["pairs"] > 0


def test_pairs_of_photos_get_relevant_images(room):
    """The export's relevant_image_ids come from the associated ids: more than the pair's own image for some."""
    from ltrrie.bench.unlabeled import _export_relevant

    work, _ = room
    build = work / "photos-build"
    shutil.copy2(_env(work) / layout.PAIRS, build / "pairs.jsonl")
    records = _export_relevant(build, work / "export")
    assert records
    assert any(len(r[side]["relevant_image_ids"]) > 1 for r in records for side in ("target", "receptacle"))


def test_without_the_model_photo_views_behave_as_views_without_depth(room, tmp_path):
    from ltrrie.stages.filters import filter_env

    work, _ = room
    src = _env(work)
    dst = layout.env_dir(tmp_path, ROOM_ENV)
    dst.mkdir(parents=True)
    for name in (layout.SCENE_JSON, layout.VIEWS, layout.DETECTIONS):
        shutil.copy2(src / name, dst / name)
    summary = filter_env(tmp_path, ROOM_ENV)
    kept = read_jsonl(dst / layout.CANDIDATES, Detection)
    assert kept and summary["instances"]["no_depth"] >= len(kept) and "model_points" not in summary["instances"]
    for d in kept:
        assert d.instance_id is None and d.instance_source is None and "no depth" in d.instance_note
        assert {n.split(":")[0] for n in d.not_checked} == {"occluded", "artifact"}
    assert not (dst / layout.INSTANCES).exists()


def test_ingest_colmap_keeps_the_model_and_places_the_same_boxes(room, tmp_path):
    """`ingest colmap` of the kept model (another route to the same photos) keeps its model too; with --scale (the
    estimated metres per unit) the boxes are placed in metres: the same ones as before, scaled."""
    from ltrrie.cli import main
    from ltrrie.stages.filters import filter_env

    work, figures = room
    src = _env(work)
    scale = 1.0 / figures["units_per_metre"]
    build = tmp_path / "b"
    assert main(["ingest", "colmap", str(src / "colmap"), str(src / "images"), "--out", str(build), "--env", "again",
                 "--scale", str(scale), "--quiet"]) == 0
    env = layout.env_dir(build, "again")
    assert (env / "colmap" / "points3D.bin").exists()
    assert read_json(env / "colmap" / layout.COLMAP_MARKER)["scale_known"] is True
    name_of = {v: k for k, v in read_json(env / "ingest_report.json")["image_to_view"].items()}
    view_of = {n[:-4]: v for v, n in name_of.items()}  # photo view id -> this environment's view id
    write_jsonl(env / layout.DETECTIONS, [d.model_copy(update={"view_id": view_of[d.view_id], "env_id": "again"})
                                         for d in read_jsonl(src / layout.DETECTIONS, Detection)])
    summary = filter_env(build, "again")
    assert summary["instances"]["model_points"]["units_per_metre"] == 1.0
    assert "units_per_metre" not in (env / layout.INSTANCES).read_text()  # metres
    before = {box_key(view_of[d.view_id], d.bbox): d for d in read_jsonl(src / layout.CANDIDATES, Detection)}
    after = read_jsonl(env / layout.CANDIDATES, Detection)
    both = [(before[box_key(d.view_id, d.bbox)], d) for d in after
            if d.position and box_key(d.view_id, d.bbox) in before and before[box_key(d.view_id, d.bbox)].position]
    assert len(both) >= 0.9 * sum(d.position is not None for d in after) > 0
    err = [np.linalg.norm(scale * np.asarray(a.position) - np.asarray(b.position)) for a, b in both]
    assert np.median(err) < 0.01 and np.mean(np.asarray(err) < 0.05) > 0.9
