"""``ltrrie bench unlabeled``: scenes without object labels, measured against the labels' ground truth.

Demo homes (HM3D and MP3D format) are built twice with the real stage functions:

- **labelled** (L): scan -> viewpoints (``aim_source: labels``) -> render -> detect ``semantic`` -> filter -> pair;
- **unlabelled** (U): scan with the labels hidden (``--no-semantics``) -> viewpoints (``auto``: geometry) -> render
  (no instance ids) -> detect ``coco-json`` with a *boxes-only noisy detector* -> filter (lifting and association
  into 3D instances) -> pair.

The noisy detector is made from ground truth the build never sees: U's views are rendered once more with the
labelled scene (the *oracle*, in its own folder), the ``semantic`` detector gives their true boxes, and these are
degraded as a real detector would be (class kept, instance ids removed, score ``1 - |N(0, jitter)|``, each side
shifted by ``N(0, shift_px)`` pixels, a share ``drop`` of the boxes dropped, ``false_boxes`` false boxes per true box
added at random places and sizes with a class of the home) and written as a COCO results file; the settings are in
the output. The oracle's filtered semantic candidates are "the labelled build" of U's views.

Figures (per home, and ``overall``):

``aimed_on_object_fraction``         share of U's aimed views (``_c``) whose middle fifth of columns [2W/5, 3W/5)
                                     shows at least 300 pixels of one labelled target or receptacle (oracle ids);
                                     the camera does not pitch, so a centre ray often passes over a low table
``aimed_on_object_fraction_labels``  the same measure on L's aimed views (the labelled aim)
``viewpoints_ratio``                 U's viewpoints / L's viewpoints
``association_pairwise_precision``   of U's kept detection pairs put in one instance, the share that show one true
                                     instance (a false box matches nothing)
``association_pairwise_recall``      of the kept pairs showing one true instance, the share put in one instance
``relevant_images_f1``               U's exported ``relevant_image_ids`` (``ltrrie export`` of U's pairs with an
                                     annotation each) against those the labelled build gives for the same images:
                                     the gallery images where the oracle's kept candidates show the true instance
``already_on_violations``            U's pairs whose target truly rests on or in the receptacle (the labelled
                                     rule on the true boxes); ``same_instance_violations``: both sides one object
``views_per_s`` / ``views_per_s_labels``  views over the stage seconds (scan to pair) of U and of L
``lift_association_share``           lifting + association (+ the occlusion check against the instances' 3D
                                     boxes) seconds / U's stage seconds (target < 0.1)

``--photos``: folders of photos instead of rendered views with depth. Each home's largest rooms are photographed
on a walk (``--photos-per-room`` photos along the room's south side looking across it, panning +-25 degrees, as a
person with a camera would), the photos' RGB only is posed by ``ingest photos`` as an unknown folder (no depth, no
poses, no scale; one environment per room), and the same noisy detector's boxes go through detect ``coco-json``,
filter (lifting with the COLMAP model's points and association) and pair. The labelled build is the same walk
rendered with the labelled scene (the oracle: ``semantic`` boxes, filtered); each photo view is its oracle view by
``ingest_report.json``'s ``image_to_view``, boxes scaled to the undistorted photo. Figures per room and overall:
``association_pairwise_precision`` / ``_recall`` as above, ``placed_fraction`` (kept boxes that got an instance),
``units_per_metre`` (estimated from the cameras' height) against ``units_per_metre_true`` (the similarity of the
posed camera centres to the rendered ones), ``camera_error_m`` (their median distance after it), what COLMAP
registered, and the pairs' ``already_on_violations`` / ``same_instance_violations`` (true boxes, as above).
"""
from __future__ import annotations

import collections
import json
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.geometry.align import umeyama

HELP = "scenes without labels: geometry aim and 3D instances from a noisy boxes-only detector vs. ground truth"

MIDDLE_PIXELS = 300  # pixels of a labelled object in the middle fifth of the columns for an aimed view to count


