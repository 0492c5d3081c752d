"""Writes an ingested environment exactly like a rendered one: ``BUILD/scenes/<env>/`` with ``scene.json``,
``views.jsonl``, ``images/<view>.jpg`` and optionally ``depth/<view>.png`` (uint16 millimetres), plus
``ingest_report.json`` (what was kept, what was dropped and why).

Everything goes to a hidden temporary folder beside the target first (``env_ids`` skips dot folders) and is
renamed into place by :meth:`EnvWriter.finish`, so an interrupted ingest never leaves a half environment.
"""
from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie import __version__
from ltrrie.core.errors import InputError
from ltrrie.core.frames import DEPTH_SCALE_MM
from ltrrie.core.io import replace_dir, write_json, write_jsonl
from ltrrie.core.layout import IMAGES_DIR, SCENE_JSON, SCENES, VIEWS, env_dir
from ltrrie.core.records import Intrinsics, Scene, View
from ltrrie.core.views import write_view_files

REPORT = "ingest_report.json"
JPEG_QUALITY = 95
_ENV_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


def check_env_name(name: str) -> str:
    if not _ENV_RE.match(name or ""):
        raise InputError("--env", f"environment name {name!r} must be letters, digits, '.', '_' or '-' "
                                  "(it is a folder name), not starting with '.' or '-'")
    return name


def depth_metres(depth: np.ndarray) -> np.ndarray:
    """Depth in metres (float) or millimetres (uint16, as ROS 16UC1) -> metres; negative or invalid -> 0."""
    d = np.asarray(depth, dtype=np.float64)
    if depth.dtype == np.uint16:
        return d / DEPTH_SCALE_MM
    return np.where(np.isfinite(d) & (d > 0), d, 0.0)


def check_target(build, env_id: str, overwrite: bool = False) -> Path:
    """The environment folder to write; an error (before any slow work) when it exists and may not be replaced."""
    final = env_dir(build, check_env_name(env_id))
    if final.exists() and not overwrite:
        raise InputError(final, "the environment already exists: pass --overwrite to replace it")
    return final


class EnvWriter:
    """View ids are local to the environment, as rendered ones are (``<view_prefix>00000``, ...); datasets prefix
    them with the environment id themselves."""

    def __init__(self, build, env_id: str, overwrite: bool = False, view_prefix: str = "view"):
        self.final = check_target(build, env_id, overwrite)
        self.env_id = env_id
        self.view_prefix = view_prefix
        self.build = Path(build)
        (self.build / SCENES).mkdir(parents=True, exist_ok=True)
        self.tmp = self.build / SCENES / f".{env_id}.ingest-{os.getpid()}"
        if self.tmp.exists():
            shutil.rmtree(self.tmp)
        (self.tmp / IMAGES_DIR).mkdir(parents=True)
        self.views: list[View] = []
        self._ids: set[str] = set()

    @property
    def root(self) -> Path:
        """The folder being written (extra files such as a COLMAP model go here)."""
        return self.tmp

    def next_view_id(self) -> str:
        return f"{self.view_prefix}{len(self.views):05d}"

    def add_view(self, rgb: Optional[np.ndarray], intrinsics: dict, camera_to_world, *, jpeg: Optional[bytes] = None,
                 depth: Optional[np.ndarray] = None, view_id: Optional[str] = None, viewpoint_id: Optional[str] = None,
                 yaw_offset_deg: float = 0.0, timestamp_ns: Optional[int] = None, scale_known: bool = True,
                 renderer: Optional[str] = None) -> View:
        """Add one view. ``rgb``: (H, W, 3) uint8 RGB, or pass ``jpeg`` bytes to keep an encoded JPEG as it is
        (then ``intrinsics`` gives the size). ``depth``: (H, W) metres (float) or millimetres (uint16)."""
        view_id = view_id or self.next_view_id()
        if view_id in self._ids:
            raise ValueError(f"duplicate view id {view_id}")
        W, H = int(intrinsics["width"]), int(intrinsics["height"])
        if jpeg is None and rgb.shape[:2] != (H, W):
            raise ValueError(f"image {rgb.shape[1]}x{rgb.shape[0]} does not match intrinsics {W}x{H}")
        if depth is not None and depth.shape[:2] != (H, W):
            raise ValueError(f"depth {depth.shape[1]}x{depth.shape[0]} does not match the image {W}x{H}")
        files = write_view_files(self.tmp, view_id, None if jpeg is not None else rgb,
                                 None if depth is None else depth_metres(depth), jpeg=jpeg, jpeg_quality=JPEG_QUALITY)
        view = View(
            view_id=view_id,
            env_id=self.env_id,
            viewpoint_id=viewpoint_id or view_id,
            yaw_offset_deg=float(yaw_offset_deg),
            intrinsics=Intrinsics(**{k: intrinsics[k] for k in ("width", "height", "fx", "fy", "cx", "cy")}),
            camera_to_world=np.asarray(camera_to_world, dtype=float).tolist(),
            width=W,
            height=H,
            image=files["image"],
            depth=files["depth"],
            renderer=renderer,
            timestamp_ns=timestamp_ns,
            scale_known=scale_known,
        )
        self.views.append(view)
        self._ids.add(view_id)
        return view

    def finish(self, scene_id: str, files: dict, world_frame: str, report: dict, source: str = "robot") -> Path:
        """Write scene.json, views.jsonl and the report, then move the environment into place."""
        if not self.views:
            self.abort()
            raise InputError(next(iter(files.values()), self.env_id), "no views to write: every frame was dropped "
                             f"({_reason_summary(report)})")
        scene = Scene(env_id=self.env_id, source=source, scene_id=scene_id, files={k: str(v) for k, v in files.items()},
                      has_semantics=False, world_frame=world_frame, ltrrie_version=__version__)
        write_jsonl(self.tmp / VIEWS, self.views)
        write_json(self.tmp / REPORT, {"env_id": self.env_id, "views": len(self.views), **report})
        write_json(self.tmp / SCENE_JSON, scene.to_dict())
        return replace_dir(self.tmp, self.final)

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            self.abort()


def _reason_summary(report: dict) -> str:
    counts = report.get("dropped_by_reason") or {}
    return ", ".join(f"{n} {r}" for r, n in counts.items()) or "nothing was read"


def count_reasons(reasons) -> dict:
    """Reason texts grouped by their first words (before any parenthesis or number detail)."""
    out: dict[str, int] = {}
    for r in reasons:
        key = re.split(r" \(|:| at t=", r, maxsplit=1)[0]
        out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))
