"""``reverie-bboxes``: REVERIE's object boxes on the simulator's discretized views (``skybox`` renderer views).

``file`` is REVERIE's ``BBoxes.json`` (``{"<scan>_<viewpoint>": {"<objId>": {"name", "visible_pos", "bbox2d"}}}``),
one of the v1 release's per-viewpoint files ``<scan>_<viewpoint>.json`` (``{"<viewpoint>": {"<objId>": {...}}}``),
or a folder of either. ``bbox2d[n]`` is ``[x, y, w, h]`` (top-left corner, pixels of the 640 x 480 view) in view
``visible_pos[n]`` (0..35); ``objId`` is the ``.house`` object index, so the instance id is ``objId + 1`` (ltrrie's
MP3D ids) and the class is that object's vocabulary class (its ``.house`` category), else ``name`` through the
vocabulary. Boxes are ``[x, y, x + w, y + h]`` clipped to the image; ``truncated`` when a box touches the border
(REVERIE's boxes are cut at the image edge). A view needs ``view_index`` and the simulator's camera (a view of another
size with the same field of view gets its boxes scaled); objects whose class is not in the vocabulary, and boxes of
views that were not rendered, are counted in the stage summary (``note``).
"""
from __future__ import annotations

import collections
import json
import math
from pathlib import Path
from typing import Optional

from pydantic import Field

from ltrrie.core.errors import InputError
from ltrrie.core.io import json_error
from ltrrie.core.options import PATH
from ltrrie.core.records import Detection, Scene
from ltrrie.sources.formats import skybox as sb
from ltrrie.stages.detect.base import Detector, DetectorOptions, ViewData


class ReverieOptions(DetectorOptions):
    file: str = Field(json_schema_extra=PATH, description="REVERIE's BBoxes.json, a v1 <scan>_<viewpoint>.json, or a folder of them")


