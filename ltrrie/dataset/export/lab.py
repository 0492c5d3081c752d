"""The JSON the DM2RM lab's training code (RelaX-Former) reads: DATASET/lab/.

- ``lab/{split}_{group}.json``: one JSON list per split and environment group (group = source: hm3d, mp3d, ...);
  every instruction appears twice, once per mode: ``instruction_id``
  (``{env}_target_{img}_to_dest_{img}_{serial}``), ``mode`` (``<target>`` or ``<destination>``), ``instruction``,
  ``gt_bbox_id`` (``["image_{env}_{img}", ...]``: every relevant image, the annotated one first), ``image_path``
  (the same images' paths, relative to DATASET), ``environment``, ``other`` (original split, source, sample and pair
  ids, and the target / destination boxes).
- ``lab/image_id_to_path.json``: ``image_{env}_{img}`` -> path, for every exported image.
- ``lab/galleries_{split}_{group}.json``: environment -> its images' ids (the retrieval gallery of a query).
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

from ltrrie.core.io import write_json
from ltrrie.dataset.export.dataset import DatasetRecords

MODES = (("<target>", "target"), ("<destination>", "receptacle"))
DIR = "lab"


def lab_image_id(image_id: str) -> str:
    return f"image_{image_id}"


def records_of(rec: dict, data: DatasetRecords) -> list[dict]:
    out = []
    for mode, side in MODES:
        s = rec[side]
        rel = [s["image_id"]] + [i for i in s["relevant_image_ids"] if i != s["image_id"]]
        out.append({
            "instruction_id": rec["instruction_id"], "mode": mode, "instruction": rec["instruction"],
            "gt_bbox_id": [lab_image_id(i) for i in rel], "image_path": [data.images[i].path for i in rel],
            "environment": rec["env_id"],
            "other": {
                "split": rec["split"], "source": rec["source"], "sample_id": rec["sample_id"],
                "pair_id": rec["pair_id"],
                "target": {k: rec["target"][k] for k in ("image_id", "bbox", "class", "instance_id")},
                "destination": {k: rec["receptacle"][k] for k in ("image_id", "bbox", "class", "instance_id")},
            },
        })
    return out


def write(data: DatasetRecords, out: Path) -> list[str]:
    files = []
    for split, recs in data.records.items():
        groups: dict[str, list[dict]] = defaultdict(list)
        for r in recs:
            groups[r["source"]].extend(records_of(r, data))
        for group, items in sorted(groups.items()):
            write_json(out / DIR / f"{split}_{group}.json", items, indent=None)
            files.append(f"{DIR}/{split}_{group}.json")
            gal: dict[str, list[str]] = defaultdict(list)
            for e in sorted(data.images.values(), key=lambda e: e.image_id):
                if e.split == split and e.source == group:
                    gal[e.env_id].append(lab_image_id(e.image_id))
            write_json(out / DIR / f"galleries_{split}_{group}.json", dict(sorted(gal.items())))
            files.append(f"{DIR}/galleries_{split}_{group}.json")
    write_json(out / DIR / "image_id_to_path.json",
               {lab_image_id(i): e.path for i, e in sorted(data.images.items())})
    files.append(f"{DIR}/image_id_to_path.json")
    return files
