"""``coco-json``: detections computed elsewhere (e.g. Detic, the paper's detector) read from a COCO results file.

Inputs:
``results``  a COCO results list (``[{"image_id", "category_id", "bbox": [x, y, w, h], "score"}, ...]``) or a whole
             COCO dataset dict (its ``annotations`` are the results; it may carry ``images`` and ``categories``).
``images``   a COCO file with ``images`` (id, file_name) and ``categories`` (id, name), when ``results`` has none.
``mapping``  optional JSON ``{file_name: view_id}``; without it an image's file name is matched to a view by its
             path relative to the BUILD folder (``scenes/<env>/images/x.jpg``; an absolute path inside BUILD, or
             any path with a ``scenes/<env>/`` part, counts as that path): such a name matches only that
             environment's views (by the rest of the path, else its base name or stem within that environment),
             never another's of the same view id (robot logs name their frames ``frame00000`` in each). A file
             name that names no environment is matched, in each environment, by its path relative to the
             environment folder (``images/x.jpg``), then by its base name, then by its stem being a view id: in a
             build whose environments share view names, name the images by their path under BUILD.
A result's category name goes through the vocabulary aliases (``ltrrie.vocab.lookup``); names with no class are
skipped and counted in the stage summary's note, as are the result images that match no view of the environment
and its views without a result; when none matches, the note says how names are matched.
"""
from __future__ import annotations

import collections
from pathlib import Path, PurePosixPath
from typing import Optional

from pydantic import Field

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import read_json
from ltrrie.core.options import PATH
from ltrrie.core.records import Detection, Scene
from ltrrie.stages.detect.base import Detector, DetectorOptions, ViewData


class CocoJsonOptions(DetectorOptions):
    results: str = Field(json_schema_extra=PATH, description="COCO results file (list) or COCO dataset file (dict)")
    images: Optional[str] = Field(None, json_schema_extra=PATH, description="COCO file with the images and categories of the results")
    mapping: Optional[str] = Field(None, json_schema_extra=PATH, description="JSON object: image file name -> view id")
    min_score: float = Field(0.0, ge=0, le=1)


MATCHING = ("a result image's file name matches a view by its path under BUILD (scenes/<env>/images/<view>.jpg: "
            "that environment's views only) or under the environment folder (images/<view>.jpg), then by its base "
            "name, then by its stem being a view id (names without scenes/<env>/ are looked up in each "
            "environment); or give mapping=FILE (JSON: file name -> view id)")


def _view_keys(image: str, view_id: str) -> set[str]:
    rel = PurePosixPath(image)
    return {str(rel), rel.name, view_id}


def _build_of(env_dir: Path, env_id: str) -> Path:
    """The BUILD folder of an environment folder: ``BUILD/scenes/<env>/``, or the private copy a stage runs in,
    ``BUILD/.work/<env>.<nonce>/scenes/<env>/``."""
    root = env_dir.parent.parent
    if root.parent.name == layout.WORK_DIR and root.name.startswith(f"{env_id}."):
        return root.parent.parent
    return root


