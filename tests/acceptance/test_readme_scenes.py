"""The README's scene paths, as a user types them: the blocks marked ``<!-- acceptance: PATH STEP -->`` of the paths
``scenes`` (the demo homes: HM3D labelled, MP3D in habitat's layout and in the original ``v1/scans`` one; scan,
viewpoints, render, detect, filter, pair, preview, export-coco, then ``ltrrie build`` with pipelines/hm3d.yaml and
pipelines/mp3d.yaml), ``unlabelled`` (the HM3D home with ``--no-semantics``, a boxes-only detector's COCO file, 3D
instances; and through ``ltrrie build``), ``mp3d-panoramas`` (skybox panoramas with a ``.house`` and with only the
skybox images and connectivity; step by step and through ``ltrrie build``) and ``robot`` (export-mcap and
export-colmap of the demo home, then ``ingest mcap``, ``ingest colmap``, ``ingest photos``, detect, filter, pair and
``ltrrie build`` with pipelines/robot.yaml), run as written with readme_blocks.run_block (each command's exit status
as the README says). Each step's output is read back by its consumer: records by the pydantic models of
``ltrrie.core.records``, images with PIL, COLMAP models with pycolmap, the robot log with the mcap reader,
export-coco with pycocotools. And every flag of the README's synopsis lines exists in ``ltrrie CMD --help``, and
the scene path's bad inputs of issue 24 (a refused render, a missing or malformed --config, an --out that is a file,
an unknown source or environment) are one-line errors with exit 2 that leave the outputs as they were.

Between two blocks the test stands in for what comes from elsewhere: a boxes-only detector's COCO results
(``detic.json``, ``boxes.json``: the ground-truth boxes of the same views, as Detic would give them) and REVERIE's
``BBoxes.json`` (the semantic boxes of the labelled panorama build). One demo generation per path, small homes, a few
viewpoints per floor, 320 x 240 views. (The dataset side, annotate -> eval: test_readme_dataset.py.)
"""
from __future__ import annotations

import base64
import collections
import io
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import readme_blocks as rb
from ltrrie.core import layout
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.records import Detection, Instance, Pair, Scene, Segment, View, Viewpoint

ROOT = rb.ROOT
HM3D = "hm3d-00460-70DKiEx4Zss"  # the README's demo homes (demo-scenes demo --hm3d 1 --mp3d 1; demo/v1 --seed 1)
MP3D_HABITAT, MP3D_V1 = "mp3d-SIk1YnwVjuU", "mp3d-BFnve0MFBaT"
# the steps each path runs, in order; test_every_scene_block_runs checks the README has exactly these
STEPS = {
    "scenes": ["demo", "scan", "views", "detect", "build"],
    "unlabelled": ["views", "detect"],
    "mp3d-panoramas": ["steps", "skybox-only", "skybox-only-boxes"],
    "robot": ["export", "ingest", "detect"],
}


def _blocks(path: str) -> dict:
    return rb.path_blocks(path)


def _run(path: str, step: str, cwd: Path) -> str:
    """Run one README block in ``cwd``; returns what its commands printed (stdout and stderr)."""
    return "\n".join(r.stdout + r.stderr for r in rb.run_block(_blocks(path)[step], cwd))


def _workdir(tmp_path_factory, name: str) -> Path:
    """A folder to run README blocks in, as a checkout would be: ``pipelines/`` at hand."""
    d = tmp_path_factory.mktemp(name)
    (d / "pipelines").symlink_to(ROOT / "pipelines")
    return d


def _records(path: Path, model) -> list:
    """Every line of a jsonl output, validated by its record model (unknown or missing fields fail)."""
    assert path.exists(), path
    return read_jsonl(path, model)


def _pairs(build: Path, env: str) -> list[Pair]:
    return _records(layout.env_dir(build, env) / layout.PAIRS, Pair)


