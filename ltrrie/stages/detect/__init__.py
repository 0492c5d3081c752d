"""Detection stage: a detector plug-in (:data:`DETECTORS`) turns an environment's views into
``scenes/<env>/detections.jsonl``.

Built-in detectors: ``semantic`` (ground truth from instance images; the default when the scene has labels),
``owlv2`` (open vocabulary, needs the ``owlv2`` extra and local weights), ``coco-json`` (detections computed
elsewhere, e.g. Detic, read from a COCO results file), ``reverie-bboxes`` (REVERIE's boxes on the skybox views
of MP3D panoramas); more from the entry-point group ``ltrrie.detectors``
(``name = "package.module:DetectorClass"``). Nothing is imported until a detector is asked for, so a missing
optional extra (torch for owlv2) only matters to whoever uses that detector.
"""
from __future__ import annotations

import collections
from pathlib import Path
from typing import Any, Optional

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import read_json, read_jsonl, write_jsonl
from ltrrie.core.records import Detection, Scene, View
from ltrrie.core.plugins import Registry
from ltrrie.stages.detect.base import Detector, DetectorOptions, ViewData

__all__ = ["DETECTORS", "DetectOptions", "Detector", "DetectorOptions", "ViewData", "detect_env", "load_env_views",
           "resolve_detector_name"]

DETECTORS = Registry("detector", "ltrrie.detectors", {
    "semantic": "ltrrie.stages.detect.semantic:SemanticDetector",
    "owlv2": "ltrrie.stages.detect.owlv2:Owlv2Detector",
    "coco-json": "ltrrie.stages.detect.coco_json:CocoJsonDetector",
    "reverie-bboxes": "ltrrie.stages.detect.reverie_bboxes:ReverieBBoxesDetector",
})

CHUNK = 32  # views whose pixels are held at once


class DetectOptions(BaseModel):
    """The ``detect`` section of a build config (and the flags of ``ltrrie detect``)."""

    model_config = ConfigDict(extra="forbid")
    detector: str = Field("auto", description="detector name; auto = semantic where the scene has labels, else the "
                          "`unlabeled` one (a folder may mix labelled and unlabelled scenes)")
    options: dict[str, Any] = Field(default_factory=dict, description="the detector's own options")
    unlabeled: str = Field("owlv2", description="with detector auto: the detector of scenes without labels (owlv2, "
                           "coco-json, a plug-in); its boxes get 3D instances in the filter stage")
    unlabeled_options: Optional[dict[str, Any]] = Field(None, description="its options (default: `options`)")

    @model_validator(mode="after")
    def _check(self):
        if self.detector != "auto":
            DETECTORS.validate(self.detector, self.options)
        elif self.unlabeled_options is not None:
            DETECTORS.validate(self.unlabeled, self.unlabeled_options)
        return self

    def for_scene(self, name: str) -> tuple[str, dict]:
        """(detector, its options) once ``auto`` is resolved to ``name`` for a scene."""
        if self.detector == "auto" and name != "semantic" and self.unlabeled_options is not None:
            return name, self.unlabeled_options
        return name, self.options


def load_env_views(build, env_id: str) -> tuple[Scene, list[ViewData], Path]:
    env = layout.env_dir(build, env_id)
    scene = read_json(env / layout.SCENE_JSON, Scene)
    views_path = env / layout.VIEWS
    if not views_path.exists():
        raise InputError(views_path, "no views: run `ltrrie render` first")
    views = [ViewData(v, env) for v in read_jsonl(views_path, View)]
    return scene, views, env


def resolve_detector_name(name: str, scene: Scene, views: list[ViewData], unlabeled: str = "owlv2") -> str:
    if name != "auto":
        return name
    from ltrrie.stages.detect.semantic import scene_has_labels

    return "semantic" if scene_has_labels(scene, [v.record for v in views]) else unlabeled


def run_detector(detector, views: list[ViewData], scene: Scene) -> list[Detection]:
    out: list[Detection] = []
    for i in range(0, len(views), CHUNK):
        chunk = views[i:i + CHUNK]
        out.extend(detector.detect(chunk, scene))
        for v in chunk:
            v.drop_pixels()
    return out


def detect_env(build, env_id: str, opts: Optional[DetectOptions] = None, seed: int = 0,
               detector: Optional[Detector] = None) -> dict:
    """Run the detector over one environment's views and write ``detections.jsonl``; returns a summary."""
    from ltrrie.core.errors import LtrrieError

    opts = opts or DetectOptions()
    scene, views, env = load_env_views(build, env_id)
    name, options = opts.for_scene(resolve_detector_name(opts.detector, scene, views, opts.unlabeled))
    why = _why_not_semantic(scene, views) if opts.detector == "auto" and name != "semantic" else None
    try:
        if detector is None or getattr(detector, "name", None) != name:
            detector = DETECTORS.create(name, options)
        detections = run_detector(detector, views, scene)
    except LtrrieError as e:  # e.g. owlv2's extra or weights missing: say why auto took it
        if why:
            e.args = (f"{e}; {why}",)
        raise
    for d in detections:
        d.env_id = d.env_id or env_id
    write_jsonl(env / layout.DETECTIONS, detections)
    summary = {
        "env_id": env_id, "detector": name, "views": len(views), "detections": len(detections),
        "by_role": dict(sorted(collections.Counter(d.role for d in detections).items())),
        "visible_method": dict(sorted(collections.Counter(d.visible_method or "unknown" for d in detections).items())),
    }
    note = "; ".join(n for n in (why, getattr(detector, "note", None)) if n)
    if note:
        summary["note"] = note
    return summary


def _why_not_semantic(scene: Scene, views: list[ViewData]) -> Optional[str]:
    """Why ``auto`` took the unlabelled detector for a scene with labels: views without instance images."""
    if not any(o.role for o in scene.objects):
        return None
    without = [v.record for v in views if not v.record.instances]
    renderers = ", ".join(sorted({v.renderer or "?" for v in without}))
    return (f"detector auto took it although the scene has labels: semantic needs instance images, and "
            f"{len(without)} of {len(views)} views have none (rendered by {renderers}; the raycast renderer "
            f"writes them)")
