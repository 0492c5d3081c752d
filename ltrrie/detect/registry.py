"""Detectors by name: the built-in ones and third-party ones declared under the entry-point group
``ltrrie.detectors`` (``name = "package.module:DetectorClass"``). Nothing is imported until a detector is asked for,
so a missing optional extra (torch for owlv2) only matters to whoever uses that detector."""
from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from ..errors import LtrrieError

ENTRY_POINT_GROUP = "ltrrie.detectors"

BUILTIN: dict[str, str] = {
    "semantic": "ltrrie.detect.semantic:SemanticDetector",
    "owlv2": "ltrrie.detect.owlv2:Owlv2Detector",
    "coco-json": "ltrrie.detect.coco_json:CocoJsonDetector",
}


class UnknownDetector(LtrrieError):
    pass


def _entry_points() -> dict:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def names() -> list[str]:
    """Every known detector name (built-in first wins on a clash), sorted."""
    return sorted(set(BUILTIN) | set(_entry_points()))


def get(name: str):
    """The detector class called ``name``; an unknown name raises an error listing the known ones."""
    if name in BUILTIN:
        mod, attr = BUILTIN[name].split(":")
        return getattr(importlib.import_module(mod), attr)
    eps = _entry_points()
    if name in eps:
        try:
            return eps[name].load()
        except Exception as e:
            raise LtrrieError(f"detector '{name}' (entry point {eps[name].value}) failed to load: {e}") from e
    raise UnknownDetector(f"unknown detector '{name}'; known detectors: {', '.join(names())}")


def create(name: str, options: dict | None = None):
    """An instance of detector ``name`` with its options validated."""
    from .base import parse_options

    cls = get(name)
    model = getattr(cls, "Options", None)
    if model is None:
        return cls(**(options or {}))
    return cls(parse_options(model, options or {}, name))