def _check_views(env_dir: Path, size: tuple[int, int] | None = None, depth: bool = True) -> list[View]:
    """views.jsonl and its files: each image opens with PIL at the record's size; depth PNGs are 16-bit."""
    views = _records(env_dir / layout.VIEWS, View)
    assert views
    for v in views:
        with Image.open(env_dir / v.image) as im:
            assert im.size == (v.width, v.height) and im.mode == "RGB"
        if size is not None:
            assert (v.width, v.height) == size
        if depth:
            assert v.depth, v.view_id
            with Image.open(env_dir / v.depth) as d:
                assert d.size == (v.width, v.height) and d.mode in ("I;16", "I")
        if v.instances:
            with Image.open(env_dir / v.instances) as ins:
                assert ins.size == (v.width, v.height)
    return views


def _check_chain(build: Path, env: str, detector: str, min_pairs: int = 1) -> dict:
    """detections, candidates and pairs of one environment, read back with their models."""
    d = layout.env_dir(build, env)
    views = {v.view_id for v in _records(d / layout.VIEWS, View)}
    dets = _records(d / layout.DETECTIONS, Detection)
    assert dets and {x.detector for x in dets} == {detector} and {x.view_id for x in dets} <= views
    cands = _records(d / layout.CANDIDATES, Detection)
    assert 0 < len(cands) <= len(dets)
    pairs = _pairs(build, env)
    assert len(pairs) >= min_pairs, (env, len(pairs))
    for p in pairs:
        assert p.target.view_id in views and p.receptacle.view_id in views and p.env_id == env
    return {"detections": dets, "candidates": cands, "pairs": pairs}


def _coco_results(boxes: dict[str, list[Detection]], views: dict[str, View]) -> dict:
    """A detector's COCO results (a COCO dataset dict) over BUILD's images: ``boxes`` view id -> detections of
    that view; ``views`` the build's views by id (file names ``scenes/<env>/images/<view>.jpg``)."""
    cats = sorted({d.class_ for ds in boxes.values() for d in ds})
    images, anns = [], []
    for k, (vid, v) in enumerate(sorted(views.items()), start=1):
        images.append({"id": k, "file_name": f"{layout.SCENES}/{v.env_id}/{v.image}", "width": v.width,
                       "height": v.height})
        for d in boxes.get(vid, []):
            x0, y0 = max(0.0, d.bbox[0]), max(0.0, d.bbox[1])
            x1, y1 = min(float(v.width), d.bbox[2]), min(float(v.height), d.bbox[3])
            if x1 > x0 and y1 > y0:
                anns.append({"id": len(anns) + 1, "image_id": k, "category_id": cats.index(d.class_) + 1,
                             "bbox": [x0, y0, x1 - x0, y1 - y0], "score": 0.9})
    return {"images": images, "annotations": anns,
            "categories": [{"id": i + 1, "name": c} for i, c in enumerate(cats)]}


# -- scenes: the demo homes step by step -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """The ``scenes`` path's steps up to export-coco, in one folder; returns (folder, what each step printed)."""
    work = _workdir(tmp_path_factory, "scenes")
    out = {step: _run("scenes", step, work) for step in ("demo", "scan", "views", "detect")}
    return work, out


