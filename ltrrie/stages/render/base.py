"""What every renderer backend returns.

A backend is a class with a ``name``, built once per environment from a LoadedScene (``Backend(loaded, **kw)``) and
then asked for views: ``render(intrinsics: dict, camera_to_world: (4, 4)) -> RenderResult``. Conventions (camera
frame, pixel centres, depth = z along the optical axis) are those of :mod:`ltrrie.core.frames`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class RenderResult:
    rgb: np.ndarray  # (H, W, 3) uint8, sRGB; black where nothing was hit
    depth: np.ndarray  # (H, W) float32 metres, z along the optical axis; 0 where nothing was hit
    instances: Optional[np.ndarray]  # (H, W) int32 instance ids, 0 = none / no hit; None when not rendered
    no_hit_pixels: int


class Backend:
    name = "?"
    renders_instances = False

    def render(self, intrinsics: dict, camera_to_world) -> RenderResult:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