def add_arguments(p) -> None:
    p.add_argument("--size", choices=["small", "large"], default="small", help="demo home size")
    p.add_argument("--hm3d", type=int, default=1, help="HM3D-format demo homes")
    p.add_argument("--mp3d", type=int, default=1, help="MP3D-format demo homes")
    p.add_argument("--per-floor", type=int, default=20, help="viewpoints sampled per floor (x3 views)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shift-px", type=float, default=3.0, help="noise: box sides shifted by N(0, this) pixels")
    p.add_argument("--drop", type=float, default=0.05, help="noise: share of the true boxes dropped")
    p.add_argument("--false-boxes", type=float, default=0.05, help="noise: false boxes per true box")
    p.add_argument("--score-jitter", type=float, default=0.1, help="noise: score = 1 - |N(0, this)|")
    p.add_argument("--out", help="keep the builds here (default: a temporary folder)")
    p.add_argument("--photos", action="store_true", help="photo folders of the homes' rooms posed by `ingest "
                   "photos` (no depth), instead of rendered views with depth")
    p.add_argument("--rooms", type=int, default=2, help="--photos: the largest rooms photographed per home")
    p.add_argument("--photos-per-room", type=int, default=24, help="--photos: photos of a room's walk")
    p.add_argument("--width", type=int, default=640, help="--photos: photo width (pixels; height 3/4 of it)")


@dataclass
class Noise:
    shift_px: float = 3.0
    drop: float = 0.05
    false_boxes: float = 0.05
    score_jitter: float = 0.1
    seed: int = 0


def box_key(view_id: str, bbox) -> tuple:
    """How a box is found again after it went through a COCO file and the coco-json detector."""
    return (view_id, *(round(float(v), 1) for v in bbox))


def noisy_detections(truth_dets: list, views: dict, env_id: str, noise: Noise) -> tuple[list[dict], dict]:
    """COCO-style results ``[{"file_name", "category", "bbox" xywh, "score"}]`` made from true boxes, and
    ``box_key -> true instance id`` (None for a false box)."""
    from ltrrie.core.seeds import derive_seed

    rng = np.random.default_rng(derive_seed(noise.seed, env_id, "noisy-boxes"))
    out, truth = [], {}
    classes = sorted({(d.class_, d.role) for d in truth_dets})
    by_view: dict = {}
    for d in truth_dets:
        by_view.setdefault(d.view_id, []).append(d)

    def emit(view_id, cls, bbox, score, iid):
        v = views[view_id]
        x0, y0, x1, y1 = np.clip(np.asarray(bbox, float), 0, [v.width, v.height, v.width, v.height])
        x0, y0, x1, y1 = (round(float(c), 1) for c in (x0, y0, x1, y1))
        if x1 - x0 < 2 or y1 - y0 < 2:
            return
        key = box_key(view_id, (x0, y0, x1, y1))
        if key in truth:
            return
        truth[key] = iid
        out.append({"file_name": f"scenes/{env_id}/{v.image}", "category": cls, "bbox": [x0, y0, x1 - x0, y1 - y0],
                    "score": round(float(score), 4)})

    for view_id in sorted(by_view):
        dets = by_view[view_id]
        for d in dets:
            if rng.random() < noise.drop:
                continue
            bbox = np.asarray(d.bbox, float) + rng.normal(0.0, noise.shift_px, 4)
            emit(view_id, d.class_, bbox, 1.0 - abs(rng.normal(0.0, noise.score_jitter)), d.instance_id)
        v = views[view_id]
        for _ in range(int(rng.poisson(noise.false_boxes * len(dets)))):
            cls = classes[int(rng.integers(len(classes)))][0]
            like = dets[int(rng.integers(len(dets)))].bbox
            w, h = like[2] - like[0], like[3] - like[1]
            x, y = rng.uniform(0, max(1, v.width - w)), rng.uniform(0, max(1, v.height - h))
            emit(view_id, cls, (x, y, x + w, y + h), 1.0 - abs(rng.normal(0.0, noise.score_jitter)), None)
    return out, truth


def write_coco(results: list[dict], path: Path) -> Path:
    """A COCO dataset file (images, categories, annotations) of ``results``, for the coco-json detector."""
    files = sorted({r["file_name"] for r in results})
    cats = sorted({r["category"] for r in results})
    fid = {f: i + 1 for i, f in enumerate(files)}
    cid = {c: i + 1 for i, c in enumerate(cats)}
    doc = {"images": [{"id": fid[f], "file_name": f} for f in files],
           "categories": [{"id": cid[c], "name": c} for c in cats],
           "annotations": [{"id": k + 1, "image_id": fid[r["file_name"]], "category_id": cid[r["category"]],
                            "bbox": r["bbox"], "score": r["score"]} for k, r in enumerate(results)]}
    path.write_text(json.dumps(doc))
    return path