class CocoJsonDetector(Detector):
    name = "coco-json"
    Options = CocoJsonOptions

    def setup(self) -> None:
        self._by_file: Optional[dict] = None
        self.unmapped: collections.Counter = collections.Counter()  # category name -> results skipped, so far
        self.matched: Optional[str] = None  # what the last environment's views matched, for the note
        self._names_of: Optional[tuple] = None  # (environment folder, its _names)

    @property
    def note(self) -> Optional[str]:
        parts = [self.matched] if self.matched else []
        if self.unmapped:
            parts.append("categories with no vocabulary class skipped: " + ", ".join(
                f"{c} ({n})" for c, n in sorted(self.unmapped.items())))
        return "; ".join(parts) or None

    def _matching(self, matched: dict, views: list[ViewData]) -> str:
        """How many result images matched this environment's views, and how many views got no result."""
        by_file, results = self._by_file or {}, self.options.results
        if not matched:
            first_file = next(iter(sorted(by_file)), None)
            first_view = views[0].record.image if views else None
            return (f"no result image of {results} matches a view of this environment ({len(by_file)} images, e.g. "
                    f"{first_file!r}; {len(views)} views, e.g. {first_view!r}): {MATCHING}")
        seen = {v.view_id for v in matched.values()}
        return (f"{len(matched)} of the {len(by_file)} result images of {results} matched views "
                f"({len(by_file) - len(matched)} did not: another environment's or none), {len(views) - len(seen)} "
                f"of {len(views)} views without a result image")

    def _index(self) -> dict:
        """file name -> list of (category name, bbox xywh, score); read once."""
        if self._by_file is not None:
            return self._by_file
        o = self.options
        data = read_json(o.results)
        meta = data if isinstance(data, dict) else {}
        results = data.get("annotations", []) if isinstance(data, dict) else data
        if o.images:
            meta = {**read_json(o.images), **{k: v for k, v in meta.items() if k in ("images", "categories") and v}}
        if not meta.get("images") or not meta.get("categories"):
            raise InputError(o.images or o.results, "need 'images' and 'categories' (pass images=COCO_FILE)")
        files = {im["id"]: im["file_name"] for im in meta["images"]}
        cats = {c["id"]: c["name"] for c in meta["categories"]}
        by_file: dict = collections.defaultdict(list)
        for k, r in enumerate(results):
            try:
                fname = files[r["image_id"]]
                cat = r.get("category_name") or cats[r["category_id"]]
                by_file[fname].append((cat, [float(x) for x in r["bbox"]], float(r.get("score", 1.0))))
            except (KeyError, TypeError, ValueError) as e:
                raise InputError(o.results, f"result {k}: bad or unknown field ({e})") from None
        self._by_file = dict(by_file)
        self._mapping = {str(k): v for k, v in read_json(o.mapping).items()} if o.mapping else None
        return self._by_file

    @staticmethod
    def _named_env(fname: str, roots: list[Path]) -> tuple[Optional[str], PurePosixPath]:
        """(the environment a result file name names, the rest of its path) or (None, the path as given): a path
        under BUILD ``scenes/<env>/...`` (an absolute one inside BUILD or the stage's private copy of it: made
        relative first), or any path with a ``scenes/<env>/`` part (the last one)."""
        p = PurePosixPath(fname.replace("\\", "/"))
        if p.is_absolute():
            for root in roots:
                try:
                    p = PurePosixPath(Path(str(p)).resolve().relative_to(root.resolve()).as_posix())
                    break
                except (ValueError, OSError):
                    continue
        parts = [x for x in p.parts if x not in (".", "")]
        for i in range(len(parts) - 3, -1, -1):
            if parts[i] == layout.SCENES:
                return parts[i + 1], PurePosixPath(*parts[i + 2:])
        return None, PurePosixPath(*parts) if parts else p

    def _match(self, views: list[ViewData], env_id: str) -> dict[str, ViewData]:
        """file name of the results -> view of this environment."""
        by_file = self._index()
        if self._mapping is not None:
            ids = {v.view_id: v for v in views}
            return {f: ids[self._mapping[f]] for f in by_file if self._mapping.get(f) in ids}
        if not views:
            return {}
        keys: dict[str, list[ViewData]] = collections.defaultdict(list)
        for v in views:
            for key in _view_keys(v.record.image, v.view_id):
                keys[key].append(v)
        out = {}
        for f, (named, p) in self._names(Path(views[0].env_dir), env_id).items():
            if named is not None and named != env_id:  # another environment's image, whatever its base name
                continue
            for key in (str(p), p.name, p.stem):
                if len(keys.get(key, [])) == 1:
                    out[f] = keys[key][0]
                    break
        return out

    def _names(self, env_dir: Path, env_id: str) -> dict[str, tuple[Optional[str], PurePosixPath]]:
        """result file name -> (the environment it names, the rest of its path): :meth:`_named_env` of each, once
        per environment folder (absolute paths are made relative to its BUILD or the stage's private copy)."""
        if self._names_of is None or self._names_of[0] != env_dir:
            build = _build_of(env_dir, env_id)
            roots = [build] + ([env_dir.parent.parent] if env_dir.parent.parent != build else [])
            self._names_of = (env_dir, {f: self._named_env(f, roots) for f in self._by_file or {}})
        return self._names_of[1]

    def detect(self, views: list[ViewData], scene: Scene) -> list[Detection]:
        from ltrrie import vocab

        out: list[Detection] = []
        by_file = self._index()
        matched = self._match(views, scene.env_id)
        self.matched = self._matching(matched, views)
        for fname, view in sorted(matched.items(), key=lambda x: x[1].view_id):
            W, H = view.size
            for cat, (x, y, w, h), score in by_file[fname]:
                if score < self.options.min_score:
                    continue
                cls, role = vocab.lookup(cat)
                if cls is None:
                    self.unmapped[cat] += 1
                    continue
                x0, y0 = max(0.0, x), max(0.0, y)
                x1, y1 = min(float(W), x + w), min(float(H), y + h)
                if x1 <= x0 or y1 <= y0:
                    continue
                out.append(Detection(view_id=view.view_id, env_id=scene.env_id, class_=cls, role=role,
                                     bbox=[x0, y0, x1, y1], score=score, detector=self.name))
        return out
