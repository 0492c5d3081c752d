"""Renderers: RGB, depth and instance ids of the views of an environment.

Backends are plug-ins found by name (:data:`RENDERERS`): built in ``raycast`` (default; open3d RaycastingScene, CPU),
``filament`` (open3d OffscreenRenderer, RGB + depth, headless on mesa's Vulkan llvmpipe) and ``skybox`` (the
Matterport3DSimulator's discretized views of the panoramas of an ``mp3d-panoramas`` scan), plus any registered
under the Python entry-point group ``ltrrie.renderers`` (a class like :class:`ltrrie.stages.render.base.Backend`,
with its own ``Options`` model), imported lazily. The stage function :func:`render_env` (``ltrrie render`` and the
build runner) lives in :mod:`ltrrie.stages.render.stage`.
"""
from __future__ import annotations

from ltrrie.core.plugins import Registry

RENDERERS = Registry("renderer", "ltrrie.renderers", {
    "raycast": "ltrrie.stages.render.raycast:RaycastBackend",
    "filament": "ltrrie.stages.render.filament:FilamentBackend",
    "skybox": "ltrrie.stages.render.skybox:SkyboxBackend",
})
