"""Renderers: RGB, depth and instance ids of the views of an environment.

Backends are found by name: built in ``raycast`` (default; open3d RaycastingScene, CPU) and ``filament`` (open3d
OffscreenRenderer, RGB + depth, headless on mesa's Vulkan llvmpipe), plus any registered under the Python entry-point
group ``ltrrie.renderers`` (a class like :class:`ltrrie.render.base.Backend`), imported lazily. The stage function
:func:`render_env` (``ltrrie render`` and the build runner) lives in :mod:`ltrrie.render.stage`.
"""
from __future__ import annotations

import importlib

from ..errors import LtrrieError

ENTRY_POINT_GROUP = "ltrrie.renderers"
BUILTIN = {
    "raycast": "ltrrie.render.raycast:RaycastBackend",
    "filament": "ltrrie.render.filament:FilamentBackend",
}


class UnknownRenderer(LtrrieError):
    pass


def _entry_points() -> dict:
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def known_renderers() -> list[str]:
    return sorted(set(BUILTIN) | set(_entry_points()))


def get_renderer(name: str):
    """The backend class registered as ``name``; an unknown name lists the known ones."""
    if name in BUILTIN:
        mod, attr = BUILTIN[name].split(":")
        return getattr(importlib.import_module(mod), attr)
    eps = _entry_points()
    if name in eps:
        return eps[name].load()
    raise UnknownRenderer(f"unknown renderer '{name}'; known: {', '.join(known_renderers())}")


def __getattr__(name):  # the stage's names, imported on first use (keeps `import ltrrie.render` light)
    if name in ("render_env", "RenderOptions", "render_views"):
        from . import stage

        return getattr(stage, name)
    raise AttributeError(name)
