"""``ltrrie preview BUILD``: pictures to check the detection, filter and pairing stages by eye.

Writes ``BUILD/preview/index.html`` and, per environment, PNG contact sheets in ``BUILD/preview/<env>/``:
``kept_<k>.png`` (views with their kept boxes: targets orange, receptacles blue), ``dropped_<k>.png`` (views with
the dropped boxes, each labelled with its reason) and ``pairs_<k>.png`` (each pair side by side: target image with
the red target box on the left, receptacle image with the green receptacle box on the right).
"""
from __future__ import annotations

import collections
import html
from pathlib import Path
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core import layout
from ltrrie.core.io import atomic_write_bytes, atomic_write_text, read_jsonl
from ltrrie.core.records import Detection, DroppedDetection, Pair, View
from ltrrie.core.views import read_rgb

# BGR (opencv)
RED, GREEN, ORANGE, BLUE, MAGENTA, WHITE, BLACK = ((0, 0, 230), (0, 200, 0), (0, 140, 255), (230, 120, 0),
                                                  (200, 0, 200), (255, 255, 255), (0, 0, 0))
ROLE_COLOUR = {"target": ORANGE, "receptacle": BLUE}
CAPTION = 22


def _label(img: np.ndarray, text: str, x: int, y: int, colour) -> None:
    import cv2

    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
    x = int(min(max(0, x), max(0, img.shape[1] - tw - 2)))
    y = int(min(max(th + 3, y), img.shape[0] - base))
    cv2.rectangle(img, (x, y - th - 3), (x + tw + 2, y + base - 1), colour, -1)
    cv2.putText(img, text, (x + 1, y - 2), cv2.FONT_HERSHEY_SIMPLEX, 0.4, WHITE, 1, cv2.LINE_AA)


def draw_boxes(img: np.ndarray, boxes: list[tuple[list[float], str, tuple]], scale: float, thickness: int = 2):
    """Draw (bbox, label, colour) boxes onto a copy of ``img`` resized by ``scale``."""
    import cv2

    out = cv2.resize(img, (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale))),
                     interpolation=cv2.INTER_AREA)
    for bbox, text, colour in boxes:
        x0, y0, x1, y1 = (round(c * scale) for c in bbox)
        cv2.rectangle(out, (x0, y0), (max(x0, x1 - 1), max(y0, y1 - 1)), colour, thickness)
        if text:
            _label(out, text, x0, y0 - 1 if y0 > 14 else y1 + 13, colour)
    return out