def test_scenes_step_by_step(scenes):
    from pycocotools.coco import COCO

    work, out = scenes
    build = work / "build"
    report = [json.loads(x) for x in (build / "scan_report.jsonl").read_text().splitlines()]
    assert sorted(r["env_id"] for r in report) == sorted([HM3D, MP3D_HABITAT, MP3D_V1])
    assert all(r["status"] == "ok" and r["objects"] > 0 for r in report)
    assert layout.env_ids(build) == sorted([HM3D, MP3D_HABITAT, MP3D_V1])
    v1 = read_json(layout.env_dir(build, MP3D_V1) / layout.SCENE_JSON, Scene)
    assert v1.source == "mp3d" and {"obj", "house", "segmentation_ply"} <= set(v1.files)
    assert Path(v1.files["obj"]).parent.parent.name == "matterport_mesh"
    hab = read_json(layout.env_dir(build, MP3D_HABITAT) / layout.SCENE_JSON, Scene)
    assert {"glb", "house", "semantic_ply"} <= set(hab.files)
    for env in (HM3D, MP3D_HABITAT, MP3D_V1):
        d = layout.env_dir(build, env)
        scene = read_json(d / layout.SCENE_JSON, Scene)
        vps = _records(d / layout.VIEWPOINTS, Viewpoint)
        assert 0 < len(vps) <= 3 * len(scene.floors) and {v.aim_source for v in vps} == {"labels"}
        assert read_json(d / layout.CAMERA)["width"] == 320
        for k in range(len(scene.floors)):
            with Image.open(d / f"topdown_floor{k}.png") as im:
                im.load()
        views = _check_views(d, (320, 240))
        assert len(views) == 3 * len(vps) and all(v.instances for v in views)
        _check_chain(build, env, "semantic")
        assert f"{env}: " in out["views"]  # the viewpoints summary line
    # preview: every picture the page links to exists
    html = (build / "preview" / "index.html").read_text()
    pictures = re.findall(r"<img src=['\"]([^'\"]+)['\"]", html)
    assert len(pictures) >= 3 * 2 and all((build / "preview" / x).exists() for x in pictures)
    for x in pictures:
        with Image.open(build / "preview" / x) as im:
            im.load()
    # export-coco, read by pycocotools
    coco = COCO(str(build / "coco.json"))
    cands = [c for e in layout.env_ids(build) for c in _records(layout.env_dir(build, e) / layout.CANDIDATES,
                                                                  Detection)]
    views = [v for e in layout.env_ids(build) for v in _records(layout.env_dir(build, e) / layout.VIEWS, View)]
    assert len(coco.getImgIds()) == len(views) and len(coco.getAnnIds()) == len(cands)
    assert all((build / im["file_name"]).exists() for im in coco.loadImgs(coco.getImgIds()))
    names = {c["id"]: c["name"] for c in coco.loadCats(coco.getCatIds())}  # the whole vocabulary
    assert collections.Counter(names[a["category_id"]] for a in coco.loadAnns(coco.getAnnIds())) == \
        collections.Counter(c.class_ for c in cands)


def test_scenes_through_build(scenes):
    """``ltrrie build`` with pipelines/hm3d.yaml and pipelines/mp3d.yaml (both MP3D layouts) on the same homes and
    settings: the same pairs as step by step."""
    work, _ = scenes
    _run("scenes", "build", work)
    for build, envs in ((work / "build-hm3d", [HM3D]), (work / "build-mp3d", [MP3D_V1, MP3D_HABITAT])):
        assert layout.env_ids(build) == envs
        report = read_json(build / "report.json")
        assert [e["status"] for e in report["per_environment"]] == ["ok"] * len(envs), report
        for env in envs:
            assert (layout.env_dir(build, env) / ".ltrrie-done.json").exists()
            assert _pairs(build, env) == _pairs(work / "build", env), env
        assert (build / "report.html").exists()
        assert read_jsonl(build / layout.PAIRS, Pair) == [p for e in envs for p in _pairs(build, e)]


# -- unlabelled: the HM3D home without its labels ------------------------------------------------------------------


def _oracle_boxes(labelled: Path, build: Path, env: str, scratch: Path) -> list[Detection]:
    """The semantic boxes of ``build``'s views of ``env``, rendered again with the labelled scene of ``labelled``
    (the unlabelled build never sees them): what a boxes-only detector would find, exactly."""
    from ltrrie.stages.detect import DetectOptions, detect_env
    from ltrrie.stages.render.stage import render_env

    dst = layout.env_dir(scratch, env)
    dst.mkdir(parents=True)
    shutil.copy2(layout.env_dir(labelled, env) / layout.SCENE_JSON, dst / layout.SCENE_JSON)
    for name in (layout.VIEWPOINTS, layout.CAMERA):
        shutil.copy2(layout.env_dir(build, env) / name, dst / name)
    render_env(scratch, env)
    detect_env(scratch, env, DetectOptions(detector="semantic"))
    return read_jsonl(dst / layout.DETECTIONS, Detection)


