"""Loading a labelled scene as if it had no object labels (``ltrrie scan --no-semantics``, config
``scenes[].semantics: false``), so that everything built for scenes without labels can be measured against the
labels' ground truth.

The semantic files (HM3D ``.semantic.glb`` / ``.semantic.txt``, MP3D ``_semantic.ply`` / segmentation ``.ply``,
generic ``.labels.npy`` / ``.labels.json``) are not read, and whatever the loader still finds (MP3D ``.house`` O
lines) is dropped: no objects, no semantic layer (no instance ids are rendered), ``has_semantics: false`` and
``semantics_hidden: true`` in scene.json, which ``load_scene`` honours when a later stage reads the scene again.
The ``.house`` levels still give MP3D its floors (they are geometry, not object labels).
"""
from __future__ import annotations

SEMANTIC_ROLES = frozenset({"semantic_glb", "semantic_txt", "semantic_ply", "segmentation_ply", "labels",
                            "labels_json"})


def without_semantic_files(files: dict) -> dict:
    """``files`` (role -> path) without the roles that carry object labels."""
    return {role: p for role, p in files.items() if role not in SEMANTIC_ROLES}


def hide_semantics(loaded):
    """The LoadedScene with its labels removed (in place; returned for chaining)."""
    rec = loaded.record
    rec.objects = []
    rec.has_semantics = False
    rec.unmapped_raw_categories = []
    rec.semantics_hidden = True
    rec.files = without_semantic_files(dict(rec.files))
    loaded.semantic = None
    warnings = loaded.extras.get("warnings")
    if warnings:  # the loader's complaints about the semantic files it was not given
        loaded.extras["warnings"] = [w for w in warnings if "semantic" not in w and "per-face ids" not in w]
    return loaded
