"""Viewpoints aimed from the geometry (aim_source geometry / auto on floors without labels)."""
import math

import numpy as np
import pytest

from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov, project
from ltrrie.stages.viewpoints import ViewpointOptions, compute_viewpoints
from ltrrie.synth.boxes import box_house


def _strip_labels(loaded):
    loaded.record.objects = []
    loaded.record.has_semantics = False
    loaded.semantic = None
    return loaded


def test_auto_aims_at_segments_where_there_are_no_labels():
    truth = {o.instance_id: o for o in box_house(2).record.objects}
    furniture = [o for o in truth.values() if o.raw_category in ("table", "bed", "shelf")]
    scene = _strip_labels(box_house(2))
    segments: dict = {}
    vps, _, counts = compute_viewpoints(scene, ViewpointOptions(per_floor=8), seed=7, segments=segments)
    assert counts["aim_source"] == {"geometry": len(vps)} and len(vps) >= 12
    assert set(segments) == {0, 1} and counts["segments"] == sum(len(v) for v in segments.values())
    by_id = {s.segment_id: s for v in segments.values() for s in v}
    intr = intrinsics_from_hfov(640, 480, 60)
    for v in vps:
        assert v.aim_source == "geometry" and v.aimed_instance_id is None
        seg = by_id[v.aimed_segment_id]
        assert v.aimed_box == seg.aabb and seg.floor_index == v.floor_index
        centre = np.mean(np.asarray(seg.aabb), axis=0)
        # the segment is a piece of furniture of the ground truth (its box centre inside one's footprint)
        assert any(np.all(centre[:2] >= np.asarray(o.aabb[0])[:2] - 0.05)
                   and np.all(centre[:2] <= np.asarray(o.aabb[1])[:2] + 0.05) for o in furniture), seg
        T = camera_to_world_from_yaw(v.position, math.radians(v.yaw_deg))
        uv, z = project(centre[None], T, intr)
        assert z[0] > 0 and abs(uv[0, 0] - 320) < 1.0  # the aimed view looks at it
    # with labels the same options aim at the labelled objects, and geometry can be asked for explicitly
    labelled = box_house(2)
    lv, _, lc = compute_viewpoints(labelled, ViewpointOptions(per_floor=8), seed=7)
    assert lc["aim_source"] == {"labels": len(lv)} and all(v.aimed_segment_id is None for v in lv)
    gv, _, gc = compute_viewpoints(labelled, ViewpointOptions(per_floor=8, aim_source="geometry"), seed=7)
    assert gc["aim_source"] == {"geometry": len(gv)}
    assert [v.to_dict() for v in gv] == [v.to_dict() for v in vps]  # the labels do not change the geometry aim
    none, _, nc = compute_viewpoints(_strip_labels(box_house(2)), ViewpointOptions(per_floor=8, aim_source="labels"),
                                     seed=7)
    assert none == [] and nc["no_visible_object"] == 16


@pytest.fixture(scope="module")
def demo_env(tmp_path_factory):
    from ltrrie.stages.scan import scan
    from ltrrie.synth import demo

    root = tmp_path_factory.mktemp("demo")
    homes = demo.generate(root / "raw", hm3d=1, mp3d=0, seed=0, size="small")
    build = root / "build"
    scan(root / "raw", build)
    return build, homes[0]


def test_viewpoints_stage_writes_segments_and_draws_them(demo_env):
    import cv2

    from ltrrie.core import layout
    from ltrrie.core.io import read_jsonl
    from ltrrie.core.records import Segment, Viewpoint
    from ltrrie.stages.viewpoints import viewpoints_env

    build, home = demo_env
    env = layout.env_dir(build, home.env_id)
    labels = viewpoints_env(build, home.env_id, ViewpointOptions(per_floor=30), seed=0)
    assert not (env / layout.SEGMENTS).exists()
    plain = cv2.imread(str(env / "topdown_floor0.png"))
    counts = viewpoints_env(build, home.env_id, ViewpointOptions(per_floor=30, aim_source="geometry"), seed=0)
    segs = read_jsonl(env / layout.SEGMENTS, Segment)
    vps = read_jsonl(env / layout.VIEWPOINTS, Viewpoint)
    assert counts["segments"] == len(segs) > 10 and {v.aim_source for v in vps} == {"geometry"}
    assert {v.aimed_segment_id for v in vps} <= {s.segment_id for s in segs}
    # about as many viewpoints as the labelled aim finds (the viewpoints_ratio >= 0.9)
    assert counts["viewpoints"] >= 0.9 * labels["viewpoints"], (counts, labels)
    drawn = cv2.imread(str(env / "topdown_floor0.png"))
    orange = (drawn[..., 2] > 200) & (drawn[..., 1] > 100) & (drawn[..., 1] < 180) & (drawn[..., 0] < 60)
    orange_plain = (plain[..., 2] > 200) & (plain[..., 1] > 100) & (plain[..., 1] < 180) & (plain[..., 0] < 60)
    assert orange.sum() > 200 and orange_plain.sum() < 50
    # back to labels: the stale segments.jsonl goes
    viewpoints_env(build, home.env_id, ViewpointOptions(per_floor=30), seed=0)
    assert not (env / layout.SEGMENTS).exists()