def test_unlabelled_step_by_step_and_build(scenes, tmp_path):
    work, _ = scenes
    out = _run("unlabelled", "views", work)
    build = work / "build-unlabelled"
    d = layout.env_dir(build, HM3D)
    scene = read_json(d / layout.SCENE_JSON, Scene)
    assert not scene.objects and scene.semantics_hidden and not scene.has_semantics
    vps = _records(d / layout.VIEWPOINTS, Viewpoint)
    assert vps and {v.aim_source for v in vps} == {"geometry"} and all(v.aimed_segment_id for v in vps)
    assert {v.aimed_segment_id for v in vps} <= {s.segment_id for s in _records(d / layout.SEGMENTS, Segment)}
    views = _check_views(d, (320, 240))
    assert not any(v.instances for v in views)
    assert f"{HM3D}: " in out

    dets = _oracle_boxes(work / "build", build, HM3D, tmp_path / "oracle")
    by_view = collections.defaultdict(list)
    for x in dets:
        by_view[x.view_id].append(x)
    coco = _coco_results(by_view, {v.view_id: v for v in views})
    assert coco["annotations"]
    (work / "detic.json").write_text(json.dumps(coco))

    _run("unlabelled", "detect", work)
    chain = _check_chain(build, HM3D, "coco-json")
    assert len(chain["detections"]) == len(coco["annotations"])
    instances = _records(d / "instances.jsonl", Instance)
    placed = [c for c in chain["candidates"] if c.instance_id is not None]
    assert instances and len(placed) >= 0.9 * len(chain["candidates"])
    assert {c.instance_source for c in placed} == {"associated"}
    assert {c.instance_id for c in placed} <= {i.instance_id for i in instances}
    # the same through `ltrrie build` (pipelines/hm3d.yaml, semantics off, coco-json for unlabelled scenes)
    b2 = work / "build-hm3d-unlabelled"
    assert read_json(layout.env_dir(b2, HM3D) / ".ltrrie-done.json")["counts"]["detector"] == {
        "coco-json": len(chain["detections"])}
    assert _pairs(b2, HM3D) == chain["pairs"]


# -- MP3D panoramas, with a .house and with only the skybox images ------------------------------------------------


def _reverie_file(build: Path, env: str) -> dict:
    """REVERIE's BBoxes.json (``{"<scan>_<pano>": {"<objId>": {"name", "visible_pos", "bbox2d"}}}``) of a panorama
    build's semantic boxes: objId = instance id - 1, boxes [x, y, w, h] in view ``view_index``."""
    d = layout.env_dir(build, env)
    views = {v.view_id: v for v in _records(d / layout.VIEWS, View)}
    scan = read_json(d / layout.SCENE_JSON, Scene).scene_id
    out: dict = collections.defaultdict(dict)
    for x in _records(d / layout.DETECTIONS, Detection):
        v = views[x.view_id]
        o = out[f"{scan}_{v.viewpoint_id}"].setdefault(str(x.instance_id - 1), {
            "name": x.class_, "visible_pos": [], "bbox2d": []})
        o["visible_pos"].append(v.view_index)
        o["bbox2d"].append([x.bbox[0], x.bbox[1], x.bbox[2] - x.bbox[0], x.bbox[3] - x.bbox[1]])
    return out


