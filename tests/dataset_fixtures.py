"""Fixtures for the split / export / stats / eval tests, made with code: a fake BUILD folder (tiny JPEGs, scene.json,
views.jsonl, candidates.jsonl, pairs.jsonl) plus an annotation export as the annotation site writes it, and large
synthetic record sets for speed tests."""
from __future__ import annotations

import hashlib
import json
import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from ltrrie.core import layout
from ltrrie.core.io import write_json, write_jsonl
from ltrrie.core.records import CandidateBox, Detection, DroppedDetection, Intrinsics, Pair, PairSide, Scene, View

TARGET_CLASSES = ["cup", "book", "pillow", "bottle", "towel"]
RECEPTACLE_CLASSES = ["table", "shelf", "bed", "sofa"]
WORDS = ("carry the put bring white red small wooden cup book pillow on in near to from of kitchen table shelf "
         "bed sofa beside left right big blue green chair").split()
W, H = 64, 48


@dataclass
class FakeBuild:
    build: Path
    annotations: Path
    envs: dict  # env_id -> source
    n_annotations: int


def _jpeg(path: Path, rng: random.Random, boxes) -> None:
    img = np.full((H, W, 3), rng.randrange(40, 200), np.uint8)
    for (x0, y0, x1, y1), colour in boxes:
        img[int(y0):int(y1), int(x0):int(x1)] = colour
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path, quality=80)


def _instruction(rng: random.Random) -> str:
    words = [rng.choice(WORDS) for _ in range(rng.randint(6, 22))]
    words[0] = words[0].capitalize()
    return " ".join(words) + rng.choice([".", "", "?", "."])


