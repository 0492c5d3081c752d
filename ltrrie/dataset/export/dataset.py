"""The exported dataset, in memory: records per split, the images, the galleries; and the export driver.

`collect(BUILD)` reads BUILD/samples.jsonl and split.json (``ltrrie split``), the environments' views.jsonl and
candidates.jsonl, and builds one record per instruction:

- ``image_id`` of an image is ``{env_id}_{view_id}``; the image file is ``images/{env_id}/{view_id}{ext}``.
- ``instruction_id`` is ``{env}_target_{target view}_to_dest_{receptacle view}_{serial}`` (the lab's form), the
  serial counting the instructions of the same image pair in sample-id order (the lab export's ids take a SoSci
  respondent's serial instead where the sample has one: :mod:`ltrrie.dataset.lab_ids`).
- The gallery of an environment is every image that a sample of that environment uses (as target or
  receptacle image); an environment is in one split only, so this is also "the images of its split and
  environment". ``relevant_image_ids`` of a side are the gallery images that show the same instance (a kept
  candidate box, or a pair box, with that instance id in that view); a box without an instance id (drawn by
  hand) is relevant in its own image only. It always contains the side's own ``image_id``.
- ``gallery_id``: the group of environments (split.json's groups, ``ltrrie split``) whose images together are the
  gallery of a query; instance ids are per environment, so the relevant images stay in the query's environment.

The export driver (:mod:`.driver`) writes the formats from these records; the readers below (:func:`read_records`,
:func:`read_gallery`, :func:`read_groups`) open a finished export.
"""
from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import iter_jsonl, read_json
from ltrrie.dataset.samples import read_samples
from ltrrie.dataset.lab_ids import environment_ids
from ltrrie.dataset.split import SPLITS, read_split
from ltrrie.dataset.split import gallery_of as split_gallery_of

MANIFEST = "export.json"
IMAGES = "images"
GALLERIES = "galleries"
SUBSET_SOURCES = ("hm3d", "mp3d")  # val_<source>.jsonl / test_<source>.jsonl are always written for these


@dataclass
class ImageEntry:
    image_id: str
    env_id: str
    source: str
    split: str
    view_id: str
    src: Path  # absolute path of the BUILD image
    path: str  # path inside DATASET
    width: Optional[int] = None
    height: Optional[int] = None
    lab_image_name: Optional[str] = None  # skybox views: the lab's <scan>/<pano>/idNN.jpg (views.jsonl)


@dataclass
class DatasetRecords:
    build: Path
    records: dict[str, list[dict]]  # split -> records (sorted by instruction_id)
    images: dict[str, ImageEntry]  # image_id -> entry
    split_doc: dict
    info: dict = field(default_factory=dict)
    gallery_of: dict[str, str] = field(default_factory=dict)  # env_id -> gallery_id
    lab_env: dict[str, str] = field(default_factory=dict)  # env_id -> lab environment id
    respondent_serial: dict[str, str] = field(default_factory=dict)  # sample_id -> SoSci RD01_01, where there is one

    def groups(self, split: str) -> dict[str, dict]:
        """gallery_id -> {"source", "environments"} of the split's groups that hold exported environments (every
        group of split.json, in its order, with the environments that have samples)."""
        present = {e.env_id for e in self.images.values() if e.split == split}
        out = {}
        for g in self.split_doc["splits"].get(split, {}).get("groups", []):
            envs = [e for e in g["environments"] if e in present]
            if envs:
                out[g["gallery_id"]] = {"source": g["source"], "environments": envs}
        for env_id in sorted(present - {e for g in out.values() for e in g["environments"]}):
            e = next(x for x in self.images.values() if x.env_id == env_id)
            out.setdefault(self.gallery_of[env_id], {"source": e.source, "environments": []})["environments"].append(
                env_id)
        return out

    def all_records(self):
        for split in SPLITS:
            yield from self.records.get(split, [])

    def sources(self, split: Optional[str] = None) -> list[str]:
        recs = self.records.get(split, []) if split else list(self.all_records())
        return sorted({r["source"] for r in recs})

    def gallery(self, split: str) -> dict[str, dict]:
        return {i: {"image": e.path, "env_id": e.env_id, "source": e.source, "gallery_id": self.gallery_of[e.env_id]}
                for i, e in sorted(self.images.items()) if e.split == split}

    def counts(self) -> dict:
        out = {}
        for split in SPLITS:
            recs = self.records.get(split, [])
            out[split] = {"instructions": len(recs), "environments": len({r["env_id"] for r in recs}),
                          "images": sum(1 for e in self.images.values() if e.split == split)}
        return out


