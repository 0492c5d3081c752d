"""Scenes without labels from a robot log: a demo home exported with `export-mcap` (it has depth), ingested back,
detected with boxes made from ground truth the build never sees (coco-json): associated instances checked against
the home's ground truth, and pairs come out. (Unlabelled HM3D homes through `ltrrie build`: test_unlabeled_build.py.)
"""
import numpy as np
import yaml

from ltrrie.bench.unlabeled import Noise, box_key, noisy_detections, pairwise, write_coco
from ltrrie.cli import main
from ltrrie.core import layout
from ltrrie.core.io import read_json, read_jsonl
from ltrrie.core.records import Detection, Scene, View


def test_robot_log_of_a_demo_home_gets_instances_checked_against_truth(tmp_path):
    """export-mcap -> ingest mcap -> coco-json boxes -> filter: the ingested frames are the original views (matched
    by pose), so each box's true instance is known."""
    from ltrrie.interop.mcap import export_mcap
    from ltrrie.sources.robot.mcap_ros2 import ingest_mcap
    from ltrrie.sources.robot.options import McapIngestOptions
    from ltrrie.stages.detect import DetectOptions, detect_env
    from ltrrie.stages.filters import filter_env
    from ltrrie.stages.pairing import pair_env

    cfg = {"seed": 0, "demo": {"hm3d": 1, "mp3d": 0, "size": "small"}, "viewpoints": {"per_floor": 20},
           "executor": {"workers": 1}}
    (tmp_path / "demo.yaml").write_text(yaml.safe_dump(cfg))
    lab = tmp_path / "labelled"
    assert main(["build", str(tmp_path / "demo.yaml"), "--out", str(lab), "--quiet"]) == 0
    (env_id,) = layout.env_ids(lab)
    log = tmp_path / "home.mcap"
    export_mcap(lab, env_id, log)
    robot = tmp_path / "robot"
    ingest_mcap(log, robot, "home-run", McapIngestOptions(blur_threshold=0, min_translation=0, min_rotation=0),
                quiet=True)
    r_env = layout.env_dir(robot, "home-run")
    scene = read_json(r_env / layout.SCENE_JSON, Scene)
    assert scene.source == "robot" and not scene.objects
    rviews = read_jsonl(r_env / layout.VIEWS, View)
    assert all(v.depth for v in rviews)

    # the original view of every ingested frame (same pose), and its true boxes under the frame's view id
    oviews = read_jsonl(layout.env_dir(lab, env_id) / layout.VIEWS, View)
    opos = np.array([np.asarray(v.camera_to_world)[:3, :].ravel() for v in oviews])
    same = {}
    for v in rviews:
        k = int(np.argmin(np.linalg.norm(opos - np.asarray(v.camera_to_world)[:3, :].ravel(), axis=1)))
        assert np.allclose(np.asarray(oviews[k].camera_to_world), np.asarray(v.camera_to_world), atol=1e-3)
        same[oviews[k].view_id] = v.view_id
    assert len(same) == len(rviews) == len(oviews)
    gt = [d.model_copy(update={"view_id": same[d.view_id]})
          for d in read_jsonl(layout.env_dir(lab, env_id) / layout.DETECTIONS, Detection)]
    results, truth = noisy_detections(gt, {v.view_id: v for v in rviews}, "home-run", Noise())
    coco = write_coco(results, tmp_path / "boxes.json")
    detect_env(robot, "home-run", DetectOptions(detector="coco-json", options={"results": str(coco)}))
    summary = filter_env(robot, "home-run")
    assert summary["instances"]["lifted"] > 50
    kept = read_jsonl(r_env / layout.CANDIDATES, Detection)
    placed = [c for c in kept if c.instance_id is not None]
    assert len(placed) >= 0.95 * len(kept) and all(c.instance_source == "associated" for c in placed)
    sa, st, both = pairwise([c.instance_id for c in placed], [truth.get(box_key(c.view_id, c.bbox)) for c in placed])
    assert both / sa >= 0.95 and both / st >= 0.85, (both / sa, both / st)
    # positions agree with the true boxes (the robot's world is the scan's: the poses came through tf)
    objects = {o.instance_id: o for o in read_json(layout.env_dir(lab, env_id) / layout.SCENE_JSON, Scene).objects}
    inside = 0
    for c in placed:
        t = truth.get(box_key(c.view_id, c.bbox))
        if t is not None:
            lo, hi = np.asarray(objects[t].aabb)
            inside += bool(np.all(np.asarray(c.position) >= lo - 0.15) and np.all(np.asarray(c.position) <= hi + 0.15))
    assert inside >= 0.9 * sum(truth.get(box_key(c.view_id, c.bbox)) is not None for c in placed)
    assert pair_env(robot, "home-run")["pairs"] > 5
