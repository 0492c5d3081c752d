"""One plug-in mechanism for every plug-in kind: scene sources, robot ingesters, renderers, detectors, exporters.

A :class:`Registry` knows its built-in plug-ins as ``"module:attr"`` (or ``"module"``) strings and reads the
third-party ones from a Python entry-point group (``ltrrie.sources``, ``ltrrie.ingesters``, ``ltrrie.renderers``,
``ltrrie.detectors``, ``ltrrie.exporters``); nothing is imported until a plug-in is asked for, and an unknown name
raises :class:`UnknownPlugin` listing the known ones.

A plug-in may declare its settings as a pydantic model ``Options`` (``extra="forbid"``): :meth:`Registry.validate`
checks a settings dict against it (with :func:`ltrrie.core.options.validate`: an option the plug-in does not have
is an error naming it, and the message lists the ones it has) and :meth:`Registry.create` builds the plug-in as
``cls(*inputs, options)``. Each kind's registry lives beside the kind: ``ltrrie.sources.registry.SOURCES``,
``ltrrie.sources.robot.INGESTERS``, ``ltrrie.stages.render.RENDERERS``, ``ltrrie.stages.detect.DETECTORS``,
``ltrrie.dataset.export.EXPORTERS``.
"""
from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any, Optional

from pydantic import BaseModel

from ltrrie.core.errors import LtrrieError
from ltrrie.core.options import validate


class UnknownPlugin(LtrrieError):
    """A plug-in name its registry does not know (the message lists the known ones), or one that fails to load."""


def validate_options(model: type[BaseModel], values: Optional[dict], what: str, prefix: str = "") -> BaseModel:
    """``values`` (a config section, ``--options k=v``) as ``model``; the error names ``what`` (the plug-in), each
    bad key (under ``prefix``) and the options the model has."""
    known = ", ".join(sorted(model.model_fields)) or "none"
    return validate(model, values or {}, f"{what} (options: {known})", prefix)


class Registry:
    """The plug-ins of one kind. ``requires``: attributes every plug-in must have (checked when it is loaded)."""

    def __init__(self, kind: str, group: str, builtin: dict[str, str], requires: tuple[str, ...] = ()):
        self.kind, self.group, self.builtin, self.requires = kind, group, dict(builtin), tuple(requires)
        self._loaded: dict = {}

    def _entry_points(self) -> dict:
        try:
            return {ep.name: ep for ep in metadata.entry_points(group=self.group)}
        except Exception:  # pragma: no cover - broken metadata must not break the built-ins
            return {}

    def names(self) -> list[str]:
        """Every known name (a built-in wins over an entry point of the same name), sorted."""
        return sorted(set(self.builtin) | set(self._entry_points()))

    def ordered(self) -> list[str]:
        """Every known name: the built-ins in their declared order, then the entry points, sorted."""
        return list(self.builtin) + sorted(set(self._entry_points()) - set(self.builtin))

    def get(self, name: str):
        """The plug-in called ``name`` (a class or a module), imported on first use."""
        if name in self._loaded:
            return self._loaded[name]
        if name in self.builtin:
            mod, _, attr = self.builtin[name].partition(":")
            obj = importlib.import_module(mod)
            obj = getattr(obj, attr) if attr else obj
        else:
            ep = self._entry_points().get(name)
            if ep is None:
                raise UnknownPlugin(f"unknown {self.kind} '{name}'; known {self.kind}s: {', '.join(self.names())}")
            try:
                obj = ep.load()
            except Exception as e:
                raise UnknownPlugin(f"{self.kind} '{name}' (entry point {ep.value} in group {self.group}) failed "
                                    f"to load: {e}") from e
        missing = [a for a in self.requires if not callable(getattr(obj, a, None))]
        if missing:
            raise UnknownPlugin(f"{self.kind} '{name}' ({obj!r}) has no {', '.join(a + '()' for a in missing)}")
        self._loaded[name] = obj
        return obj

    def options_model(self, name: str) -> Optional[type[BaseModel]]:
        """The plug-in's ``Options`` model, or None when it declares none."""
        return getattr(self.get(name), "Options", None)

    def validate(self, name: str, values: Any = None, prefix: str = "") -> Any:
        """``values`` checked against the plug-in's ``Options`` (the dict itself where it declares none); an error
        names each bad key (under ``prefix``, e.g. ``render.options``) and the options the plug-in has."""
        model = self.options_model(name)
        if model is None:
            return dict(values or {})
        if isinstance(values, model):  # validated already (e.g. from command-line flags)
            return values
        return validate_options(model, values, f"{self.kind} '{name}'", prefix)

    def create(self, name: str, options: Any = None, *inputs):
        """The plug-in built as ``cls(*inputs, Options(**options))`` (``cls(*inputs, **options)`` where it declares
        no ``Options``)."""
        cls = self.get(name)
        opts = self.validate(name, options)
        return cls(*inputs, **opts) if isinstance(opts, dict) else cls(*inputs, opts)
