"""The filament backend (open3d OffscreenRenderer, headless on mesa's software Vulkan) against the raycast one.

Both tests share one process-wide Filament renderer (one size), so they live in one module and run in order."""
import math

import numpy as np
import pytest

from ltrrie.geometry.frames import camera_to_world_from_yaw, intrinsics_from_hfov, project
from ltrrie.render.raycast import RaycastBackend
from ltrrie.render.synthetic import box_house, textured_quad

W, H = 160, 120


def _filament(scene):
    from ltrrie.render.filament import FilamentBackend

    be = FilamentBackend(scene)
    try:
        be.render(intrinsics_from_hfov(W, H, 60), np.eye(4))
    except Exception as e:  # pragma: no cover - a machine without a Vulkan/EGL driver
        pytest.skip(f"open3d OffscreenRenderer unavailable here: {e}")
    return be


def test_backends_agree_on_depth():
    # subdivided: llvmpipe is very slow on the few huge triangles of the plain box house near the camera
    scene = box_house(2, subdivide=3)
    intr = intrinsics_from_hfov(W, H, 60)
    fil = _filament(scene)
    ray = RaycastBackend(scene)
    for pos, yaw in [([4.0, 3.0, 1.0], 150), ([2.0, 1.5, 4.0], 40)]:
        T = camera_to_world_from_yaw(pos, math.radians(yaw))
        a, b = ray.render(intr, T), fil.render(intr, T)
        both = (a.depth > 0) & (b.depth > 0)
        assert both.mean() > 0.9
        close = np.abs(a.depth - b.depth)[both] < 0.02
        assert close.mean() > 0.97, f"only {close.mean():.3f} of pixels within 2 cm"
        assert np.abs(a.rgb.astype(int) - b.rgb.astype(int)).mean() < 12
    fil.close()


def test_filament_texture_orientation_matches_raycast():
    tex = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    tex = np.repeat(np.repeat(tex, 32, 0), 32, 1)
    scene = textured_quad(tex, size=2.0)
    intr = intrinsics_from_hfov(W, H, 90)
    T = camera_to_world_from_yaw([1.0, 1.0, 1.5], math.radians(90), math.radians(-90))
    fil = _filament(scene)
    b = fil.render(intr, T)
    for (x, y), colour in {(0.5, 0.5): (0, 0, 255), (1.5, 1.5): (0, 255, 0), (0.5, 1.5): (255, 0, 0)}.items():
        uv, _ = project(np.array([[x, y, 0.0]]), T, intr)
        got = b.rgb[int(uv[0, 1]), int(uv[0, 0])].astype(int)
        assert np.abs(got - colour).max() < 40, ((x, y), got)
    fil.close()
