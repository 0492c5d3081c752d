"""COCO detection JSON of the kept detections (``candidates.jsonl``): images (every view, file names relative to
the BUILD folder), categories (the vocabulary: targets then receptacles, ids 1..169 in ``ltrrie.vocab.classes()``
order, supercategory = role) and annotations (bbox [x, y, w, h] in pixels, area = box area, iscrowd 0).
Extra keys (env_id, view_id, instance_id, score, visible_fraction) ride along; pycocotools ignores them."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import read_jsonl, write_json
from ltrrie.core.records import Detection, View


def categories() -> list[dict]:
    from ltrrie import vocab

    return [{"id": c["index"] + 1, "name": c["name"], "supercategory": c["role"]} for c in vocab.classes()]


def build_coco(build, env_ids: Optional[list[str]] = None) -> dict:
    cats = categories()
    cat_id = {c["name"]: c["id"] for c in cats}
    images, annotations = [], []
    for env_id in env_ids if env_ids is not None else layout.env_ids(build):
        env = layout.env_dir(build, env_id)
        image_id = {}
        for v in read_jsonl(env / layout.VIEWS, View):
            image_id[v.view_id] = len(images) + 1
            images.append({"id": len(images) + 1, "file_name": f"{layout.SCENES}/{env_id}/{v.image}",
                           "width": v.width, "height": v.height, "env_id": env_id, "view_id": v.view_id})
        path = env / layout.CANDIDATES
        for lineno, d in enumerate(read_jsonl(path, Detection), 1):
            if d.class_ not in cat_id:
                raise InputError(path, f"class '{d.class_}' is not in the vocabulary", lineno)
            if d.view_id not in image_id:
                raise InputError(path, f"view '{d.view_id}' is not in {layout.VIEWS}", lineno)
            x0, y0, x1, y1 = d.bbox
            w, h = x1 - x0, y1 - y0
            annotations.append({
                "id": len(annotations) + 1, "image_id": image_id[d.view_id], "category_id": cat_id[d.class_],
                "bbox": [x0, y0, w, h], "area": w * h, "iscrowd": 0, "score": d.score,
                "instance_id": d.instance_id, "visible_fraction": d.visible_fraction,
            })
    return {"info": {"description": "ltrrie kept detections", "version": "1.0"}, "licenses": [],
            "images": images, "annotations": annotations, "categories": cats}


def export_coco(build, out, env_ids: Optional[list[str]] = None) -> dict:
    coco = build_coco(build, env_ids)
    write_json(Path(out), coco, indent=None)
    return {"out": str(out), "images": len(coco["images"]), "annotations": len(coco["annotations"]),
            "categories": len(coco["categories"])}
