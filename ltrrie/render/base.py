"""What every renderer backend returns, and the camera rays they share.

A backend is a class with a ``name``, built once per environment from a LoadedScene (``Backend(loaded, **kw)``) and
then asked for views: ``render(intrinsics: dict, camera_to_world: (4, 4)) -> RenderResult``. Conventions (camera
frame, pixel centres, depth = z along the optical axis) are those of :mod:`ltrrie.geometry.frames`.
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


class PixelDirections:
    """Camera-frame directions through every pixel centre, scaled so their z component is 1 (a ray's hit distance
    is then the depth itself), cached per intrinsics; world directions are one (N, 3) x (3, 3) product per view."""

    def __init__(self):
        self._key = None
        self._d = None

    def camera(self, intr: dict) -> np.ndarray:
        key = (int(intr["width"]), int(intr["height"]), float(intr["fx"]), float(intr["fy"]), float(intr["cx"]),
               float(intr["cy"]))
        if key != self._key:
            W, H, fx, fy, cx, cy = key
            u, v = np.meshgrid(np.arange(W, dtype=np.float64) + 0.5, np.arange(H, dtype=np.float64) + 0.5)
            d = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
            self._key, self._d = key, d.astype(np.float32)
        return self._d

    def rays(self, intr: dict, camera_to_world, out: Optional[np.ndarray] = None) -> np.ndarray:
        """(H*W, 6) float32 rays (origin, direction with camera-z 1), written into ``out`` when given: one threaded
        cv2.transform with a 6x4 affine matrix (rows 0-2: the origin, rows 3-5: the rotation)."""
        import cv2

        d = self.camera(intr)
        T = np.asarray(camera_to_world, dtype=np.float64)
        M = np.zeros((6, 4), np.float64)
        M[:3, 3] = T[:3, 3]
        M[3:, :3] = T[:3, :3]
        if out is None or out.shape != (len(d), 6):
            out = np.empty((len(d), 6), dtype=np.float32)
        cv2.transform(d.reshape(-1, 1, 3), M, dst=out.reshape(-1, 1, 6))
        return out
