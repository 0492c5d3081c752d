"""JSONL export (the default): DATASET/{train,val,test}.jsonl, {val,test}_{hm3d,mp3d,...}.jsonl and
galleries/{split}.json (``images``: image_id -> image path, env, source, gallery_id; ``groups``: gallery_id ->
source and environments. The gallery of a query is the images of its gallery_id).

One record per instruction: instruction_id, instruction, env_id, source, split, gallery_id, sample_id, pair_id,
annotator,
and target / receptacle objects with image_id, image (path inside DATASET), view_id, bbox [x0,y0,x1,y1] pixels
(x1/y1 exclusive), class, instance_id, reselected, width, height, relevant_image_ids."""
from __future__ import annotations

from pathlib import Path

from ltrrie.core.io import atomic_write_text, write_json
from ltrrie.dataset.export.dataset import GALLERIES, SUBSET_SOURCES, DatasetRecords, jsonl_dump

SUBSET_SPLITS = ("val", "test")


def subset_files(data: DatasetRecords) -> dict[str, tuple[str, str]]:
    """file stem -> (split, source) for the per-source subsets (always hm3d and mp3d, plus any other present)."""
    out = {}
    for split in SUBSET_SPLITS:
        for src in sorted(set(SUBSET_SOURCES) | set(data.sources(split))):
            out[f"{split}_{src}"] = (split, src)
    return out


def write(data: DatasetRecords, out: Path) -> list[str]:
    files = []
    for split, recs in data.records.items():
        atomic_write_text(out / f"{split}.jsonl", jsonl_dump(recs))
        files.append(f"{split}.jsonl")
        write_json(out / GALLERIES / f"{split}.json", {"split": split, "images": data.gallery(split),
                                                       "groups": data.groups(split)})
        files.append(f"{GALLERIES}/{split}.json")
    for stem, (split, src) in subset_files(data).items():
        atomic_write_text(out / f"{stem}.jsonl", jsonl_dump(r for r in data.records[split] if r["source"] == src))
        files.append(f"{stem}.jsonl")
    return files