def _load_json(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise InputError(path, f"not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise InputError(path, json_error(e), e.lineno) from None


def _boxes(path: Path, key: str, oid: str, e) -> list:
    """[(view index, (x, y, w, h))] of one object entry; InputError naming the file, viewpoint and object."""
    what = f"{key}, object {oid}"
    if not isinstance(e, dict):
        raise InputError(path, f"{what}: {type(e).__name__}, expected an object with visible_pos and bbox2d")
    pos, boxes = e.get("visible_pos", []), e.get("bbox2d", [])
    if not isinstance(pos, list) or not isinstance(boxes, list) or len(pos) != len(boxes):
        raise InputError(path, f"{what}: visible_pos and bbox2d must be lists of one length "
                               f"({len(pos) if isinstance(pos, list) else pos!r} vs "
                               f"{len(boxes) if isinstance(boxes, list) else boxes!r})")
    out = []
    for k, b in zip(pos, boxes):
        if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k < sb.VIEW_COUNT:
            raise InputError(path, f"{what}: view index {k!r} outside 0..{sb.VIEW_COUNT - 1}")
        if not (isinstance(b, list) and len(b) == 4 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                              and math.isfinite(v) for v in b)):
            raise InputError(path, f"{what}: box {b!r} is not [x, y, w, h]")
        if b[2] < 0 or b[3] < 0:
            raise InputError(path, f"{what}: box {b!r} has a negative size")
        out.append((k, tuple(float(v) for v in b)))
    return out


def read_reverie_boxes(path) -> dict:
    """``{(scan, viewpoint): {objId: (name, [(view index, (x, y, w, h))])}}`` of a BBoxes.json, a v1 file or a
    folder of them."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    files = sorted(path.glob("*.json")) if path.is_dir() else [path]
    if not files:
        raise InputError(path, "no .json files in the folder")
    out: dict = {}
    for f in files:
        data = _load_json(f)
        if not isinstance(data, dict):
            raise InputError(f, f"a REVERIE box file is a JSON object keyed by <scan>_<viewpoint> (or, in the v1 "
                                f"per-viewpoint files, by <viewpoint>), this one is a {type(data).__name__}")
        for key, objs in data.items():
            if "_" in key:
                scan, vp = key.split("_", 1)
            else:  # v1: <scan>_<viewpoint>.json holding {"<viewpoint>": {...}}
                scan, _, stem_vp = f.stem.partition("_")
                if not stem_vp or stem_vp != key:
                    raise InputError(f, f"key {key!r}: a key without <scan>_ must be the viewpoint of a file named "
                                        f"<scan>_<viewpoint>.json")
                vp = key
            if not isinstance(objs, dict):
                raise InputError(f, f"{key}: {type(objs).__name__}, expected an object keyed by objId")
            entry = out.setdefault((scan, vp), {})
            for oid, e in objs.items():
                try:
                    obj_id = int(oid)
                except ValueError:
                    raise InputError(f, f"{key}: object id {oid!r} is not a number") from None
                name = e.get("name") if isinstance(e, dict) else None
                entry[obj_id] = (str(name) if name is not None else None, _boxes(f, key, oid, e))
    return out


class ReverieBBoxesDetector(Detector):
    name = "reverie-bboxes"
    Options = ReverieOptions

    def setup(self) -> None:
        self._boxes: Optional[dict] = None
        self.unmapped: collections.Counter = collections.Counter()  # names without a class -> boxes skipped
        # boxes per (viewpoint, view index) of views not in a chunk, and the views seen: the stage hands the views
        # over in chunks, which may split a panorama's views
        self._absent: collections.Counter = collections.Counter()
        self._rendered: set = set()

    @property
    def not_rendered(self) -> int:
        """Boxes of views this build did not render (in no chunk so far)."""
        return sum(n for key, n in self._absent.items() if key not in self._rendered)

    @property
    def note(self) -> Optional[str]:
        parts = []
        if self.unmapped:
            parts.append("objects with no vocabulary class skipped: " + ", ".join(
                f"{c} ({n})" for c, n in sorted(self.unmapped.items())))
        if self.not_rendered:
            parts.append(f"{self.not_rendered} boxes are in views that were not rendered")
        return "; ".join(parts) or None

    def boxes(self) -> dict:
        if self._boxes is None:
            self._boxes = read_reverie_boxes(self.options.file)
        return self._boxes

    def detect(self, views: list[ViewData], scene: Scene) -> list[Detection]:
        from ltrrie import vocab

        scan = scene.scene_id
        objects = {o.instance_id: o for o in scene.objects}
        out: list[Detection] = []
        by_vp = collections.defaultdict(list)
        for v in views:
            by_vp[v.record.viewpoint_id].append(v)
        for vp, vp_views in sorted(by_vp.items()):
            entries = self.boxes().get((scan, vp))
            if not entries:
                continue
            by_index = {}
            for v in vp_views:
                if v.record.view_index is None:
                    raise InputError(v.env_dir / "views.jsonl", f"view {v.view_id} has no view_index: REVERIE's "
                                     f"boxes are for the simulator's 36 views (ltrrie render --backend skybox)")
                by_index[v.record.view_index] = (v, _scale(v))
                self._rendered.add((vp, v.record.view_index))
            for obj_id, (name, boxes) in sorted(entries.items()):
                obj = objects.get(obj_id + 1)
                cls, role = (obj.class_, obj.role) if obj is not None and obj.class_ else vocab.lookup(name or "")
                for k, (x, y, w, h) in boxes:
                    if k not in by_index:
                        self._absent[(vp, k)] += 1
                        continue
                    if cls is None or role is None:
                        self.unmapped[(obj.raw_category if obj is not None else name) or f"objId {obj_id}"] += 1
                        continue
                    view, s = by_index[k]
                    W, H = view.size
                    x0, y0 = max(0.0, x * s), max(0.0, y * s)
                    x1, y1 = min(float(W), (x + w) * s), min(float(H), (y + h) * s)
                    if x1 <= x0 or y1 <= y0:
                        continue
                    out.append(Detection(
                        view_id=view.view_id, env_id=scene.env_id, class_=cls, role=role, bbox=[x0, y0, x1, y1],
                        score=1.0, instance_id=obj_id + 1, detector=self.name,
                        area_px=int(round((x1 - x0) * (y1 - y0))),
                        truncated=bool(x0 <= 0 or y0 <= 0 or x1 >= W or y1 >= H)))
        return out


def _scale(view: ViewData) -> float:
    """Pixels of this view per pixel of the simulator's 640 x 480 view (the same field of view is required)."""
    r = view.record
    K = sb.view_intrinsics()
    s = r.width / K["width"]
    i = r.intrinsics
    want = (K["height"] * s, K["fx"] * s, K["fy"] * s, K["cx"] * s, K["cy"] * s)
    have = (r.height, i.fx, i.fy, i.cx, i.cy)
    if any(abs(a - b) > 1e-3 * max(1.0, abs(a)) for a, b in zip(want, have)):
        raise InputError(view.env_dir / "views.jsonl", f"view {view.view_id}: REVERIE's boxes are for the simulator's "
                         f"640x480 views with a vertical field of view of 60 degrees; this view is {r.width}x{r.height}"
                         f" with fx {i.fx:.2f}")
    return s
