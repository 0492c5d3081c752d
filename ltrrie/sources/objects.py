"""Helpers every loader uses to turn raw annotations into :class:`~ltrrie.core.records.SceneObject` records:
vocabulary mapping (through :mod:`ltrrie.vocab`), per-instance boxes from per-face ids, and scene records."""
from __future__ import annotations

import os
from typing import Iterable, Optional

import numpy as np

from ltrrie import __version__, vocab
from ltrrie.core.records import Scene, SceneObject
from ltrrie.sources.base import TexturedMesh


def classify(raw: str) -> tuple[Optional[str], Optional[str]]:
    """(class, role) of a raw category name; (None, None) for structural or unknown names."""
    return vocab.lookup(raw)


def unmapped(raw_names: Iterable[str]) -> list[str]:
    """The distinct raw names that map to no class, sorted (the scan report lists them)."""
    return sorted(set(vocab.unmapped(sorted(set(raw_names)))))


def make_object(instance_id: int, raw: str, aabb, **kw) -> SceneObject:
    cls, role = classify(raw)
    return SceneObject(instance_id=int(instance_id), raw_category=raw, class_=cls, role=role,
                       aabb=[[float(x) for x in aabb[0]], [float(x) for x in aabb[1]]], **kw)


def instance_boxes(vertices: np.ndarray, faces: np.ndarray, face_ids: np.ndarray) -> dict[int, np.ndarray]:
    """Axis-aligned box (2, 3) of the faces of every id > 0, vectorised (sort by id, then reduceat)."""
    face_ids = np.asarray(face_ids)
    keep = np.flatnonzero(face_ids > 0)
    if not len(keep):
        return {}
    order = np.argsort(face_ids[keep])
    ids, f = face_ids[keep][order], faces[keep[order]]
    v = np.asarray(vertices, np.float32)  # the files store float32; halves the memory traffic
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    lo, hi = np.minimum(np.minimum(a, b), c), np.maximum(np.maximum(a, b), c)
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    mins = np.minimum.reduceat(lo, starts, axis=0).astype(np.float64)
    maxs = np.maximum.reduceat(hi, starts, axis=0).astype(np.float64)
    return {int(i): np.stack([a_, b_]) for i, a_, b_ in zip(ids[starts], mins, maxs)}


def scene_record(env_id: str, source: str, scene_id: str, mesh: TexturedMesh, objects: list[SceneObject],
                 files: dict, split_hint: Optional[str] = None, has_semantics: bool = False, floors=None) -> Scene:
    return Scene(
        env_id=env_id, source=source, scene_id=scene_id, split_hint=split_hint,
        floors=floors or [],
        bounds=mesh.bounds().tolist() if mesh.triangle_count else None,
        triangle_count=mesh.triangle_count, has_semantics=has_semantics, objects=objects,
        files={k: os.path.abspath(v) for k, v in files.items()},  # load_scene works from any folder
        unmapped_raw_categories=unmapped(o.raw_category for o in objects),
        ltrrie_version=__version__,
    )