def make_build(root, envs: dict[str, tuple[str, int]] | None = None, views_per_env: int = 4,
               per_pair: int = 1, seed: int = 0, reselect_every: int = 5, scene_files: bool = True) -> FakeBuild:
    """A BUILD folder under ``root``: ``envs`` maps env_id -> (source, number of pairs). Every view shows three
    objects (two targets, one receptacle) drawn as coloured boxes; instances repeat across the views of an
    environment, so relevant_image_ids can hold several images. ``per_pair`` annotations per pair, from a pool of
    annotators; every ``reselect_every``-th one re-selects the target to another candidate box. ``scene_files``
    False: only pairs.jsonl and the annotations (what ``ltrrie split`` reads), for large builds."""
    rng = random.Random(seed)
    root = Path(root)
    build = root / "build"
    envs = envs or {"hm3d-00001": ("hm3d", 3), "hm3d-00002": ("hm3d", 2), "mp3d-17DRP": ("mp3d", 3)}
    all_pairs: list[Pair] = []
    for env_id, (source, n_pairs) in envs.items():
        edir = layout.env_dir(build, env_id)
        if scene_files:
            edir.mkdir(parents=True, exist_ok=True)
        # instances: 1..4 targets, 10..12 receptacles
        t_inst = {i: TARGET_CLASSES[(i + len(env_id)) % len(TARGET_CLASSES)] for i in range(1, 5)}
        r_inst = {i: RECEPTACLE_CLASSES[(i + len(env_id)) % len(RECEPTACLE_CLASSES)] for i in range(10, 13)}
        if scene_files:
            write_json(edir / layout.SCENE_JSON, Scene(env_id=env_id, source=source,
                                                      scene_id=env_id.split("-")[-1], has_semantics=True).to_dict())
        views, cands = [], []
        boxes_of: dict[str, list[Detection]] = {}
        for j in range(views_per_env):
            view_id = f"vp{j // 3:03d}_{['m60', 'p000', 'p060'][j % 3]}"
            image = f"images/{view_id}.jpg"
            views.append(View(view_id=view_id, env_id=env_id, viewpoint_id=f"vp{j // 3:03d}",
                              yaw_offset_deg=[-60.0, 0.0, 60.0][j % 3],
                              intrinsics=Intrinsics(width=W, height=H, fx=32.0, fy=32.0, cx=32.0, cy=24.0),
                              camera_to_world=np.eye(4).tolist(), width=W, height=H, image=image, renderer="fixture"))
            ti = sorted(rng.sample(sorted(t_inst), 2))
            ri = rng.choice(sorted(r_inst))
            dets = [Detection(view_id=view_id, env_id=env_id, class_=t_inst[ti[0]], role="target", bbox=[2, 4, 20, 22],
                              score=0.9, instance_id=ti[0], detector="semantic"),
                    Detection(view_id=view_id, env_id=env_id, class_=t_inst[ti[1]], role="target", bbox=[24, 4, 40, 20],
                              score=0.8, instance_id=ti[1], detector="semantic"),
                    Detection(view_id=view_id, env_id=env_id, class_=r_inst[ri], role="receptacle",
                              bbox=[4, 26, 60, 46], score=0.95, instance_id=ri, detector="semantic")]
            boxes_of[view_id] = dets
            cands.extend(dets)
            if scene_files:
                _jpeg(edir / image, rng, [(d.bbox, (30 * (d.instance_id % 8), 255 - 20 * (d.instance_id % 10), 90))
                                          for d in dets])
            else:
                rng.randrange(40, 200)  # the draw _jpeg makes: the same pairs either way
        tiny = Detection(view_id=views[0].view_id, env_id=env_id, class_="cup", role="target", bbox=[0, 0, 3, 3],
                         score=0.5, instance_id=99, detector="semantic")
        if scene_files:
            write_jsonl(edir / layout.VIEWS, views)
            write_jsonl(edir / layout.DETECTIONS, [*cands, tiny])
            write_jsonl(edir / layout.CANDIDATES, cands)
            write_jsonl(edir / layout.DROPPED, [DroppedDetection(**tiny.model_dump(), reason="tiny",
                                                                 detail="3x3 px")])
        view_ids = [v.view_id for v in views]
        for p in range(n_pairs):
            tv, rv = rng.sample(view_ids, 2) if len(view_ids) > 1 else (view_ids[0], view_ids[0])
            td = boxes_of[tv][rng.randrange(2)]
            rd = boxes_of[rv][2]

            def side(view_id, det):
                return PairSide(view_id=view_id, image=f"{layout.SCENES}/{env_id}/images/{view_id}.jpg", bbox=det.bbox,
                                class_=det.class_, instance_id=det.instance_id, width=W, height=H,
                                candidates=[CandidateBox(bbox=d.bbox, class_=d.class_, role=d.role,
                                                         instance_id=d.instance_id)
                                            for d in boxes_of[view_id] if d is not det])
            all_pairs.append(Pair(pair_id=f"{env_id}-p{p:03d}", env_id=env_id, source=source,
                                  target=side(tv, td), receptacle=side(rv, rd)))
    all_pairs.sort(key=lambda p: p.pair_id)
    write_jsonl(build / layout.PAIRS, all_pairs)

    annotators = [f"anno{a:02d}" for a in range(7)]
    lines = []
    n = 0
    for pair in all_pairs:
        for a in rng.sample(annotators, per_pair):
            n += 1
            ann = {"annotation_id": f"a{n:05d}", "pair_id": pair.pair_id, "env_id": pair.env_id,
                   "instruction": _instruction(rng), "target_bbox": pair.target.bbox,
                   "receptacle_bbox": pair.receptacle.bbox, "annotator": hashlib.sha256(a.encode()).hexdigest()[:16],
                   "seconds": round(rng.uniform(8, 60), 1), "qc_flags": [],
                   "target_instance_id": pair.target.instance_id, "target_class": pair.target.class_,
                   "receptacle_instance_id": pair.receptacle.instance_id, "receptacle_class": pair.receptacle.class_,
                   "target_reselected": False, "receptacle_reselected": False}
            if reselect_every and n % reselect_every == 0 and pair.target.candidates:
                other = next((c for c in pair.target.candidates if c.role == "target"), None)
                if other is not None:
                    ann.update(target_bbox=other.bbox, target_instance_id=other.instance_id,
                               target_class=other.class_, target_reselected=True)
            lines.append(ann)
    ann_path = root / "annotations.jsonl"
    ann_path.write_text("".join(json.dumps(a) + "\n" for a in lines))
    return FakeBuild(build, ann_path, {e: s for e, (s, _) in envs.items()}, n)


def small_targets(fb: FakeBuild) -> dict:
    """Targets a three-environment fixture can reach: one environment in each split."""
    return {"val": {"samples": None, "environments": 1}, "test": {"samples": None, "environments": 1}}


def many_envs(n_hm3d: int, n_mp3d: int, seed: int = 0, max_pairs: int = 4) -> dict[str, tuple[str, int]]:
    rng = random.Random(seed)
    out = {f"hm3d-{i:05d}": ("hm3d", rng.randint(1, max_pairs)) for i in range(n_hm3d)}
    out.update({f"mp3d-{i:05d}": ("mp3d", rng.randint(1, max_pairs)) for i in range(n_mp3d)})
    return out


def synthetic_samples(seed: int = 0, **sizes):
    """Sample records (no files) for speed tests: uneven environments, as ltrrie.bench.split generates them (its
    defaults, or ``sizes``: n_envs, n_samples, n_mp3d, mp3d_samples)."""
    from ltrrie.bench.split import synthetic_environments
    from ltrrie.core.records import Sample, SampleSide

    out = []
    for e in synthetic_environments(seed=seed, **sizes):
        for i in range(e.samples):
            side = SampleSide(view_id=f"v{i}", image=f"scenes/{e.env_id}/images/v{i}.jpg", bbox=[0, 0, 10, 10],
                              class_="cup", instance_id=1)
            out.append(Sample(sample_id=f"{e.env_id}-{i}", pair_id=f"{e.env_id}-p{i}", instruction="carry the cup",
                              env_id=e.env_id, source=e.source, target=side, receptacle=side))
    return out
