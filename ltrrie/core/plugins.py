"""One plug-in mechanism for detectors, renderers and scene sources (fsspec/detectron2 style).

A :class:`Registry` knows its built-in plug-ins as ``"module:attr"`` (or ``"module"``) strings and reads the
third-party ones from a Python entry-point group; nothing is imported until a plug-in is asked for, and an unknown
name raises an error that lists the known ones.
"""
from __future__ import annotations

import importlib
from importlib import metadata

from ltrrie.core.errors import LtrrieError


class Registry:
    def __init__(self, kind: str, group: str, builtin: dict[str, str], error: type[LtrrieError] = LtrrieError):
        self.kind, self.group, self.builtin, self.error = kind, group, dict(builtin), error
        self._loaded: dict = {}

    def _entry_points(self) -> dict:
        try:
            return {ep.name: ep for ep in metadata.entry_points(group=self.group)}
        except Exception:  # pragma: no cover - broken metadata must not break the built-ins
            return {}

    def names(self) -> list[str]:
        """Every known name (a built-in wins over an entry point of the same name), sorted."""
        return sorted(set(self.builtin) | set(self._entry_points()))

    def get(self, name: str):
        if name in self._loaded:
            return self._loaded[name]
        if name in self.builtin:
            target = self.builtin[name]
            mod, _, attr = target.partition(":")
            obj = importlib.import_module(mod)
            obj = getattr(obj, attr) if attr else obj
        else:
            ep = self._entry_points().get(name)
            if ep is None:
                raise self.error(f"unknown {self.kind} '{name}'; known {self.kind}s: {', '.join(self.names())}")
            try:
                obj = ep.load()
            except Exception as e:
                raise self.error(f"{self.kind} '{name}' (entry point {ep.value} in group {self.group}) failed to "
                                 f"load: {e}") from e
        self._loaded[name] = obj
        return obj