def test_mp3d_panoramas_with_a_house_and_skybox_images_only(tmp_path_factory):
    work = _workdir(tmp_path_factory, "panoramas")
    out = _run("mp3d-panoramas", "steps", work)
    build = work / "build-pano"
    (env,) = layout.env_ids(build)
    d = layout.env_dir(build, env)
    # viewpoints: the connectivity panoramas, aimed, and a summary that says so (issue 19, defect 3)
    conn = json.loads(next((work / "demo-pano" / "mp3d" / "connectivity").glob("*.json")).read_text())
    included = {p["image_id"] for p in conn if p["included"]}
    vps = _records(d / layout.VIEWPOINTS, Viewpoint)
    assert {v.viewpoint_id for v in vps} == included and all(v.aim_source == "labels" for v in vps)
    assert f"{env}: 2 floor(s), {len(vps)} viewpoints = connectivity panoramas (all {len(vps)}; no grid)" in out
    assert not list(d.glob("topdown_floor*.png"))
    views = _check_views(d, (640, 480), depth=False)
    assert len(views) == 3 * len(vps)
    for v in views:
        assert v.renderer == "skybox" and v.instances and 12 <= v.view_index < 24
        assert v.lab_image_name == f"{env.removeprefix('mp3d-')}/{v.viewpoint_id}/id{v.view_index:02d}.jpg"
    chain = _check_chain(build, env, "semantic")
    assert (build / "preview" / "index.html").exists()
    assert _pairs(work / "build-pano-2", env) == chain["pairs"]  # the same through `ltrrie build`

    # only the skybox images and the connectivity: no .house, no mesh
    out = _run("mp3d-panoramas", "skybox-only", work)
    sky = work / "build-skybox"
    ds = layout.env_dir(sky, env)
    report = json.loads((sky / "scan_report.jsonl").read_text().splitlines()[0])
    assert report["status"] == "ok" and report["objects"] == 0 and "no house_segmentations" in report["warnings"][0]
    vps = _records(ds / layout.VIEWPOINTS, Viewpoint)
    assert {v.viewpoint_id for v in vps} == included and all(v.aimed_instance_id is None for v in vps)
    assert f"0 not aimed" not in out and f"{len(vps)} not aimed (rendered as their 12 level views)" in out
    views = _check_views(ds, (640, 480), depth=False)
    assert sorted(v.view_index for v in views) == sorted(list(range(12, 24)) * len(vps))
    assert not any(v.depth or v.instances for v in views)

    reverie = _reverie_file(build, env)
    (work / "BBoxes.json").write_text(json.dumps(reverie))
    out = _run("mp3d-panoramas", "skybox-only-boxes", work)
    assert "not rendered" not in out  # every box is in a level view, and all 12 were rendered
    chain2 = _check_chain(sky, env, "reverie-bboxes")
    sem = {(x.view_id, tuple(x.bbox), x.class_) for x in chain["detections"]}
    assert {(x.view_id, tuple(x.bbox), x.class_) for x in chain2["detections"]} == sem
    assert all({c.split(":")[0] for c in x.not_checked} == {"occluded", "artifact"} for x in chain2["candidates"])
    assert _pairs(work / "build-skybox-2", env) == chain2["pairs"]


# -- robot logs, COLMAP models and photos of the demo home ---------------------------------------------------------


def _check_mcap(path: Path, views: list[View]) -> None:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics == {"/camera/image": "foxglove.CompressedImage", "/camera/calibration":
                          "foxglove.CameraCalibration", "/camera/depth": "foxglove.RawImage",
                          "/tf": "foxglove.FrameTransform"}
        assert set(summary.statistics.channel_message_counts.values()) == {len(views)}
        for _, channel, message in reader.iter_messages(topics=["/camera/image"]):
            img = json.loads(message.data)
            with Image.open(io.BytesIO(base64.b64decode(img["data"]))) as im:
                assert im.format == "JPEG" and im.size == (320, 240)


def _check_colmap(model: Path, views: list[View]) -> None:
    """The exported model, read by pycolmap: one PINHOLE camera of the views' intrinsics, every view's pose."""
    import pycolmap

    rec = pycolmap.Reconstruction(str(model))
    by_name = {Path(v.image).name: v for v in views}
    assert rec.num_images() == len(views)
    for im in rec.images.values():
        v = by_name[im.name]
        cam = rec.cameras[im.camera_id]
        assert cam.model.name == "PINHOLE" and (cam.width, cam.height) == (v.width, v.height)
        assert np.allclose(cam.params, [v.intrinsics.fx, v.intrinsics.fy, v.intrinsics.cx, v.intrinsics.cy])
        cfw = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
        T = np.eye(4)
        T[:3] = cfw.matrix()
        assert np.allclose(np.linalg.inv(T), np.asarray(v.camera_to_world), atol=1e-9)


