"""The build config (``pipelines/*.yaml``): one pydantic schema, validated with errors that name the key.

Stage sections (``viewpoints``, ``render``, ``detect``, ``filter``, ``pair``) are validated by the stage's own
options model (see :data:`ltrrie.run.stages.STAGES`), so a typo anywhere is reported with its full key path. The
``camera:`` section (:class:`ltrrie.core.camera.Camera`) is given to the stages that take a camera.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ltrrie.core.camera import Camera
from ltrrie.core.errors import InputError
from ltrrie.core.io import read_yaml
from ltrrie.core.options import apply_overrides, parse_assignments, path_fields, validate
from ltrrie.synth.options import DemoHomes

__all__ = ["BuildConfig", "apply_overrides", "canonical_hash", "load_config"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DemoSource(DemoHomes):
    """Generate demo homes (real HM3D / MP3D on-disk formats) into BUILD/raw/demo before scanning."""

    seed: Optional[int] = Field(None, description="unset: the run seed")


class SceneRoot(Strict):
    root: str = Field(description="folder to scan (HM3D split folder or root, MP3D root, or a mesh folder)")
    source: str = Field("auto", description="auto (each scene by the first source that reads it; MP3D scans with "
                        "matterport_skybox_images/ as mp3d-panoramas), hm3d, mp3d, mp3d-panoramas, generic, or a "
                        "plug-in of the ltrrie.sources entry points")
    connectivity: Optional[str] = Field(None, description="mp3d-panoramas: folder of the <scan>_connectivity.json "
                                        "files; unset: a connectivity/ folder beside the scans or above them")
    only: list[str] = Field(default_factory=list, description="keep only these env ids (empty: all)")
    limit: Optional[int] = Field(None, ge=1, description="keep the first N environments (sorted by env id)")
    semantics: bool = Field(True, description="false: load the scenes as if they had no object labels (as `ltrrie "
                            "scan --no-semantics`): viewpoints aim by geometry, detections get 3D instances")

    @field_validator("source")
    @classmethod
    def _known_source(cls, name: str) -> str:
        from ltrrie.core.errors import LtrrieError
        from ltrrie.sources.registry import SOURCES

        if name != "auto":
            try:
                SOURCES.get(name)
            except LtrrieError as e:
                raise ValueError(str(e)) from None
        return name


class RobotSource(Strict):
    """A real environment captured by a robot or a camera, ingested into BUILD/scenes/<env>/ (instead of scanned
    and rendered), then detected, filtered and paired like the others."""
    kind: str = Field(description="the ingester: mcap (a ROS 2 / Foxglove MCAP log), rosbag (a ROS 1 bag or a ROS 2 "
                      "bag folder), photos (a photo folder, poses by pycolmap), colmap (a COLMAP model), or a plug-in "
                      "of the ltrrie.ingesters entry points")
    path: Union[str, list[str]] = Field(description="the .mcap file, the .bag file (a list: the split files of one "
                                        "recording) or ROS 2 bag folder, the photo folder, or the COLMAP model folder")
    env: str = Field(description="environment name (its folder name)")
    images: Optional[str] = Field(None, description="colmap: the images the model names")
    options: dict[str, Any] = Field(default_factory=dict, description="the ingester's own options, as `ltrrie ingest "
                                    "KIND`'s flags (mcap, rosbag: min_translation, stops, ...; photos: scale, matcher, "
                                    "...; colmap: scale)")

    @field_validator("kind")
    @classmethod
    def _known_ingester(cls, name: str) -> str:
        from ltrrie.core.errors import LtrrieError
        from ltrrie.sources.robot import INGESTERS

        try:
            INGESTERS.get(name)
        except LtrrieError as e:
            raise ValueError(str(e)) from None
        return name

    @model_validator(mode="after")
    def _ingester_options(self):
        from ltrrie.core.errors import LtrrieError
        from ltrrie.sources.robot import INGESTERS

        try:
            INGESTERS.validate(self.kind, self.options, prefix="options")
        except LtrrieError as e:
            raise ValueError(str(e)) from None
        if not isinstance(self.path, str) and self.kind != "rosbag":
            raise ValueError(f"path: a list of files is for kind rosbag (the split files of one recording), not "
                             f"{self.kind}")
        return self


class ExecutorConfig(Strict):
    kind: Literal["local", "ray"] = Field("local", description="local: a fresh worker process per environment; "
                                          "ray: one Ray task per environment")
    workers: Optional[int] = Field(None, ge=1, description="environments processed at once, each in a fresh worker "
                                   "process with cores / workers threads; unset: the number of cores")
    threads_per_worker: Optional[int] = Field(None, ge=1, description="unset: cores // workers (at least 1)")
    ray_address: Optional[str] = Field(None, description="a Ray cluster's address (with kind ray); unset: a local "
                                       "Ray instance")
    max_memory_gb: Optional[float] = Field(None, gt=0, description="per-worker address-space limit (local executor)")


class BuildConfig(Strict):
    seed: int = Field(0, description="run seed (each environment's seed derives from it and the env id)")
    demo: Optional[DemoSource] = None
    scenes: list[SceneRoot] = Field(default_factory=list)
    robot: list[RobotSource] = Field(default_factory=list, description="robot logs, photo folders, COLMAP models")
    camera: Camera = Field(default_factory=Camera, description="the one camera: viewpoints aim with it, render "
                           "takes the pictures with it")
    viewpoints: dict[str, Any] = Field(default_factory=dict)
    render: dict[str, Any] = Field(default_factory=dict)
    detect: dict[str, Any] = Field(default_factory=dict)
    filter: dict[str, Any] = Field(default_factory=dict)
    pair: dict[str, Any] = Field(default_factory=dict)
    executor: ExecutorConfig = Field(default_factory=ExecutorConfig)


def load_config(path, overrides: list[str] | None = None) -> BuildConfig:
    path = Path(path)
    data = read_yaml(path, "config file") or {}
    if not isinstance(data, dict):
        raise InputError(path, "the config must be a mapping of keys")
    data = apply_overrides(data, overrides or [], model=BuildConfig)
    cfg = validate(BuildConfig, data, path)
    from ltrrie.run.stages import validate_stage_options

    validate_stage_options(cfg, path)
    given = parse_assignments(overrides or [], model=BuildConfig)
    resolve_paths(cfg, path.parent, list(given))
    return cfg


def resolve_paths(cfg: BuildConfig, config_dir: Path, given: list[str]) -> None:
    """Make every relative path of ``cfg`` absolute by one rule: a value given on the command line (its key, or a
    key above it, in ``given``: the ``--set`` keys) is relative to the current folder, one written in the config file
    to the file's folder. The paths: scene roots and connectivity, robot paths and images, and the options of
    ingesters and detectors marked as paths (:func:`ltrrie.core.options.path_fields`: stop files, COCO results,
    REVERIE boxes, model folders)."""
    cwd = Path.cwd()

    def absolute(key: str, value, kind: str = "file"):
        if not isinstance(value, str) or not value:
            return value
        p = Path(value).expanduser()
        if p.is_absolute():
            return str(p)
        base = cwd if any(key == k or key.startswith(k + ".") for k in given) else config_dir
        q = (base / p).resolve()
        return value if kind == "or_id" and not q.exists() else str(q)

    def options(key: str, values: Optional[dict], model) -> None:
        for name, kind in path_fields(model).items():
            if values is not None and name in values:
                values[name] = absolute(f"{key}.{name}", values[name], kind)

    for i, s in enumerate(cfg.scenes):
        s.root = absolute(f"scenes.{i}.root", s.root)
        s.connectivity = absolute(f"scenes.{i}.connectivity", s.connectivity)
    from ltrrie.sources.robot import INGESTERS
    from ltrrie.stages.detect import DETECTORS

    for i, r in enumerate(cfg.robot):
        r.path = (absolute(f"robot.{i}.path", r.path) if isinstance(r.path, str) else
                  [absolute(f"robot.{i}.path.{k}", p) for k, p in enumerate(r.path)])
        r.images = absolute(f"robot.{i}.images", r.images)
        options(f"robot.{i}.options", r.options, INGESTERS.options_model(r.kind))
    detector, unlabeled = cfg.detect.get("detector", "auto"), cfg.detect.get("unlabeled", "owlv2")
    # detector auto: `options` go to the semantic detector (no paths) and, without unlabeled_options, the unlabeled one
    options("detect.options", cfg.detect.get("options"),
            DETECTORS.options_model(unlabeled if detector == "auto" else detector))
    options("detect.unlabeled_options", cfg.detect.get("unlabeled_options"), DETECTORS.options_model(unlabeled))


def canonical_hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()[:16]
