"""The per-environment stages the build runs, in order, and how a config section maps to each.

A stage is a plain function ``f(build: Path, env_id: str, opts, seed: int) -> dict`` from the stage's own module
(written by the stage command too), with a pydantic options model. Outputs are globs relative to the environment
folder; they are removed before the stage reruns, so a rerun never mixes old and new files.

Build-wide sections (:data:`SHARED_SECTIONS`: the ``camera:``) are set once at the top of the config and handed to
every stage whose options model has a field of that name (viewpoints aim with the camera, render checks it against
the one they recorded), so a change there reruns the first such stage and everything after it.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

from ltrrie.core.errors import InputError
from ltrrie.core.options import validate

SHARED_SECTIONS = ("camera",)  # top-level config sections given to the stages whose options have that field


@dataclass(frozen=True)
class Stage:
    name: str  # also the config key
    func: str  # "module:function"
    options: str  # "module:OptionsModel"
    outputs: tuple[str, ...]

    def load_func(self):
        mod, attr = self.func.split(":")
        return getattr(importlib.import_module(mod), attr)

    def load_options_model(self):
        mod, attr = self.options.split(":")
        return getattr(importlib.import_module(mod), attr)

    def known_options(self) -> set:
        model = self.load_options_model()
        return set(model.model_fields) | {f.alias for f in model.model_fields.values() if f.alias}

    def unknown_options(self, section: dict) -> list[str]:
        return sorted(set(section or {}) - self.known_options())

    def config_keys(self) -> set:
        """The keys the stage's own config section may hold (the shared sections are set at the top)."""
        return self.known_options() - set(SHARED_SECTIONS)

    def section(self, cfg) -> dict:
        """The stage's config section with the shared sections its options take filled in from ``cfg``."""
        section = dict(getattr(cfg, self.name) or {})
        fields = self.load_options_model().model_fields
        for key in SHARED_SECTIONS:
            if key in fields:
                section[key] = getattr(cfg, key).model_dump(mode="json")
        return section

    def make_options(self, section: dict):
        """Validate a config section; unknown keys are errors even where the model itself would ignore them."""
        unknown = self.unknown_options(section)
        if unknown:
            raise InputError(self.name, f"unknown option(s) {unknown}; known: {sorted(self.known_options())}")
        return self.load_options_model().model_validate(section or {})


STAGES: tuple[Stage, ...] = (
    Stage("viewpoints", "ltrrie.stages.viewpoints:viewpoints_env", "ltrrie.stages.viewpoints:ViewpointOptions",
          ("viewpoints.jsonl", "camera.json", "topdown_floor*.png", "segments.jsonl")),
    Stage("render", "ltrrie.stages.render.stage:render_env", "ltrrie.stages.render.stage:RenderOptions",
          ("views.jsonl", "images/*", "depth/*", "instances/*")),
    Stage("detect", "ltrrie.stages.detect:detect_env", "ltrrie.stages.detect:DetectOptions", ("detections.jsonl",)),
    Stage("filter", "ltrrie.stages.filters:filter_env", "ltrrie.stages.filters:FilterOptions",
          ("candidates.jsonl", "dropped.jsonl", "instances.jsonl")),
    Stage("pair", "ltrrie.stages.pairing:pair_env", "ltrrie.stages.pairing:PairOptions", ("pairs.jsonl",)),
)


INGESTED = {"viewpoints", "render"}  # what ingesting a robot environment produces itself


def ingested(ref: dict) -> bool:
    """Whether the environment's first step ingests a robot source (else it scans a scene)."""
    return ref.get("source") == "robot"


def stages_for(ref: dict) -> tuple[Stage, ...]:
    """The stages an environment runs after its first step (scan, or ingest for a robot source)."""
    if ingested(ref):
        return tuple(s for s in STAGES if s.name not in INGESTED)
    return STAGES


def validate_stage_options(cfg, path) -> None:
    """Validate every stage section with its options model; errors name the full key."""
    for stage in STAGES:
        section = getattr(cfg, stage.name) or {}
        keys = stage.config_keys()
        msgs = [f"key '{stage.name}.{k}': set it in the config's top-level '{k}:' section" if k in SHARED_SECTIONS
                else f"key '{stage.name}.{k}': unknown option (known: {', '.join(sorted(keys))})"
                for k in sorted(set(section) - keys)]
        if msgs:
            raise InputError(path, "; ".join(msgs))
        validate(stage.load_options_model(), stage.section(cfg), path, prefix=stage.name)


def clear_outputs(env_dir: Path, stage: Stage) -> None:
    for pattern in stage.outputs:
        for p in env_dir.glob(pattern):
            if p.is_file() or p.is_symlink():
                p.unlink()

