"""What every detector sees and returns.

A detector is a class with a ``name``, an ``Options`` pydantic model (its ``--options key=value`` settings) and
``detect(views, scene) -> list[Detection]``. ``views`` are :class:`ViewData`: the View record, the environment
folder, and the image / depth / instance arrays loaded on first use (a detector that needs only instance ids never
decodes a JPEG).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict

from ltrrie.core.errors import InputError, LtrrieError
from ltrrie.core.frames import DEPTH_SCALE_MM
from ltrrie.core.plugins import validate_options
from ltrrie.core.records import Detection, Scene, View


def read_image(path: Path, flags: int) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), flags)
    if img is None:
        raise InputError(path, "image missing or unreadable")
    return img


@dataclass
class ViewData:
    """A view record plus its pixels, read from the environment folder on first access and kept."""

    record: View
    env_dir: Path
    _cache: dict = field(default_factory=dict, repr=False)

    def path(self, rel: Optional[str]) -> Optional[Path]:
        return None if rel is None else self.env_dir / rel

    @property
    def view_id(self) -> str:
        return self.record.view_id

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.record.width), int(self.record.height)

    def _load(self, key: str, loader):
        if key not in self._cache:
            self._cache[key] = loader()
        return self._cache[key]

    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8, RGB order."""
        import cv2

        return self._load("rgb", lambda: cv2.cvtColor(read_image(self.env_dir / self.record.image, cv2.IMREAD_COLOR),
                                                      cv2.COLOR_BGR2RGB))

    def depth_m(self) -> Optional[np.ndarray]:
        """(H, W) float32 metres along the optical axis, 0 = no hit; None when the view has no depth image."""
        import cv2

        if self.record.depth is None:
            return None
        return self._load("depth", lambda: read_image(self.env_dir / self.record.depth, cv2.IMREAD_UNCHANGED)
                          .astype(np.float32) / DEPTH_SCALE_MM)

    def instances(self) -> Optional[np.ndarray]:
        """(H, W) instance ids (uint16 PNG; 0 = none); None when the view has no instance image."""
        import cv2

        if self.record.instances is None:
            return None

        def load():
            p = self.env_dir / self.record.instances
            ids = read_image(p, cv2.IMREAD_UNCHANGED)
            if ids.ndim != 2:
                raise InputError(p, f"instance image must be single-channel uint16, got shape {ids.shape}")
            return ids

        return self._load("instances", load)

    def drop_pixels(self) -> None:
        self._cache.clear()


class DetectorOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Detector:
    """Base class of the detector plug-ins (third-party ones may subclass it or only follow its shape)."""

    name: ClassVar[str] = "?"
    Options: ClassVar[type[DetectorOptions]] = DetectorOptions

    def __init__(self, options: Optional[DetectorOptions] = None, **kwargs):
        self.options = options if options is not None else validate_options(self.Options, kwargs,
                                                                             f"detector '{self.name}'")

    def detect(self, views: list[ViewData], scene: Scene) -> list[Detection]:  # pragma: no cover - interface
        raise NotImplementedError


def parse_key_values(pairs: list[str] | None) -> dict:
    """``["a=1", "b=x"]`` -> ``{"a": "1", "b": "x"}``; pydantic converts the strings to the option types.
    A value in JSON form (``classes=["cup","book"]``) is decoded first."""
    import json

    out: dict = {}
    for item in pairs or []:
        if "=" not in item:
            raise LtrrieError(f"--options expects key=value, got '{item}'")
        k, v = item.split("=", 1)
        try:
            v = json.loads(v) if v[:1] in "[{\"" else v
        except json.JSONDecodeError:
            pass
        out[k.strip()] = v
    return out
