"""Small made-up builds (JPEG views with boxes + pairs.jsonl) for tests, the benchmark and trying the site."""
from __future__ import annotations

import json
import random
from pathlib import Path

import cv2
import numpy as np

TARGETS = ["cup", "book", "bottle", "pillow", "vase", "box", "towel", "banana"]
RECEPTACLES = ["table", "shelf", "bed", "sofa", "cabinet", "counter", "desk", "nightstand"]


def _view(path: Path, rng: random.Random, w: int, h: int, classes: list[str]) -> list[dict]:
    img = np.zeros((h, w, 3), np.uint8)
    top = np.array([rng.randrange(120, 230) for _ in range(3)], np.float32)
    bottom = top * 0.55
    t = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    img[:] = (top * (1 - t) + bottom * t).astype(np.uint8)
    boxes = []
    for cls in classes:
        bw, bh = rng.randrange(w // 8, w // 3), rng.randrange(h // 8, h // 3)
        x0, y0 = rng.randrange(0, w - bw), rng.randrange(0, h - bh)
        colour = tuple(rng.randrange(30, 255) for _ in range(3))
        cv2.rectangle(img, (x0, y0), (x0 + bw - 1, y0 + bh - 1), colour, -1)
        cv2.putText(img, cls, (x0 + 3, y0 + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        boxes.append({"bbox": [x0, y0, x0 + bw, y0 + bh], "class": cls, "instance_id": rng.randrange(1, 10_000)})
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    return boxes


def make_build(folder, n_pairs: int = 10, width: int = 320, height: int = 240, seed: int = 0,
               n_views: int | None = None, candidates: int = 3, pairs_name: str = "pairs.jsonl",
               prefix: str = "p") -> Path:
    """Write ``folder/pairs.jsonl`` and its images (paths relative to folder); returns the pairs file."""
    folder = Path(folder)
    rng = random.Random(seed)
    n_views = n_views or max(2, min(n_pairs, 24))
    views = []
    for i in range(n_views):
        env = f"env{i % 3}"
        rel = f"scenes/{env}/images/v{i:04d}.jpg"
        classes = [rng.choice(TARGETS), rng.choice(RECEPTACLES)] + [rng.choice(TARGETS + ["window", "picture"])
                                                                    for _ in range(candidates)]
        boxes = _view(folder / rel, rng, width, height, classes)
        views.append((env, f"{env}_v{i:04d}", rel, boxes))
    lines = []
    for k in range(n_pairs):
        env, tv, trel, tboxes = views[(2 * k) % n_views]
        _, rv, rrel, rboxes = views[(2 * k + 1) % n_views]

        def side(view_id, rel, boxes, idx):
            main = boxes[idx]
            return {"view_id": view_id, "image": rel, "bbox": main["bbox"], "class": main["class"],
                    "instance_id": main["instance_id"], "width": width, "height": height,
                    "candidates": [{"bbox": b["bbox"], "class": b["class"], "role": None,
                                    "instance_id": b["instance_id"]} for j, b in enumerate(boxes) if j != idx]}

        lines.append({"pair_id": f"{prefix}{k:05d}", "env_id": env, "source": "generic",
                      "target": side(tv, trel, tboxes, 0), "receptacle": side(rv, rrel, rboxes, 1)})
    out = folder / pairs_name
    out.write_text("".join(json.dumps(x) + "\n" for x in lines), encoding="utf-8")
    return out