def _tile(img: np.ndarray, caption: str, width: int, height: int) -> np.ndarray:
    import cv2

    tile = np.full((height + CAPTION, width, 3), 255, np.uint8)
    h, w = img.shape[:2]
    tile[:min(h, height), :min(w, width)] = img[:height, :width]
    cv2.putText(tile, caption[: max(20, width // 7)], (4, height + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, BLACK, 1,
                cv2.LINE_AA)
    return tile


def contact_sheet(tiles: list[np.ndarray], cols: int) -> np.ndarray:
    h = max(t.shape[0] for t in tiles)
    w = max(t.shape[1] for t in tiles)
    rows = (len(tiles) + cols - 1) // cols
    sheet = np.full((rows * (h + 4) + 4, cols * (w + 4) + 4, 3), 230, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        y, x = 4 + r * (h + 4), 4 + c * (w + 4)
        sheet[y:y + t.shape[0], x:x + t.shape[1]] = t
    return sheet


def _write_png(path: Path, img: np.ndarray) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", img)
    assert ok
    atomic_write_bytes(path, buf.tobytes())


def _sheets(tiles: list[np.ndarray], cols: int, per_sheet: int, out_dir: Path, stem: str) -> list[str]:
    names = []
    for k in range(0, len(tiles), per_sheet):
        name = f"{stem}_{k // per_sheet:02d}.png"
        _write_png(out_dir / name, contact_sheet(tiles[k:k + per_sheet], cols))
        names.append(name)
    return names


class PreviewOptions(BaseModel):
    """The options of ``ltrrie preview`` (its flags)."""

    model_config = ConfigDict(extra="forbid")
    max_views: Optional[int] = Field(None, ge=1, description="views shown per environment at most; unset: all")
    thumb_width: int = Field(320, ge=16, description="width of one picture in the sheets (pixels)")
    per_sheet: int = Field(12, ge=2, description="pictures per contact sheet")


def env_preview(build, env_id: str, out_dir: Path, opts: Optional[PreviewOptions] = None, **kwargs) -> dict:
    """One environment's sheets in ``out_dir``; ``kwargs``: PreviewOptions fields when ``opts`` is not given."""
    import cv2

    opts = opts or PreviewOptions(**kwargs)
    thumb_width, per_sheet, max_views = opts.thumb_width, opts.per_sheet, opts.max_views

    env = layout.env_dir(build, env_id)
    views = read_jsonl(env / layout.VIEWS, View)
    kept = read_jsonl(env / layout.CANDIDATES, Detection) if (env / layout.CANDIDATES).exists() else []
    dropped = read_jsonl(env / layout.DROPPED, DroppedDetection) if (env / layout.DROPPED).exists() else []
    pairs = read_jsonl(env / layout.PAIRS, Pair) if (env / layout.PAIRS).exists() else []
    kept_by, dropped_by = collections.defaultdict(list), collections.defaultdict(list)
    for d in kept:
        kept_by[d.view_id].append(d)
    for d in dropped:
        dropped_by[d.view_id].append(d)
    shown = views[:max_views] if max_views else views
    images: dict[str, np.ndarray] = {}

    def image(view: View) -> np.ndarray:
        if view.view_id not in images:
            images[view.view_id] = cv2.cvtColor(read_rgb(env / view.image), cv2.COLOR_RGB2BGR)
        return images[view.view_id]

    kept_tiles, dropped_tiles = [], []
    th = None
    for v in shown:
        scale = thumb_width / v.width
        th = round(v.height * scale)
        boxes = [(d.bbox, d.class_, ROLE_COLOUR[d.role]) for d in kept_by[v.view_id]]
        kept_tiles.append(_tile(draw_boxes(image(v), boxes, scale), f"{v.view_id}  kept {len(boxes)}", thumb_width, th))
        boxes = [(d.bbox, f"{d.class_}: {d.reason}", MAGENTA) for d in dropped_by[v.view_id]]
        dropped_tiles.append(_tile(draw_boxes(image(v), boxes, scale, 1), f"{v.view_id}  dropped {len(boxes)}",
                                   thumb_width, th))
    view_of = {v.view_id: v for v in views}
    pair_tiles = []
    for p in pairs:
        halves = []
        for side, colour in ((p.target, RED), (p.receptacle, GREEN)):
            v = view_of[side.view_id]
            scale = thumb_width / v.width
            halves.append(draw_boxes(image(v), [(side.bbox, side.class_, colour)], scale, 3))
        h = max(x.shape[0] for x in halves)
        both = np.full((h, 2 * thumb_width + 6, 3), 255, np.uint8)
        both[:halves[0].shape[0], :thumb_width] = halves[0][:, :thumb_width]
        both[:halves[1].shape[0], thumb_width + 6:] = halves[1][:, :thumb_width]
        pair_tiles.append(_tile(both, f"{p.pair_id}: {p.target.class_} -> {p.receptacle.class_}", both.shape[1], h))
    out_dir.mkdir(parents=True, exist_ok=True)
    sheets = {
        "kept": _sheets(kept_tiles, 4, per_sheet, out_dir, "kept") if kept_tiles else [],
        "dropped": _sheets(dropped_tiles, 4, per_sheet, out_dir, "dropped") if dropped_tiles else [],
        "pairs": _sheets(pair_tiles, 2, per_sheet // 2 or 1, out_dir, "pairs") if pair_tiles else [],
    }
    return {"env_id": env_id, "views": len(views), "shown": len(shown), "kept": len(kept), "dropped": len(dropped),
            "reasons": dict(sorted(collections.Counter(d.reason for d in dropped).items())), "pairs": len(pairs),
            "sheets": sheets, "dropped_details": [(d.view_id, d.class_, d.reason, d.detail) for d in dropped]}


def _html(results: list[dict]) -> str:
    e = html.escape
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>ltrrie preview</title><style>",
             "body{font-family:sans-serif;margin:1.5em;max-width:1400px} img{max-width:100%;border:1px solid #ccc}"
             " table{border-collapse:collapse;margin:.5em 0} td,th{border:1px solid #ccc;padding:2px 8px;"
             "font-size:13px;text-align:left} .k{color:#e08000} .r{color:#0070e0} details{margin:.5em 0}",
             "</style></head><body><h1>ltrrie preview</h1>",
             "<p>Kept boxes: <b class='k'>targets orange</b>, <b class='r'>receptacles blue</b>; dropped boxes in "
             "magenta with their reason; pairs: <b style='color:#e00000'>red target box</b> (left) and "
             "<b style='color:#00a000'>green receptacle box</b> (right).</p>",
             "<table><tr><th>environment</th><th>views</th><th>kept</th><th>dropped</th><th>reasons</th>"
             "<th>pairs</th></tr>"]
    for r in results:
        reasons = ", ".join(f"{k} {v}" for k, v in r["reasons"].items()) or "-"
        parts.append(f"<tr><td><a href='#{e(r['env_id'])}'>{e(r['env_id'])}</a></td><td>{r['views']}</td>"
                     f"<td>{r['kept']}</td><td>{r['dropped']}</td><td>{e(reasons)}</td><td>{r['pairs']}</td></tr>")
    parts.append("</table>")
    for r in results:
        env = e(r["env_id"])
        parts.append(f"<h2 id='{env}'>{env}</h2>")
        if r["shown"] < r["views"]:
            parts.append(f"<p>showing {r['shown']} of {r['views']} views</p>")
        for kind, title in (("pairs", "Pairs"), ("kept", "Views with kept boxes"), ("dropped", "Dropped boxes")):
            if r["sheets"][kind]:
                parts.append(f"<h3>{title}</h3>")
                parts.extend(f"<p><img src='{env}/{e(n)}' alt='{e(kind)} {env}'></p>" for n in r["sheets"][kind])
        if r["dropped_details"]:
            parts.append("<details><summary>dropped boxes: reasons and details</summary><table><tr><th>view</th>"
                         "<th>class</th><th>reason</th><th>detail</th></tr>")
            parts.extend(f"<tr><td>{e(v)}</td><td>{e(c)}</td><td>{e(rs)}</td><td>{e(d or '')}</td></tr>"
                         for v, c, rs, d in r["dropped_details"])
            parts.append("</table></details>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_preview(build, env_ids: Optional[list[str]] = None, out: Optional[Path] = None, **kwargs) -> Path:
    build = Path(build)
    out = Path(out) if out else build / "preview"
    results = [env_preview(build, env_id, out / env_id, **kwargs)
               for env_id in (env_ids if env_ids is not None else layout.env_ids(build))]
    return write_index(out, results)


def write_index(out: Path, results: list[dict]) -> Path:
    """``out/index.html`` over the environments' :func:`env_preview` results (in that order)."""
    index = Path(out) / "index.html"
    atomic_write_text(index, _html(results))
    return index