def image_id_of(env_id: str, view_id: str) -> str:
    return f"{env_id}_{view_id}"


def _instance_views(build: Path, env_id: str, pairs_by_env: dict) -> dict[str, set[int]]:
    """view_id -> instance ids shown there (kept candidates, plus the pairs' own and candidate boxes)."""
    shown: dict[str, set[int]] = defaultdict(set)
    cpath = layout.env_dir(build, env_id) / layout.CANDIDATES
    if cpath.exists():
        for c in iter_jsonl(cpath):
            if c.get("instance_id") is not None:
                shown[c["view_id"]].add(int(c["instance_id"]))
    for pair in pairs_by_env.get(env_id, []):
        for side in (pair["target"], pair["receptacle"]):
            for box in [side, *side.get("candidates", [])]:
                if box.get("instance_id") is not None:
                    shown[side["view_id"]].add(int(box["instance_id"]))
    return shown


def _view_info(build: Path, env_id: str) -> dict[str, tuple]:
    """view_id -> (width, height, lab_image_name) of the environment's views.jsonl."""
    vpath = layout.env_dir(build, env_id) / layout.VIEWS
    if not vpath.exists():
        return {}
    return {v["view_id"]: (v.get("width"), v.get("height"), v.get("lab_image_name")) for v in iter_jsonl(vpath)}


def collect(build) -> DatasetRecords:
    build = Path(build)
    split_doc = read_split(build)
    samples = [s for s in read_samples(build) if s.split is not None]
    if not samples:
        raise InputError(build / "samples.jsonl", "no sample has a split: run `ltrrie split` first")
    # one split per environment: the split's own guarantee, checked again here
    env_split: dict[str, str] = {}
    for s in samples:
        if env_split.setdefault(s.env_id, s.split) != s.split:
            raise InputError(build / "samples.jsonl", f"environment {s.env_id} has samples in {env_split[s.env_id]} "
                             f"and {s.split}: rerun `ltrrie split`")
    for split, d in split_doc["splits"].items():
        for env_id in d["environments"]:
            if env_id in env_split and env_split[env_id] != split:
                raise InputError(build / "split.json", f"{env_id} is in {split} there but {env_split[env_id]} in "
                                 "samples.jsonl: rerun `ltrrie split`")
    pairs_by_env: dict[str, list[dict]] = defaultdict(list)
    if (build / layout.PAIRS).exists():
        for p in iter_jsonl(build / layout.PAIRS):
            pairs_by_env[p["env_id"]].append(p)

    by_env: dict[str, list] = defaultdict(list)
    for s in samples:
        by_env[s.env_id].append(s)
    lab_env = split_doc.get("lab_environments") or environment_ids(build, by_env)  # older split.json: none
    gallery_of = split_gallery_of(split_doc, lab_env)
    images: dict[str, ImageEntry] = {}
    records: dict[str, list[dict]] = {split: [] for split in SPLITS}
    for env_id in sorted(by_env):
        env_samples = sorted(by_env[env_id], key=lambda s: s.sample_id)
        shown = _instance_views(build, env_id, pairs_by_env)
        view_info = _view_info(build, env_id)
        gallery: dict[str, str] = {}  # view_id -> image_id
        for s in env_samples:
            for side in (s.target, s.receptacle):
                if side.view_id in gallery:
                    continue
                iid = image_id_of(env_id, side.view_id)
                if iid in images:
                    raise InputError(build, f"image id {iid} names two images: environment and view ids collide")
                src = (build / side.image).resolve()
                if not src.exists():
                    raise InputError(build / "samples.jsonl", f"image {side.image} of sample {s.sample_id} not found")
                w, h, lab_name = view_info.get(side.view_id, (None, None, None))
                images[iid] = ImageEntry(iid, env_id, s.source, s.split, side.view_id, src,
                                         f"{IMAGES}/{env_id}/{side.view_id}{src.suffix.lower() or '.jpg'}", w, h,
                                         lab_name)
                gallery[side.view_id] = iid
        serial: dict[tuple, int] = defaultdict(int)
        for s in env_samples:
            key = (s.target.view_id, s.receptacle.view_id)
            iid = f"{env_id}_target_{s.target.view_id}_to_dest_{s.receptacle.view_id}_{serial[key]}"
            serial[key] += 1

            def side_record(side):
                own = gallery[side.view_id]
                if side.instance_id is None:
                    relevant = [own]
                else:
                    relevant = sorted({own} | {gallery[v] for v in gallery if side.instance_id in shown.get(v, ())})
                e = images[own]
                return {"image_id": own, "image": e.path, "view_id": side.view_id, "bbox": side.bbox,
                        "class": side.class_, "instance_id": side.instance_id, "reselected": side.reselected,
                        "width": e.width, "height": e.height, "relevant_image_ids": relevant}

            records[s.split].append({
                "instruction_id": iid, "instruction": s.instruction, "env_id": env_id, "source": s.source,
                "split": s.split, "gallery_id": gallery_of[env_id], "sample_id": s.sample_id, "pair_id": s.pair_id,
                "annotator": s.annotator_hash,
                "target": side_record(s.target), "receptacle": side_record(s.receptacle),
            })
    for split in SPLITS:
        records[split].sort(key=lambda r: r["instruction_id"])
    ids = [r["instruction_id"] for split in SPLITS for r in records[split]]
    assert len(ids) == len(set(ids)), "instruction ids are unique"
    return DatasetRecords(build, records, images, split_doc, gallery_of=gallery_of,
                          lab_env={e: lab_env[e] for e in by_env},
                          respondent_serial={s.sample_id: s.respondent_serial for s in samples if s.respondent_serial})


