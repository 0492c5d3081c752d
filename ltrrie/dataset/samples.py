"""Samples: an accepted annotation joined with its pair (instruction + target image/box + receptacle image/box).

Input: BUILD/pairs.jsonl (:class:`ltrrie.core.records.Pair`) and the annotation site's export (``ltrrie annotate export``),
one accepted annotation a line. The reader is tolerant about the annotation file's naming, because two spellings
exist for some fields: ``annotator`` or ``annotator_hash``, ``seconds`` or ``time_on_task_s``; the classes and
instance ids of re-selected boxes come as ``target_class`` / ``target_instance_id`` (same for the receptacle) and
fall back to the pair's own; ``respondent_serial`` (a SoSci import's RD01_01) is kept. Nothing is skipped
silently: an annotation of an unknown pair, a repeated annotation id, a missing field or a rejected annotation is an
error naming the file and line.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import iter_jsonl_numbered, read_jsonl
from ltrrie.core.records import Pair, Sample, SampleSide

REQUIRED = ("annotation_id", "pair_id", "instruction", "target_bbox", "receptacle_bbox")
SAMPLES = "samples.jsonl"


def _first(d: dict, *names):
    for n in names:
        if d.get(n) is not None:
            return d[n]
    return None


def _bbox(value, path, line, name) -> list[float]:
    try:
        if isinstance(value, str) or len(value) != 4 or any(isinstance(v, (bool, str)) for v in value):
            raise TypeError
        x0, y0, x1, y1 = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(path, f"{name} must be [x0, y0, x1, y1] numbers, got {value!r}", line) from None
    if not (x1 > x0 and y1 > y0):
        raise InputError(path, f"{name} {value!r} is empty (x1 <= x0 or y1 <= y0)", line)
    return [x0, y0, x1, y1]


def read_pairs(build) -> dict[str, Pair]:
    path = Path(build) / layout.PAIRS
    pairs: dict[str, Pair] = {}
    for lineno, pair in iter_jsonl_numbered(path, Pair):
        if pair.pair_id in pairs:
            raise InputError(path, f"pair_id {pair.pair_id!r} appears twice", lineno)
        pairs[pair.pair_id] = pair
    return pairs


def _side(pair_side, ann: dict, role: str, path, line) -> SampleSide:
    bbox = _bbox(ann[f"{role}_bbox"], path, line, f"{role}_bbox")
    reselected = ann.get(f"{role}_reselected")
    if reselected is None:
        reselected = [round(v, 3) for v in bbox] != [round(float(v), 3) for v in pair_side.bbox]
    if reselected:
        # a re-selected box is another object: its class/instance come from the annotation, or from the
        # candidate box it equals, never from the proposed box
        cls = _first(ann, f"{role}_class")
        inst = _first(ann, f"{role}_instance_id")
        if cls is None and inst is None:
            for c in pair_side.candidates:
                if [round(float(v), 3) for v in c.bbox] == [round(v, 3) for v in bbox]:
                    cls, inst = c.class_, c.instance_id
                    break
    else:
        cls = _first(ann, f"{role}_class") or pair_side.class_
        inst = _first(ann, f"{role}_instance_id")
        if inst is None:
            inst = pair_side.instance_id
    return SampleSide(view_id=pair_side.view_id, image=pair_side.image, bbox=bbox, class_=cls, instance_id=inst,
                      reselected=bool(reselected))


def _serial(value) -> Optional[str]:
    """A SoSci respondent serial as text (the site exports it as text; a hand-made file may give a number)."""
    if value is None or isinstance(value, bool):
        return None
    text = str(value).strip()
    return text or None


def build_samples(build, annotations_path) -> list[Sample]:
    """Join every annotation line with its pair; samples come out sorted by (env_id, pair_id, annotation_id)."""
    annotations_path = Path(annotations_path)
    pairs = read_pairs(build)
    seen: dict[str, int] = {}
    samples: list[Sample] = []
    for lineno, ann in iter_jsonl_numbered(annotations_path):
        if not isinstance(ann, dict):
            raise InputError(annotations_path, "expected a JSON object", lineno)
        missing = [k for k in REQUIRED if ann.get(k) is None]
        if missing:
            raise InputError(annotations_path, f"missing field(s) {missing}", lineno)
        status = ann.get("status", "accepted")
        if status != "accepted":
            raise InputError(annotations_path, f"annotation {ann['annotation_id']!r} has status {status!r}; only "
                             "accepted annotations make samples (`ltrrie annotate export` writes those)", lineno)
        aid = str(ann["annotation_id"])
        if aid in seen:
            raise InputError(annotations_path, f"annotation_id {aid!r} already on line {seen[aid]}", lineno)
        seen[aid] = lineno
        pair = pairs.get(str(ann["pair_id"]))
        if pair is None:
            raise InputError(annotations_path, f"pair_id {ann['pair_id']!r} is not in {Path(build) / layout.PAIRS}",
                             lineno)
        if ann.get("env_id") is not None and ann["env_id"] != pair.env_id:
            raise InputError(annotations_path, f"env_id {ann['env_id']!r} differs from its pair's {pair.env_id!r}",
                             lineno)
        instruction = str(ann["instruction"]).strip()
        if not instruction:
            raise InputError(annotations_path, "empty instruction", lineno)
        seconds = _first(ann, "seconds", "time_on_task_s")
        samples.append(Sample(
            sample_id=aid, annotation_id=aid, pair_id=pair.pair_id, instruction=instruction, env_id=pair.env_id,
            source=pair.source,
            target=_side(pair.target, ann, "target", annotations_path, lineno),
            receptacle=_side(pair.receptacle, ann, "receptacle", annotations_path, lineno),
            annotator_hash=_first(ann, "annotator", "annotator_hash"), study=ann.get("study"),
            time_on_task_s=float(seconds) if seconds is not None else None,
            qc_flags=list(ann.get("qc_flags") or []),
            respondent_serial=_serial(ann.get("respondent_serial")),
        ))
    samples.sort(key=lambda s: (s.env_id, s.pair_id, s.sample_id))
    return samples


def read_samples(build, split: Optional[str] = None) -> list[Sample]:
    path = Path(build) / SAMPLES
    if not path.exists():
        raise InputError(path, "file not found: run `ltrrie split BUILD --annotations FILE` first")
    samples = read_jsonl(path, Sample)
    return [s for s in samples if split is None or s.split == split]
