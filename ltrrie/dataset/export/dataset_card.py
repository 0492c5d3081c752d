"""The dataset card DATASET/README.md: a YAML header that Hugging Face ``datasets`` reads (configs / data_files and
dataset_info, when the hf format was exported), the files, and a datasheet (how the data was made: sources, camera,
detector, filters, pairing, annotation and QC figures, split), all gathered from the BUILD folder's records.
A figure the BUILD does not record is said to be unrecorded, not guessed."""
from __future__ import annotations

import math
import statistics
from collections import Counter
from pathlib import Path

import yaml

from ltrrie.core import layout
from ltrrie.core.io import atomic_write_text, iter_jsonl, read_json
from ltrrie.dataset.samples import read_samples
from ltrrie.dataset.stats import PAPER, compute
from ltrrie.dataset.export import EXPORTERS
from ltrrie.dataset.export.dataset import DatasetRecords

CARD = "README.md"


def _split_held(split_doc: dict) -> str:
    """How the split met its targets, by split.json's ``exact`` and its report's tiers (a preference missed is said)."""
    if not split_doc.get("exact"):
        return "not all reachable (see split.json report)"
    pref = split_doc.get("report", {}).get("priorities", {}).get("source_samples", {"held": True})
    if pref["held"]:
        return "hit exactly"
    return (f"hit exactly for the split totals and structure; the per-source sample counts (a preference) missed by "
            f"{pref['samples_missed']} samples")


def _jsonl(path: Path):
    return list(iter_jsonl(path)) if path.exists() else []


def datasheet(data: DatasetRecords) -> dict:
    """Figures of how the exported environments were made (missing files give empty figures)."""
    build = data.build
    envs = sorted({r["env_id"] for r in data.all_records()})
    sources = Counter(r["source"] for r in data.all_records())
    env_sources = Counter()
    split_hints = Counter()
    sizes, hfovs, renderers, offsets, heights = Counter(), [], Counter(), Counter(), []
    detectors, kept, dropped = Counter(), 0, Counter()
    for env in envs:
        edir = layout.env_dir(build, env)
        if (edir / layout.SCENE_JSON).exists():
            scene = read_json(edir / layout.SCENE_JSON)
            env_sources[scene.get("source")] += 1
            if scene.get("split_hint"):
                split_hints[f"{scene.get('source')}:{scene['split_hint']}"] += 1
        for v in _jsonl(edir / layout.VIEWS):
            sizes[f"{v['width']}x{v['height']}"] += 1
            fx = (v.get("intrinsics") or {}).get("fx")
            if fx:
                hfovs.append(math.degrees(2 * math.atan(v["width"] / (2 * fx))))
            renderers[v.get("renderer") or "unrecorded"] += 1
            offsets[v.get("yaw_offset_deg")] += 1
        for vp in _jsonl(edir / layout.VIEWPOINTS):
            if vp.get("position") and vp.get("floor_height") is not None:
                heights.append(vp["position"][2] - vp["floor_height"])
        cands = _jsonl(edir / layout.CANDIDATES)
        for d in _jsonl(edir / layout.DETECTIONS) or cands:
            detectors[d.get("detector") or "unrecorded"] += 1
        kept += len(cands)
        for d in _jsonl(edir / layout.DROPPED):
            dropped[d.get("reason") or "unrecorded"] += 1
    pairs = _jsonl(build / layout.PAIRS)
    env_set = set(envs)
    recs = list(data.all_records())
    annotators = {r["annotator"] for r in recs if r.get("annotator")}
    samples = read_samples(build)
    seconds = [s.time_on_task_s for s in samples if s.time_on_task_s is not None]
    flags = Counter(f for s in samples for f in s.qc_flags)
    reselected = sum(1 for r in recs for side in ("target", "receptacle") if r[side].get("reselected"))
    return {
        "environments": len(envs), "instructions_by_source": dict(sorted(sources.items())),
        "scene_sources": dict(sorted((str(k), v) for k, v in env_sources.items())),
        "scene_split_hints": dict(sorted(split_hints.items())),
        "view_sizes": dict(sizes.most_common()), "views": sum(sizes.values()),
        "hfov_deg": round(statistics.median(hfovs), 1) if hfovs else None,
        "camera_height_m": round(statistics.median(heights), 2) if heights else None,
        "renderers": dict(renderers.most_common()),
        "yaw_offsets_deg": sorted(o for o in offsets if o is not None),
        "detectors": dict(detectors.most_common()), "kept_boxes": kept, "dropped_boxes": dict(dropped.most_common()),
        "pairs": sum(1 for p in pairs if p["env_id"] in env_set), "pairs_all": len(pairs),
        "annotated_pairs": len({r["pair_id"] for r in recs}),
        "samples_all": len(samples), "samples_exported": len(recs), "annotators": len(annotators),
        "seconds_median": round(statistics.median(seconds), 1) if seconds else None,
        "qc_flags": dict(flags.most_common()), "reselected_boxes": reselected,
    }


def _kv(d: dict, empty: str = "not recorded") -> str:
    return ", ".join(f"{k}: {v}" for k, v in d.items()) if d else empty