def open_dataset(dataset) -> Path:
    """Check that DATASET is a finished export (its manifest exists); returns its path."""
    dataset = Path(dataset)
    if not (dataset / MANIFEST).exists():
        raise InputError(dataset, f"no {MANIFEST}: not a finished `ltrrie export` folder")
    return dataset


def read_records(dataset, split: Optional[str] = None, source: Optional[str] = None) -> list[dict]:
    """Records of DATASET's JSONL files (one split, or all), optionally of one source only."""
    dataset = open_dataset(dataset)
    splits = [split] if split else list(SPLITS)
    out = []
    for s in splits:
        if s not in SPLITS:
            raise InputError(dataset, f"unknown split {s!r}; known: {list(SPLITS)}")
        out += [r for r in iter_jsonl(dataset / f"{s}.jsonl") if source is None or r["source"] == source]
    return out


def read_gallery(dataset, split: str) -> dict[str, dict]:
    """image_id -> {"image", "env_id", "source", "gallery_id"} (an export older than galleries: gallery_id =
    env_id)."""
    path = open_dataset(dataset) / GALLERIES / f"{split}.json"
    images = read_json(path)["images"]
    for g in images.values():
        g.setdefault("gallery_id", g["env_id"])
    return images


def read_groups(dataset, split: str) -> dict[str, dict]:
    """gallery_id -> {"source", "environments"} of DATASET/galleries/<split>.json (older exports: one per
    environment)."""
    doc = read_json(open_dataset(dataset) / GALLERIES / f"{split}.json")
    if "groups" in doc:
        return doc["groups"]
    out: dict[str, dict] = {}
    for g in doc["images"].values():
        out.setdefault(g["env_id"], {"source": g["source"], "environments": [g["env_id"]]})
    return out


def jsonl_dump(records) -> str:
    return "".join(json.dumps(r, ensure_ascii=False, separators=(",", ":")) + "\n" for r in records)