def _robot_boxes(work: Path) -> dict:
    """COCO results for every ingested view: the labelled build's boxes of the view it came from (the mcap
    frames matched by pose, the COLMAP and photo views by ingest_report.json's image_to_view)."""
    src = layout.env_dir(work / "build", HM3D)
    sviews = {v.view_id: v for v in _records(src / layout.VIEWS, View)}
    dets = collections.defaultdict(list)
    for x in _records(src / layout.DETECTIONS, Detection):
        dets[x.view_id].append(x)
    robot = work / "robot"
    boxes, views = {}, {}
    spos = {k: np.asarray(v.camera_to_world) for k, v in sviews.items()}
    for env in layout.env_ids(robot):
        d = layout.env_dir(robot, env)
        rep = read_json(d / "ingest_report.json")
        names = {Path(k).stem: v for k, v in rep.get("image_to_view", {}).items()}
        origin = {v: k for k, v in names.items()}
        for v in _records(d / layout.VIEWS, View):
            if v.view_id in origin:
                k = origin[v.view_id]
            else:  # an mcap frame: the source view at its pose
                k = min(spos, key=lambda s: np.abs(spos[s] - np.asarray(v.camera_to_world)).max())
                assert np.allclose(spos[k], v.camera_to_world, atol=1e-6)
            sx, sy = v.width / sviews[k].width, v.height / sviews[k].height
            boxes[f"{env}/{v.view_id}"] = [x.model_copy(update={"bbox": [x.bbox[0] * sx, x.bbox[1] * sy,
                                                                          x.bbox[2] * sx, x.bbox[3] * sy]})
                                           for x in dets[k]]
            views[f"{env}/{v.view_id}"] = v
    return _coco_results(boxes, views)


def test_robot_logs_colmap_models_and_photos(scenes):
    work, _ = scenes
    _run("robot", "export", work)
    src = _records(layout.env_dir(work / "build", HM3D) / layout.VIEWS, View)
    _check_mcap(work / "home.mcap", src)
    _check_colmap(work / "home-colmap" / "sparse" / "0", src)
    assert sorted(p.name for p in (work / "home-colmap" / "images").iterdir()) == sorted(
        Path(v.image).name for v in src)

    _run("robot", "ingest", work)
    robot = work / "robot"
    assert layout.env_ids(robot) == ["home-colmap", "home-photos", "home-run"]
    for env, n in (("home-run", len(src)), ("home-colmap", len(src))):
        d = layout.env_dir(robot, env)
        scene = read_json(d / layout.SCENE_JSON, Scene)
        assert scene.source == "robot" and not scene.objects
        views = _check_views(d, (320, 240), depth=env == "home-run")
        assert len(views) == n and all(v.scale_known for v in views)
    photos = layout.env_dir(robot, "home-photos")
    pviews = _check_views(photos, depth=False)
    report = read_json(photos / "ingest_report.json")
    assert len(pviews) >= 3 and report["registered"] == len(pviews)
    assert len(pviews) + len(report["dropped"]) == len(src) and not any(v.scale_known for v in pviews)
    import pycolmap

    assert pycolmap.Reconstruction(str(photos / "colmap")).num_reg_images() == len(pviews)

    (work / "boxes.json").write_text(json.dumps(_robot_boxes(work)))
    _run("robot", "detect", work)
    for env in ("home-run", "home-colmap"):
        _check_chain(robot, env, "coco-json")
    assert _records(layout.env_dir(robot, "home-photos") / layout.DETECTIONS, Detection)
    b = work / "build-robot"
    report = read_json(b / "report.json")
    assert sorted(e["env_id"] for e in report["per_environment"] if e["status"] == "ok") == [
        "home-colmap", "home-photos", "home-run"], report
    assert _pairs(b, "home-colmap") == _pairs(robot, "home-colmap")  # same views, same boxes: same pairs
    assert _pairs(b, "home-run")  # the config's keyframe thresholds keep fewer frames