def middle_fifth_hits(ids: np.ndarray, labelled: set, min_pixels: int = MIDDLE_PIXELS) -> bool:
    """Whether the middle fifth of the columns [2W/5, 3W/5) holds >= min_pixels of one labelled object."""
    W = ids.shape[1]
    band = ids[:, (2 * W) // 5:(3 * W) // 5].ravel()
    counts = np.bincount(band.astype(np.int64))
    return any(counts[i] >= min_pixels for i in labelled if i < len(counts))


def aimed_fraction(build: Path, env_id: str, labelled: set) -> Optional[float]:
    """Share of the ``_c`` views of a build's environment (with instance images) whose middle fifth shows a
    labelled target or receptacle."""
    from ltrrie.core import layout
    from ltrrie.core.io import read_jsonl
    from ltrrie.core.records import View
    from ltrrie.core.views import ViewData

    env = layout.env_dir(build, env_id)
    aimed = [v for v in read_jsonl(env / layout.VIEWS, View) if v.view_id.endswith("_c")]
    if not aimed:
        return None
    hits = sum(middle_fifth_hits(ViewData(v, env).instances(), labelled) for v in aimed)
    return hits / len(aimed)


def pairwise(assigned: list, truth: list) -> tuple[int, int, int]:
    """(pairs in one assigned instance, pairs of one true instance, pairs both) over the items of one environment;
    a None truth matches nothing."""
    a = np.asarray(assigned)
    t = np.asarray([-1 - i if x is None else x for i, x in enumerate(truth)])
    same_a = a[:, None] == a[None, :]
    same_t = t[:, None] == t[None, :]
    iu = np.triu_indices(len(a), 1)
    return int(same_a[iu].sum()), int(same_t[iu].sum()), int((same_a & same_t)[iu].sum())


def _timed(seconds: dict, name: str, fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0
    return out


def _stages(build: Path, env_id: str, seconds: dict, vp_opts, detect_opts, per_floor: int) -> dict:
    from ltrrie.stages.detect import detect_env
    from ltrrie.stages.filters import filter_env
    from ltrrie.stages.pairing import pair_env
    from ltrrie.stages.render.stage import render_env
    from ltrrie.stages.viewpoints import viewpoints_env

    out = {"viewpoints": _timed(seconds, "viewpoints", viewpoints_env, build, env_id, vp_opts, 0)}
    out["render"] = _timed(seconds, "render", render_env, build, env_id, None, 0)
    if detect_opts is None:
        return out
    out["detect"] = _timed(seconds, "detect", detect_env, build, env_id, detect_opts, 0)
    out["filter"] = _timed(seconds, "filter", filter_env, build, env_id, None, 0)
    out["pair"] = _timed(seconds, "pair", pair_env, build, env_id, None, 0)
    return out


def _warm_up() -> None:
    """Load the renderer's compiled kernels and the libraries once, so neither build pays it in its timings."""
    import scipy.ndimage  # noqa: F401  (its first import takes about a second)

    from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov
    from ltrrie.stages.render.raycast import RaycastBackend
    from ltrrie.synth.boxes import box_house

    with RaycastBackend(box_house(1)) as backend:
        backend.render(intrinsics_from_hfov(64, 48, 60.0), camera_to_world_from_yaw((4.0, 3.0, 1.0), 0.0))


def _scan(raw: Path, build: Path, semantics: bool) -> dict:
    from ltrrie.stages.scan import scan

    lines = scan(raw, build, semantics=semantics)
    bad = [line for line in lines if line["status"] != "ok"]
    if bad:
        raise RuntimeError(f"bench scan failed: {json.dumps(bad)[:400]}")
    return {line["env_id"]: line["seconds"] for line in lines}


def _oracle(labelled: Path, unlabelled: Path, oracle: Path, env_id: str) -> None:
    """U's viewpoints rendered with the labelled scene, its semantic boxes and their filtered candidates."""
    from ltrrie.core import layout
    from ltrrie.stages.detect import DetectOptions, detect_env
    from ltrrie.stages.filters import filter_env
    from ltrrie.stages.render.stage import render_env

    src, dst = layout.env_dir(unlabelled, env_id), layout.env_dir(oracle, env_id)
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy2(layout.env_dir(labelled, env_id) / layout.SCENE_JSON, dst / layout.SCENE_JSON)
    for name in (layout.VIEWPOINTS, getattr(layout, "CAMERA", "camera.json")):
        if (src / name).exists():
            shutil.copy2(src / name, dst / name)
    render_env(oracle, env_id, None, 0)
    detect_env(oracle, env_id, DetectOptions(detector="semantic"), 0)
    filter_env(oracle, env_id, None, 0)


def _export_relevant(build: Path, work: Path) -> list[dict]:
    """Every exported record of U's pairs (one accepted annotation per pair, all in train)."""
    from ltrrie.core.io import iter_jsonl, write_jsonl
    from ltrrie.dataset.export.dataset import collect
    from ltrrie.dataset.split import run_split

    pairs = list(iter_jsonl(build / "pairs.jsonl"))
    ann = [{"annotation_id": f"a{k:05d}", "pair_id": p["pair_id"], "env_id": p["env_id"], "status": "accepted",
            "instruction": f"carry the {p['target']['class']} to the {p['receptacle']['class']}",
            "target_bbox": p["target"]["bbox"], "receptacle_bbox": p["receptacle"]["bbox"]}
           for k, p in enumerate(pairs)]
    write_jsonl(work / "annotations.jsonl", ann)
    targets = work / "targets.json"
    targets.write_text(json.dumps({"val": {"samples": 0, "environments": 0},
                                   "test": {"samples": 0, "environments": 0}}))
    run_split(build, work / "annotations.jsonl", str(targets), seed=0)
    return list(collect(build).all_records())


def _merge_pairs(build: Path, env_ids: list[str]) -> None:
    from ltrrie.core import layout

    with open(build / "pairs.jsonl", "w") as f:
        for env_id in env_ids:
            p = layout.env_dir(build, env_id) / layout.PAIRS
            if p.exists():
                f.write(p.read_text())


def run_homes(root: Path, hm3d: int, mp3d: int, size: str, per_floor: int, noise: Noise) -> dict:
    from ltrrie.core import layout
    from ltrrie.core.io import read_json, read_jsonl
    from ltrrie.core.records import Detection, Instance, Scene, View
    from ltrrie.stages.detect import DetectOptions
    from ltrrie.stages.pairing import rests_on_or_in
    from ltrrie.stages.viewpoints import ViewpointOptions
    from ltrrie.synth import demo

    raw = root / "raw"
    homes = demo.generate(raw, hm3d=hm3d, mp3d=mp3d, seed=noise.seed, size=size)
    _warm_up()
    L, U, T = root / "labelled", root / "unlabelled", root / "oracle"
    l_scan = _scan(raw, L, True)
    u_scan = _scan(raw, U, False)
    per_home, totals = {}, {"l_vps": 0, "u_vps": 0, "l_views": 0, "u_views": 0, "l_s": 0.0, "u_s": 0.0,
                             "lift_assoc_s": 0.0, "aim_hits": 0.0, "aim_n": 0, "aim_l_hits": 0.0, "aim_l_n": 0,
                             "same_a": 0, "same_t": 0, "both": 0, "pairs": 0, "already_on": 0, "same_instance": 0,
                             "false_box_pairs": 0}
    truths: dict = {}
    for home in homes:
        env_id = home.env_id
        l_sec = {"scan": l_scan[env_id]}
        u_sec = {"scan": u_scan[env_id]}
        lab = _stages(L, env_id, l_sec, ViewpointOptions(per_floor=per_floor, aim_source="labels"),
                      DetectOptions(detector="semantic"), per_floor)
        ust = _stages(U, env_id, u_sec, ViewpointOptions(per_floor=per_floor), None, per_floor)
        _oracle(L, U, T, env_id)
        t_env = layout.env_dir(T, env_id)
        views = {v.view_id: v for v in read_jsonl(t_env / layout.VIEWS, View)}
        results, truth = noisy_detections(read_jsonl(t_env / layout.DETECTIONS, Detection), views, env_id, noise)
        coco = write_coco(results, root / f"noisy-{env_id}.json")
        detect_opts = DetectOptions(detector="auto", unlabeled="coco-json", unlabeled_options={"results": str(coco)})
        from ltrrie.stages.detect import detect_env
        from ltrrie.stages.filters import filter_env
        from ltrrie.stages.pairing import pair_env

        ust["detect"] = _timed(u_sec, "detect", detect_env, U, env_id, detect_opts, 0)
        ust["filter"] = _timed(u_sec, "filter", filter_env, U, env_id, None, 0)
        ust["pair"] = _timed(u_sec, "pair", pair_env, U, env_id, None, 0)
        truths[env_id] = truth

        scene = read_json(layout.env_dir(L, env_id) / layout.SCENE_JSON, Scene)
        labelled_ids = {o.instance_id for o in scene.objects if o.role}
        aabb = {o.instance_id: o.aabb for o in scene.objects}
        u_env = layout.env_dir(U, env_id)
        cands = read_jsonl(u_env / layout.CANDIDATES, Detection)
        cand_truth = [truth.get(box_key(c.view_id, c.bbox)) for c in cands]
        unknown = sum(box_key(c.view_id, c.bbox) not in truth for c in cands)
        with_inst = [(c.instance_id, t) for c, t in zip(cands, cand_truth) if c.instance_id is not None]
        sa, st, both = pairwise([a for a, _ in with_inst], [t for _, t in with_inst]) if with_inst else (0, 0, 0)
        pairs = list(read_jsonl(u_env / layout.PAIRS))
        already = same = false_pairs = 0
        for p in pairs:
            tt = truth.get(box_key(p["target"]["view_id"], p["target"]["bbox"]))
            rt = truth.get(box_key(p["receptacle"]["view_id"], p["receptacle"]["bbox"]))
            if tt is None or rt is None:
                false_pairs += 1
                continue
            same += tt == rt
            already += tt != rt and rests_on_or_in(aabb[tt], aabb[rt], 0.05)
        aim_u = aimed_fraction(T, env_id, labelled_ids)
        aim_l = aimed_fraction(L, env_id, labelled_ids)
        n_l_vps, n_u_vps = lab["viewpoints"]["viewpoints"], ust["viewpoints"]["viewpoints"]
        inst = ust["filter"].get("instances", {})
        lift_assoc = sum(float(inst.get(k, 0.0)) for k in ("lift_s", "associate_s", "occlusion_s"))
        l_total, u_total = sum(l_sec.values()), sum(u_sec.values())
        n_instances = len(read_jsonl(u_env / layout.INSTANCES, Instance)) if (u_env / layout.INSTANCES).exists() else 0
        per_home[env_id] = {
            "source": home.source, "floors": home.num_floors,
            "viewpoints_labels": n_l_vps, "viewpoints_geometry": n_u_vps,
            "viewpoints_ratio": round(n_u_vps / max(1, n_l_vps), 3),
            "segments": ust["viewpoints"].get("segments"),
            "aimed_on_object_fraction": None if aim_u is None else round(aim_u, 3),
            "aimed_on_object_fraction_labels": None if aim_l is None else round(aim_l, 3),
            "noisy_boxes": len(results), "kept": len(cands), "kept_not_from_the_noisy_file": unknown,
            "kept_with_instance": len(with_inst), "associated_instances": n_instances,
            "true_instances_kept": len({t for _, t in with_inst if t is not None}),
            "association_pairwise_precision": round(both / sa, 4) if sa else None,
            "association_pairwise_recall": round(both / st, 4) if st else None,
            "pairs": len(pairs), "pairs_labels": lab["pair"]["pairs"], "already_on_violations": already,
            "same_instance_violations": same, "pairs_with_a_false_box": false_pairs,
            "views": ust["render"]["views"], "views_labels": lab["render"]["views"],
            "views_per_s": round(ust["render"]["views"] / u_total, 2),
            "views_per_s_labels": round(lab["render"]["views"] / l_total, 2),
            "seconds_per_stage": {k: round(v, 3) for k, v in u_sec.items()},
            "seconds_per_stage_labels": {k: round(v, 3) for k, v in l_sec.items()},
            "lift_association_s": round(lift_assoc, 3),
            "lift_association_share": round(lift_assoc / u_total, 4),
        }
        t = totals
        t["l_vps"] += n_l_vps
        t["u_vps"] += n_u_vps
        t["l_views"] += lab["render"]["views"]
        t["u_views"] += ust["render"]["views"]
        t["l_s"] += l_total
        t["u_s"] += u_total
        t["lift_assoc_s"] += lift_assoc
        n_u_c, n_l_c = n_u_vps, n_l_vps
        t["aim_hits"] += (aim_u or 0.0) * n_u_c
        t["aim_n"] += n_u_c
        t["aim_l_hits"] += (aim_l or 0.0) * n_l_c
        t["aim_l_n"] += n_l_c
        t["same_a"] += sa
        t["same_t"] += st
        t["both"] += both
        t["pairs"] += len(pairs)
        t["already_on"] += already
        t["same_instance"] += same
        t["false_box_pairs"] += false_pairs

    env_ids = [h.env_id for h in homes]
    _merge_pairs(U, env_ids)
    f1 = _relevant_f1(U, T, truths, root)
    t = totals
    overall = {
        "aimed_on_object_fraction": round(t["aim_hits"] / max(1, t["aim_n"]), 3),
        "aimed_on_object_fraction_labels": round(t["aim_l_hits"] / max(1, t["aim_l_n"]), 3),
        "viewpoints_ratio": round(t["u_vps"] / max(1, t["l_vps"]), 3),
        "association_pairwise_precision": round(t["both"] / t["same_a"], 4) if t["same_a"] else None,
        "association_pairwise_recall": round(t["both"] / t["same_t"], 4) if t["same_t"] else None,
        **f1,
        "already_on_violations": t["already_on"], "same_instance_violations": t["same_instance"],
        "pairs": t["pairs"], "pairs_with_a_false_box": t["false_box_pairs"],
        "views_per_s": round(t["u_views"] / max(t["u_s"], 1e-9), 2),
        "views_per_s_labels": round(t["l_views"] / max(t["l_s"], 1e-9), 2),
        "lift_association_share": round(t["lift_assoc_s"] / max(t["u_s"], 1e-9), 4),
    }
    targets = {"aimed_on_object_fraction": ">= 0.8", "viewpoints_ratio": ">= 0.9",
               "association_pairwise_precision": ">= 0.95", "association_pairwise_recall": ">= 0.9",
               "relevant_images_f1": ">= 0.9", "already_on_violations": "= 0", "lift_association_share": "< 0.1"}
    return {"overall": overall, "targets": targets, "per_home": per_home, "noise": asdict(noise), "size": size,
            "per_floor": per_floor}


def _relevant_f1(U: Path, T: Path, truths: dict, root: Path) -> dict:
    """relevant_images_f1 of U's export against the labelled build of the same images (the oracle's candidates)."""
    from ltrrie.core import layout
    from ltrrie.core.io import iter_jsonl

    work = root / "export-work"
    work.mkdir(exist_ok=True)
    records = _export_relevant(U, work)
    shown: dict = {}
    for env_id in truths:
        for c in iter_jsonl(layout.env_dir(T, env_id) / layout.CANDIDATES):
            shown.setdefault((env_id, c["view_id"]), set()).add(c["instance_id"])
    gallery: dict = {}
    for r in records:
        for side in ("target", "receptacle"):
            gallery.setdefault(r["env_id"], {})[r[side]["image_id"]] = r[side]["view_id"]
    tp = fp = fn = 0
    for r in records:
        env_id = r["env_id"]
        for side in ("target", "receptacle"):
            s = r[side]
            true_id = truths[env_id].get(box_key(s["view_id"], s["bbox"]))
            want = {s["image_id"]}
            if true_id is not None:
                want |= {img for img, vid in gallery[env_id].items() if true_id in shown.get((env_id, vid), ())}
            got = set(s["relevant_image_ids"])
            tp += len(got & want)
            fp += len(got - want)
            fn += len(want - got)
    prec = tp / (tp + fp) if tp + fp else None
    rec = tp / (tp + fn) if tp + fn else None
    f1 = 2 * prec * rec / (prec + rec) if prec and rec else None
    return {"relevant_images_f1": None if f1 is None else round(f1, 4),
            "relevant_images_precision": None if prec is None else round(prec, 4),
            "relevant_images_recall": None if rec is None else round(rec, 4), "exported_records": len(records)}


def room_walk(env_id: str, rect, floor_z: float, floor_index: int, n: int) -> list:
    """Viewpoints of a walk along a room's south side: ``n`` photos from 0.2 to 0.8 of its width, 8 % of its depth
    in, 1.2-1.3 m above its floor, looking north across it and panning 65-115 degrees, 5.7 degrees down (COLMAP
    needs the overlap and the parallax: turning on the spot gives too little, facing bare walls too few features)."""
    import math

    from ltrrie.core.records import Viewpoint

    x0, y0, x1, y1 = rect
    out = []
    for k in range(n):
        f = 0.2 + 0.6 * k / max(1, n - 1)
        pos = [x0 + f * (x1 - x0), y0 + 0.08 * (y1 - y0), floor_z + 1.2 + 0.05 * (k % 3)]
        out.append(Viewpoint(viewpoint_id=f"walk{k:03d}", env_id=env_id, floor_index=floor_index, position=pos,
                             floor_height=floor_z, yaw_deg=65 + 50 * ((k * 7) % n) / max(1, n - 1),
                             pitch_deg=-math.degrees(math.atan2(0.4, 4.0))))
    return out


def photo_room(labelled: Path, work: Path, env_id: str, room_env: str, viewpoints: list, width: int,
               noise: Noise, threads: int = -1) -> dict:
    """One room of ``--photos`` (see the module doc): the oracle walk in ``work/oracle``, its photos ingested into
    ``work/photos-build`` as ``room_env``, noisy boxes detected, filtered, paired; returns the room's figures and
    the counts for the totals."""
    from ltrrie.core import layout
    from ltrrie.core.camera import Camera
    from ltrrie.core.errors import InputError
    from ltrrie.core.io import read_json, read_jsonl, write_jsonl
    from ltrrie.core.records import Detection, Scene, View
    from ltrrie.sources.robot.photos import ingest_photos
    from ltrrie.stages.detect import DetectOptions, detect_env
    from ltrrie.stages.filters import filter_env
    from ltrrie.stages.pairing import pair_env, rests_on_or_in
    from ltrrie.stages.render.stage import RenderOptions, render_env

    oracle, photos, build = work / "oracle", work / "photos", work / "photos-build"
    t_env = layout.env_dir(oracle, env_id)
    t_env.mkdir(parents=True)
    shutil.copy2(layout.env_dir(labelled, env_id) / layout.SCENE_JSON, t_env / layout.SCENE_JSON)
    write_jsonl(t_env / layout.VIEWPOINTS, viewpoints)
    render_env(oracle, env_id, RenderOptions(yaw_offsets_deg=[0.0], camera=Camera(width=width, height=width * 3 // 4)))
    detect_env(oracle, env_id, DetectOptions(detector="semantic"), 0)
    filter_env(oracle, env_id, None, 0)
    tviews = {v.view_id: v for v in read_jsonl(t_env / layout.VIEWS, View)}
    photos.mkdir()
    for v in tviews.values():
        shutil.copy2(t_env / v.image, photos / f"{v.view_id}.jpg")
    t0 = time.perf_counter()
    try:
        ingest_photos(photos, build, room_env, num_threads=threads, max_features=4096)
    except InputError as e:
        return {"room": {"photos": len(tviews), "error": str(e)}, "counts": None}
    ingest_s = time.perf_counter() - t0
    p_env = layout.env_dir(build, room_env)
    report = read_json(p_env / "ingest_report.json")
    to_view = {Path(k).stem: v for k, v in report["image_to_view"].items()}
    pviews = {v.view_id: v for v in read_jsonl(p_env / layout.VIEWS, View)}
    truth_dets = []
    for d in read_jsonl(t_env / layout.DETECTIONS, Detection):
        pv = pviews.get(to_view.get(d.view_id, ""))
        if pv is None:
            continue
        sx, sy = pv.width / tviews[d.view_id].width, pv.height / tviews[d.view_id].height
        x0, y0, x1, y1 = d.bbox
        truth_dets.append(d.model_copy(update={"view_id": pv.view_id, "bbox": [x0 * sx, y0 * sy, x1 * sx, y1 * sy]}))
    results, truth = noisy_detections(truth_dets, pviews, room_env, noise)
    if not results:
        return {"room": {"photos": len(tviews), "registered": report["registered"],
                         "error": "no labelled object in the registered photos"}, "counts": None}
    coco = write_coco(results, work / "noisy.json")
    detect_env(build, room_env, DetectOptions(detector="coco-json", options={"results": str(coco)}), 0)
    t1 = time.perf_counter()
    summary = filter_env(build, room_env, None, 0)
    filter_s = time.perf_counter() - t1
    pairs = pair_env(build, room_env, None, 0)
    aabb = {o.instance_id: o.aabb for o in read_json(t_env / layout.SCENE_JSON, Scene).objects}
    already = same = 0
    for pr in read_jsonl(p_env / layout.PAIRS):
        tt = truth.get(box_key(pr["target"]["view_id"], pr["target"]["bbox"]))
        rt = truth.get(box_key(pr["receptacle"]["view_id"], pr["receptacle"]["bbox"]))
        if tt is not None and rt is not None:
            same += tt == rt
            already += tt != rt and rests_on_or_in(aabb[tt], aabb[rt], 0.05)
    cands = read_jsonl(p_env / layout.CANDIDATES, Detection)
    with_inst = [(c.instance_id, truth.get(box_key(c.view_id, c.bbox))) for c in cands if c.instance_id is not None]
    sa, st, both = pairwise([a for a, _ in with_inst], [t for _, t in with_inst]) if with_inst else (0, 0, 0)
    est = np.array([np.asarray(pviews[v].camera_to_world)[:3, 3] for v in sorted(pviews)])
    ref = np.array([np.asarray(tviews[k].camera_to_world)[:3, 3] for k in sorted(to_view, key=to_view.get)
                    if to_view[k] in pviews])
    s, R, t = umeyama(est, ref)  # ref units per est unit, and each point's distance after the similarity
    err = np.linalg.norm(s * est @ R.T + t - ref, axis=1)
    model = summary["instances"].get("model_points", {})
    room = {"photos": len(tviews), "registered": report["registered"], "points3D": report["points3D"],
            "camera_error_m": round(float(np.median(err)), 4),
            "units_per_metre": model.get("units_per_metre"), "units_per_metre_true": round(1.0 / s, 4),
            "kept": len(cands), "kept_with_instance": len(with_inst),
            "placed_fraction": round(len(with_inst) / len(cands), 4) if cands else None,
            "associated_instances": summary["instances"].get("associated_instances", 0),
            "true_instances_kept": len({t for _, t in with_inst if t is not None}),
            "association_pairwise_precision": round(both / sa, 4) if sa else None,
            "association_pairwise_recall": round(both / st, 4) if st else None,
            "pairs": pairs.get("pairs", 0), "already_on_violations": already, "same_instance_violations": same,
            "ingest_s": round(ingest_s, 2), "filter_s": round(filter_s, 3)}
    return {"room": room, "counts": {"same_a": sa, "same_t": st, "both": both, "kept": len(cands),
                                     "placed": len(with_inst), "pairs": room["pairs"], "already_on": already,
                                     "same_instance": same}}


def run_photo_homes(root: Path, hm3d: int, mp3d: int, size: str, rooms: int, per_room: int, width: int,
                    noise: Noise) -> dict:
    from ltrrie.synth import demo

    raw = root / "raw"
    homes = demo.generate(raw, hm3d=hm3d, mp3d=mp3d, seed=noise.seed, size=size)
    L = root / "labelled"
    _scan(raw, L, True)
    per_room_out, tot = {}, collections.Counter()
    for home in homes:
        by_area = sorted(home.rooms, key=lambda r: (-(r["rect"][2] - r["rect"][0]) * (r["rect"][3] - r["rect"][1]),
                                                    r["level"], r["rect"]))
        for k, r in enumerate(by_area[:rooms]):
            room_env = f"{home.env_id}-room{k}"
            walk = room_walk(home.env_id, r["rect"], float(home.floor_heights[r["level"]]), int(r["level"]), per_room)
            out = photo_room(L, root / room_env, home.env_id, room_env, walk, width, noise)
            per_room_out[room_env] = {"kind": r.get("kind"), **out["room"]}
            if out["counts"]:
                tot.update(out["counts"])
                tot["rooms_posed"] += 1
    overall = {"rooms": len(per_room_out), "rooms_posed": tot["rooms_posed"],
               "association_pairwise_precision": round(tot["both"] / tot["same_a"], 4) if tot["same_a"] else None,
               "association_pairwise_recall": round(tot["both"] / tot["same_t"], 4) if tot["same_t"] else None,
               "placed_fraction": round(tot["placed"] / tot["kept"], 4) if tot["kept"] else None,
               "kept": tot["kept"], "pairs": tot["pairs"], "already_on_violations": tot["already_on"],
               "same_instance_violations": tot["same_instance"]}
    return {"overall": overall, "targets": {"association_pairwise_precision": ">= 0.9",
                                            "association_pairwise_recall": ">= 0.8", "already_on_violations": "= 0"},
            "per_room": per_room_out, "noise": asdict(noise), "size": size, "photos_per_room": per_room,
            "width": width}


def run(args) -> dict:
    noise = Noise(shift_px=args.shift_px, drop=args.drop, false_boxes=args.false_boxes,
                  score_jitter=args.score_jitter, seed=args.seed)
    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-unlabeled-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        if root.exists() and args.out:
            shutil.rmtree(root)
        root.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        if args.photos:
            result = run_photo_homes(root, args.hm3d, args.mp3d, args.size, args.rooms, args.photos_per_room,
                                     args.width, noise)
        else:
            result = run_homes(root, args.hm3d, args.mp3d, args.size, args.per_floor, noise)
        result["seconds_wall"] = round(time.perf_counter() - t0, 2)
    return result
