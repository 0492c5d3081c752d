"""Scene sources by name: the built-in ``hm3d``, ``mp3d`` and ``generic``, plus any registered under the
Python entry-point group ``ltrrie.sources`` (imported lazily, on first use).

A source is a module or object with ``NAME``, ``discover(root) -> Iterator[SceneRef]`` and
``ref_from_files(env_id, files, split_hint=None) -> SceneRef`` (what :func:`load_scene` uses to read a scene
again from the files a ``scene.json`` names). ``SceneRef.load()`` returns a :class:`LoadedScene`.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Union

from ltrrie.core.errors import InputError, LtrrieError
from ltrrie.core.memo import FileMemo
from ltrrie.core.plugins import Registry
from ltrrie.core.records import Scene
from ltrrie.sources.base import LoadedScene

ENTRY_POINT_GROUP = "ltrrie.sources"
BUILTIN = {"hm3d": "ltrrie.sources.hm3d", "mp3d": "ltrrie.sources.mp3d", "generic": "ltrrie.sources.generic",
           "mp3d-panoramas": "ltrrie.sources.mp3d_panoramas"}
# ``scan --source auto`` tries these in order; a later source skips folders an earlier one claimed (an MP3D scan
# with matterport_skybox_images/ is read as panoramas, not as a mesh).
AUTO_ORDER = ("hm3d", "mp3d-panoramas", "mp3d", "generic")


SOURCES = Registry("scene source", ENTRY_POINT_GROUP, BUILTIN, requires=("discover", "ref_from_files"))


def _source_options(names: list, options: dict) -> dict:
    """``options`` split by the sources' ``Options`` models (name -> validated model, for the sources that have one);
    an option no source has is an error listing the ones they have."""
    models = {n: getattr(SOURCES.get(n), "Options", None) for n in names}
    known = {k for m in models.values() if m is not None for k in m.model_fields}
    unknown = sorted(set(options) - known)
    if unknown:
        raise LtrrieError(f"scene source option(s) {', '.join(unknown)} belong to none of the sources "
                          f"{', '.join(names)} (their options: {', '.join(sorted(known)) or 'none'})")
    return {n: SOURCES.validate(n, {k: v for k, v in options.items() if k in m.model_fields})
            for n, m in models.items() if m is not None}


def _discover_with(name: str, root: Path, options: dict):
    src = SOURCES.get(name)
    return src.discover(root, options[name]) if name in options else src.discover(root)


def discover(root, source: str = "auto", **options) -> list:
    """Scene references (:class:`SceneRef`) under ``root``. ``auto``: hm3d, mp3d-panoramas, mp3d, then plug-in
    sources, then ``generic`` (loose mesh files); a later source skips the folders an earlier one claimed.
    ``options`` (e.g. ``connectivity=DIR`` of mp3d-panoramas) go to the sources whose ``Options`` model has them,
    as ``discover(root, options)``."""
    root = Path(root)
    if not root.exists():
        raise InputError(root, "not found")
    options = {k: str(v) if isinstance(v, Path) else v for k, v in options.items() if v is not None}
    if source != "auto":
        return list(_discover_with(source, root, _source_options([source], options)))
    names = [n for n in AUTO_ORDER if n != "generic"] + [n for n in SOURCES.names() if n not in AUTO_ORDER]
    per_source = _source_options(names + ["generic"], options)
    refs, claimed = [], []
    for name in names:
        earlier = list(claimed)
        for ref in _discover_with(name, root, per_source):
            where = Path(ref.path) if Path(ref.path).is_dir() else Path(ref.path).parent
            if any(where == c or c in where.parents for c in earlier):
                continue
            refs.append(ref)
            claimed.append(where)
            claimed += [Path(c) for c in ref.copies]
    claimed_all = list(claimed)
    for ref in refs:
        claimed_all += [Path(p).parent for p in ref.files.values()]
    refs += list(SOURCES.get("generic").discover(root, exclude=claimed_all))
    return refs


def load_scene(scene: Union[Scene, dict, str, Path]) -> LoadedScene:
    """Load a scene again from the files its record names (``scene.files``).

    ``scene`` is a Scene record, its dict, or the path of a ``scene.json``. The returned record is the one given
    (the authoritative scene.json, floors and object classes included) when it has objects or floors; otherwise
    the freshly loaded one.

    The last scene loaded (here or by the scan, :func:`remember_loaded`) is kept in memory while its files are
    unchanged (:class:`ltrrie.core.memo.FileMemo`): when the stages of an environment run in one worker, the scan's
    meshes and textures are read once and shared (read-only) by the viewpoints, the renderer and the detector.
    """
    if isinstance(scene, (str, Path)):
        from ltrrie.core.io import read_json

        scene = read_json(scene, Scene)
    elif isinstance(scene, dict):
        scene = Scene.model_validate(scene)
    if not scene.files:
        raise InputError(scene.env_id, "the scene record names no files to load from")
    for role, p in scene.files.items():
        if not Path(p).exists():
            raise InputError(p, f"the {role} file of {scene.env_id} is missing (moved since `ltrrie scan`?)")
    src = SOURCES.get(scene.reader or scene.source)
    files = dict(scene.files)
    if scene.semantics_hidden:  # scanned with --no-semantics: the labels stay hidden
        from ltrrie.sources.unlabeled import without_semantic_files

        files = without_semantic_files(files)
    key = _memo_key(scene.reader or scene.source, scene.env_id, files, scene.split_hint)
    given = bool(scene.objects or scene.floors)  # the record returned is the one given
    # the kept record is copied only where the caller gets it (or hide_semantics changes it)
    loaded = _recall(key, files, copy_record=not given or scene.semantics_hidden)
    if loaded is None:
        _LOADED.clear()  # never two scenes in memory at once
        loaded = src.ref_from_files(scene.env_id, files, scene.split_hint).load()
        _LOADED.put(key, files.values(), _snapshot(loaded))
    if scene.semantics_hidden:
        from ltrrie.sources.unlabeled import hide_semantics

        hide_semantics(loaded)
    if given:
        loaded.record = scene
    return loaded


# -- the last scene loaded, kept while its files are unchanged (load_scene's docstring) ----------------------------

_LOADED = FileMemo(max_entries=1)


def _memo_key(source: str, env_id: str, files: dict, split_hint) -> tuple:
    return (source, env_id, tuple(sorted((role, os.path.abspath(p)) for role, p in files.items())), split_hint)


def _snapshot(loaded: LoadedScene, copy_record: bool = True) -> LoadedScene:
    """What is kept: the meshes as they are (shared, never changed by their users); the record and extras copied,
    which callers change (``copy_record`` False: the record shared, for a caller that replaces it unread)."""
    return LoadedScene(record=loaded.record.model_copy(deep=True) if copy_record else loaded.record,
                       color=loaded.color, semantic=loaded.semantic, extras=dict(loaded.extras))


def _recall(key: tuple, files: dict, copy_record: bool = True) -> Optional[LoadedScene]:
    kept = _LOADED.get(key, files.values())
    return None if kept is None else _snapshot(kept, copy_record)


def remember_loaded(loaded: LoadedScene) -> None:
    """Keep a scene just loaded from the files its record names (the scan's) for :func:`load_scene`."""
    rec = loaded.record
    files = {role: str(p) for role, p in (rec.files or {}).items()}
    if files:
        _LOADED.put(_memo_key(rec.reader or rec.source, rec.env_id, files, rec.split_hint), files.values(),
                    _snapshot(loaded))


def forget_loaded() -> None:
    """Drop the kept scene (before loading another: one scene in memory at a time)."""
    _LOADED.clear()
