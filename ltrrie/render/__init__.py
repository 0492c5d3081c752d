"""Renderers: RGB, depth and instance ids of the views of an environment.

Backends are found by name: built in ``raycast`` (default; open3d RaycastingScene, CPU) and ``filament`` (open3d
OffscreenRenderer, RGB + depth, headless on mesa's Vulkan llvmpipe), plus any registered under the Python entry-point
group ``ltrrie.renderers`` (a class like :class:`ltrrie.render.base.Backend`), imported lazily. The stage function
:func:`render_env` (``ltrrie render`` and the build runner) lives in :mod:`ltrrie.render.stage`.
"""
from __future__ import annotations

from ..errors import LtrrieError
from ..plugins import Registry

ENTRY_POINT_GROUP = "ltrrie.renderers"
BUILTIN = {
    "raycast": "ltrrie.render.raycast:RaycastBackend",
    "filament": "ltrrie.render.filament:FilamentBackend",
}


class UnknownRenderer(LtrrieError):
    pass


_REGISTRY = Registry("renderer", ENTRY_POINT_GROUP, BUILTIN, UnknownRenderer)


def known_renderers() -> list[str]:
    return _REGISTRY.names()


def get_renderer(name: str):
    """The backend class registered as ``name``; an unknown name lists the known ones."""
    return _REGISTRY.get(name)


def __getattr__(name):  # the stage's names, imported on first use (keeps `import ltrrie.render` light)
    if name in ("render_env", "RenderOptions", "render_views"):
        from . import stage

        return getattr(stage, name)
    raise AttributeError(name)
