"""Renderers: RGB, depth and instance ids of the views of an environment.

Backends are found by name: built in ``raycast`` (default; open3d RaycastingScene, CPU) and ``filament`` (open3d
OffscreenRenderer, RGB + depth, headless on mesa's Vulkan llvmpipe), plus any registered under the Python entry-point
group ``ltrrie.renderers`` (a class like :class:`ltrrie.stages.render.base.Backend`), imported lazily. The stage function
:func:`render_env` (``ltrrie render`` and the build runner) lives in :mod:`ltrrie.stages.render.stage`.
"""
from __future__ import annotations

from ltrrie.core.errors import LtrrieError
from ltrrie.core.plugins import Registry

ENTRY_POINT_GROUP = "ltrrie.renderers"
BUILTIN = {
    "raycast": "ltrrie.stages.render.raycast:RaycastBackend",
    "filament": "ltrrie.stages.render.filament:FilamentBackend",
}


class UnknownRenderer(LtrrieError):
    pass


_REGISTRY = Registry("renderer", ENTRY_POINT_GROUP, BUILTIN, UnknownRenderer)


def known_renderers() -> list[str]:
    return _REGISTRY.names()


def get_renderer(name: str):
    """The backend class registered as ``name``; an unknown name lists the known ones."""
    return _REGISTRY.get(name)


def __getattr__(name):  # the stage's names, imported on first use (keeps `import ltrrie.stages.render` light)
    if name in ("render_env", "RenderOptions", "render_views"):
        from ltrrie.stages.render import stage

        return getattr(stage, name)
    raise AttributeError(name)
