"""What every renderer backend returns.

A backend is a class with a ``name`` and an ``Options`` pydantic model (its own settings, ``render.options`` of a
build config), built once per environment from a LoadedScene (``Backend(loaded, options)``, or
``Backend(loaded, **settings)``; a backend builds what it needs in :meth:`Backend.setup`, which runs once its
options are validated) and then asked for views: ``render(intrinsics: dict, camera_to_world: (4, 4)) -> RenderResult``. Conventions (camera
frame, pixel centres, depth = z along the optical axis) are those of :mod:`ltrrie.core.frames`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict

from ltrrie.core.plugins import validate_options


@dataclass
class RenderResult:
    rgb: np.ndarray  # (H, W, 3) uint8, sRGB; black where nothing was hit
    depth: np.ndarray  # (H, W) float32 metres, z along the optical axis; 0 where nothing was hit
    instances: Optional[np.ndarray]  # (H, W) int32 instance ids, 0 = none / no hit; None when not rendered
    no_hit_pixels: int


class BackendOptions(BaseModel):
    """A renderer's own settings (none here); a backend's ``Options`` subclasses it."""

    model_config = ConfigDict(extra="forbid")


class Backend:
    name = "?"
    renders_instances = False
    Options: type[BackendOptions] = BackendOptions

    def __init__(self, loaded, options: Optional[BackendOptions] = None, **settings):
        self.loaded = loaded
        self.options = options if options is not None else validate_options(self.Options, settings,
                                                                             f"renderer '{self.name}'")
        self.setup()

    def setup(self) -> None:
        """What the backend builds once per environment (``self.loaded``, ``self.options`` are set); none here."""

    def render(self, intrinsics: dict, camera_to_world) -> RenderResult:  # pragma: no cover - interface
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
