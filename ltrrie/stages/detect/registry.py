"""Detectors by name: the built-in ones and third-party ones declared under the entry-point group
``ltrrie.detectors`` (``name = "package.module:DetectorClass"``). Nothing is imported until a detector is asked for,
so a missing optional extra (torch for owlv2) only matters to whoever uses that detector."""
from __future__ import annotations

from ltrrie.core.errors import LtrrieError
from ltrrie.core.plugins import Registry

ENTRY_POINT_GROUP = "ltrrie.detectors"

BUILTIN: dict[str, str] = {
    "semantic": "ltrrie.stages.detect.semantic:SemanticDetector",
    "owlv2": "ltrrie.stages.detect.owlv2:Owlv2Detector",
    "coco-json": "ltrrie.stages.detect.coco_json:CocoJsonDetector",
}


class UnknownDetector(LtrrieError):
    pass


_REGISTRY = Registry("detector", ENTRY_POINT_GROUP, BUILTIN, UnknownDetector)


def names() -> list[str]:
    """Every known detector name (built-in first wins on a clash), sorted."""
    return _REGISTRY.names()


def get(name: str):
    """The detector class called ``name``; an unknown name raises an error listing the known ones."""
    return _REGISTRY.get(name)


def create(name: str, options: dict | None = None):
    """An instance of detector ``name`` with its options validated."""
    from ltrrie.stages.detect.base import parse_options

    cls = get(name)
    model = getattr(cls, "Options", None)
    if model is None:
        return cls(**(options or {}))
    return cls(parse_options(model, options or {}, name))