def _fig(value, unit: str) -> str:
    return "not recorded" if value is None else f"{value} {unit}"


def write(data: DatasetRecords, out: Path, formats: list[str]) -> list[str]:
    st = compute(data.records)
    ds = datasheet(data)
    header = {"pretty_name": "LTRRIE-FC-style fetch-and-carry retrieval dataset (ltrrie)", "language": ["en"],
              "tags": ["robotics", "image-retrieval", "instruction-following", "fetch-and-carry"]}
    if "hf" in data.info:
        header.update(data.info["hf"])
    rep = data.split_doc.get("report", {})
    lines = ["---", yaml.safe_dump(header, sort_keys=False).rstrip(), "---", "",
             "# LTRRIE-FC-style dataset", "",
             "Carry instructions written by people for pairs of images of the same home: a target object (red box "
             "in the annotation interface) and a receptacle (green box). Each instruction is a query in two modes: "
             "rank the images of its gallery for the target, and for the receptacle.", "",
             "## Files", "",
             "- `train.jsonl`, `val.jsonl`, `test.jsonl`: one record per instruction (`instruction_id`, `instruction`, "
             "`env_id`, `source`, `split`, `gallery_id`, `target` / `receptacle` with `image_id`, `image`, `bbox` [x0, y0, x1, y1] "
             "pixels, x1/y1 exclusive, `class`, `instance_id`, `relevant_image_ids`).",
             "- `val_<source>.jsonl`, `test_<source>.jsonl`: the per-source subsets (HM3D-FC, MP3D-FC).",
             "- `galleries/<split>.json`: image id -> image path, environment, source, gallery id, and the groups "
             "(gallery id -> environments). The gallery of a query is every image of its group of environments (in "
             "val and test the lab's groups of several HM3D scenes, else its environment); relevant images show the "
             "same object instance.",
             "- `images/<env>/<view>.jpg`: the images."]
    lines += [f"- {card}" for card in (getattr(EXPORTERS.get(fmt), "CARD_LINE", None) for fmt in formats) if card]
    lines += ["- `export.json`: the export manifest.", "",
              "## Figures", "",
              "| | this dataset | paper (LTRRIE-FC) |", "|---|---:|---:|"]
    for k in ("instructions", "images", "environments", "vocabulary", "words", "avg_words"):
        lines.append(f"| {k} | {st[k]} | {PAPER[k]} |")
    lines += ["", f"Words: {st['word_rule']}.", "",
              "| split | instructions | environments | images | per source |", "|---|---:|---:|---:|---|"]
    for split, d in st["splits"].items():
        per = ", ".join(f"{s}: {x['instructions']} / {x['environments']} envs" for s, x in d["sources"].items())
        lines.append(f"| {split} | {d['instructions']} | {d['environments']} | {d['images']} | {per} |")
    lines += ["", "No environment is in two splits.", "",
              "## Datasheet", "",
              "### Sources", "",
              f"- Environments: {ds['environments']} ({_kv(ds['scene_sources'])}); instructions by source: "
              f"{_kv(ds['instructions_by_source'])}.",
              f"- Standard splits of the scans (scene records): {_kv(ds['scene_split_hints'])}.",
              "- The scans themselves (HM3D, Matterport3D) are under their own licences and are not redistributed "
              "by the toolkit; this dataset holds rendered images of them.", "",
              "### Camera and views", "",
              f"- Views: {ds['views']} ({_kv(ds['view_sizes'])}); horizontal field of view (median): "
              f"{_fig(ds['hfov_deg'], 'deg')}; camera height above the floor (median): "
              f"{_fig(ds['camera_height_m'], 'm')}.",
              f"- Yaw offsets at each viewpoint: {ds['yaw_offsets_deg'] or 'not recorded'} deg; renderers: "
              f"{_kv(ds['renderers'])}.", "",
              "### Detection, filters and pairing", "",
              f"- Detections by detector: {_kv(ds['detectors'])}.",
              f"- Boxes kept: {ds['kept_boxes']}; dropped by reason: {_kv(ds['dropped_boxes'])}.",
              f"- Pairs (target image x receptacle image of the same environment): {ds['pairs']} in these "
              f"environments ({ds['pairs_all']} in the build); annotated: {ds['annotated_pairs']}.", "",
              "### Annotation and quality control", "",
              f"- Accepted annotations: {ds['samples_all']}, {ds['samples_exported']} exported"
              + (" (the others are in environments the split left unused)"
                 if ds['samples_all'] != ds['samples_exported'] else "")
              + f"; annotators: {ds['annotators']} (salted hashes).",
              f"- Median time on task: {_fig(ds['seconds_median'], 's')}; boxes re-selected by annotators: "
              f"{ds['reselected_boxes']}.",
              f"- QC flags on accepted annotations: {_kv(ds['qc_flags'], 'none')}.", "",
              "### Split", "",
              f"- Whole environments per split, seed {data.split_doc.get('seed')}; "
              f"targets {_split_held(data.split_doc)}; "
              f"unused environments: {rep.get('unused', {}).get('environments', 0)}.", ""]
    atomic_write_text(out / CARD, "\n".join(lines))
    data.info["datasheet"] = ds
    return [CARD]
