"""Where every stage reads and writes inside a BUILD folder (one definition, used by all stages).

BUILD/
  .work/                            private copies of environment folders being made, swapped in when done
  scan_report.jsonl                 one line per scene found by `ltrrie scan` (ok or the error)
  pairs.jsonl                       all environments' pairs (for the annotation site)
  scenes/<env_id>/
    scene.json                      the Scene record
    viewpoints.jsonl  camera.json  topdown_floor<k>.png   (camera.json: the camera they were aimed with)
    segments.jsonl                  things standing on the floors, found from the geometry (aim without labels)
    views.jsonl  images/<view_id>.jpg  depth/<view_id>.png  instances/<view_id>.png
    detections.jsonl  candidates.jsonl  dropped.jsonl  instances.jsonl  pairs.jsonl
                                    (instances.jsonl: detections joined across views in 3D, boxes-only detectors)
    colmap/                         the COLMAP model of ingest photos / ingest colmap (images <view_id>.jpg)
"""
from __future__ import annotations

from pathlib import Path

from ltrrie.core.errors import InputError

SCENES = "scenes"
SCENE_JSON = "scene.json"
SCAN_REPORT = "scan_report.jsonl"
VIEWPOINTS = "viewpoints.jsonl"
SEGMENTS = "segments.jsonl"
CAMERA = "camera.json"
VIEWS = "views.jsonl"
DETECTIONS = "detections.jsonl"
CANDIDATES = "candidates.jsonl"
DROPPED = "dropped.jsonl"
INSTANCES = "instances.jsonl"
PAIRS = "pairs.jsonl"
IMAGES_DIR = "images"
DEPTH_DIR = "depth"
INSTANCES_DIR = "instances"
# beside a COLMAP model ltrrie wrote (export-colmap, ingest photos): env id, model and image folders, scale known
COLMAP_MARKER = "ltrrie_export.json"
COLMAP_MODEL_DIR = "colmap"  # scenes/<env>/colmap/: the model an ingest of photos or of a COLMAP model kept
WORK_DIR = ".work"  # BUILD/.work/: private copies of environment folders being made (build and stage commands)


def env_dir(build, env_id: str) -> Path:
    return Path(build) / SCENES / env_id


def env_ids(build) -> list[str]:
    """Environment ids of a BUILD folder (folders holding a scene.json), sorted; temporary folders are skipped."""
    root = Path(build) / SCENES
    if not root.is_dir():
        raise InputError(root, "no scenes/ folder: run `ltrrie scan` (or `ltrrie ingest`) first")
    return sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith(".") and (p / SCENE_JSON).exists())


def select_envs(build, only: list[str] | None = None) -> list[str]:
    ids = env_ids(build)
    if only:
        unknown = sorted(set(only) - set(ids))
        if unknown:
            raise InputError(Path(build) / SCENES, f"unknown environment(s) {unknown}; known: {ids}")
        ids = [e for e in ids if e in set(only)]
    return ids