# -- bad input on the scene path (issue 24): a one-line error, exit 2, earlier outputs as they were ------------------


def _digest(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_bad_input_on_the_scene_path(scenes, tmp_path, capsys):
    from ltrrie.cli import main

    work, _ = scenes
    build = tmp_path / "build"
    shutil.copytree(work / "build", build, ignore=shutil.ignore_patterns("preview", "coco.json"))
    before = _digest(build / "scenes")
    afile = tmp_path / "a-file"
    afile.write_text("x")
    (tmp_path / "bad.yaml").write_text("a: [\n")
    cases = [
        (["render", str(build), "--backend", "skybox"], "the skybox renderer needs a scan of the mp3d-panoramas"),
        (["render", str(build), "--hfov-deg", "90"], "camera.json: the camera asked for differs"),
        (["filter", str(build), "--config", str(tmp_path / "missing.yaml")], "missing.yaml: --config file not found"),
        (["filter", str(build), "--config", str(tmp_path / "bad.yaml")], "bad.yaml:2: not valid YAML"),
        (["preview", str(build), "--out", str(afile)], f"{afile}: --out: exists and is not a folder"),
        (["demo-scenes", str(afile), "--hm3d", "1", "--mp3d", "0"], "is a file"),
        (["scan", str(work / "demo"), "--out", str(tmp_path / "b2"), "--source", "bogus"],
         "unknown scene source 'bogus'; known scene sources: generic, hm3d, mp3d, mp3d-panoramas"),
        (["viewpoints", str(build), "--env", "nope"], "unknown environment(s) ['nope']"),
        (["export-mcap", str(build), "nope", "--out", str(tmp_path / "x.mcap")], "scenes/nope/views.jsonl: no views"),
        (["ingest", "photos", str(tmp_path / "none"), "--out", str(tmp_path / "r"), "--env", "e"],
         "photo folder not found"),
    ]
    for argv, words in cases:
        rc = main(argv + ["--quiet"] if argv[0] in ("render", "viewpoints", "filter", "preview", "scan") else argv)
        err = capsys.readouterr().err
        assert rc == 2 and words in err and "Traceback" not in err and "Value error" not in err, (argv, rc, err)
    assert _digest(build / "scenes") == before  # nothing refused touched the outputs
    assert main(["pair", str(build), "--env", HM3D]) == 0  # one environment's count, not all of them
    out = capsys.readouterr().out
    n = len(_pairs(build, HM3D))
    assert f"\npairs: {n} from 1 environment(s)" in out, out


# -- the README itself -----------------------------------------------------------------------------------------


def test_every_scene_block_runs():
    """The tests above run every block of their paths (a new block must be added to STEPS, in its place)."""
    for path, steps in STEPS.items():
        assert sorted(_blocks(path)) == sorted(steps), path


def _parsers() -> dict[str, object]:
    """``ltrrie CMD [SUB]`` -> its argparse parser."""
    import argparse

    from ltrrie.cli import build_parser

    out = {}

    def walk(parser, prefix):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, p in a.choices.items():
                    out[f"{prefix} {name}".strip()] = p
                    walk(p, f"{prefix} {name}")

    walk(build_parser(), "")
    return out


def test_synopsis_flags_exist():
    """Every ``--flag`` of the README's synopsis lines (``ltrrie CMD ... [--flag X]``) is in ``ltrrie CMD --help``."""
    parsers = _parsers()
    missing = []
    for line, text in rb.synopses():
        words = text.split()[1:]
        cmd = words[0]
        if len(words) > 1 and f"{cmd} {words[1]}" in parsers:
            cmd = f"{cmd} {words[1]}"
        assert cmd in parsers, f"README.md:{line}: `ltrrie {cmd}` is not a command"
        helptext = parsers[cmd].format_help()
        flags = set(re.findall(r"(?<![\w-])--[a-z][\w-]*", text))
        for flag in sorted(flags):
            if not re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", helptext):
                missing.append(f"README.md:{line}: ltrrie {cmd} {flag}")
    assert not missing, "\n".join(missing)
