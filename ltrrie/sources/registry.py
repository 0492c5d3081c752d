"""Scene sources by name: the built-in ``hm3d``, ``mp3d`` and ``generic``, plus any registered under the
Python entry-point group ``ltrrie.sources`` (imported lazily, on first use).

A source is a module or object with ``NAME``, ``discover(root) -> Iterator[SceneRef]`` and
``ref_from_files(env_id, files, split_hint=None) -> SceneRef`` (what :func:`load_scene` uses to read a scene
again from the files a ``scene.json`` names). ``SceneRef.load()`` returns a :class:`LoadedScene`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Union

from ltrrie.core.errors import InputError
from ltrrie.core.plugins import Registry
from ltrrie.core.records import Scene
from ltrrie.sources.base import LoadedScene

ENTRY_POINT_GROUP = "ltrrie.sources"
BUILTIN = {"hm3d": "ltrrie.sources.hm3d", "mp3d": "ltrrie.sources.mp3d", "generic": "ltrrie.sources.generic"}
# ``scan --source auto`` tries these in order; a later source skips folders an earlier one claimed.
AUTO_ORDER = ("hm3d", "mp3d", "generic")


SOURCES = Registry("scene source", ENTRY_POINT_GROUP, BUILTIN, requires=("discover", "ref_from_files"))


def discover(root, source: str = "auto") -> list:
    """Scene references (:class:`SceneRef`) under ``root``. ``auto``: hm3d, mp3d, then plug-in sources, then
    ``generic`` (loose mesh files) only outside the folders an earlier source claimed."""
    root = Path(root)
    if not root.exists():
        raise InputError(root, "not found")
    if source != "auto":
        return list(SOURCES.get(source).discover(root))
    names = [n for n in AUTO_ORDER if n != "generic"] + [n for n in SOURCES.names() if n not in AUTO_ORDER]
    refs, claimed = [], []
    for name in names:
        for ref in SOURCES.get(name).discover(root):
            refs.append(ref)
            claimed.append(Path(ref.path) if Path(ref.path).is_dir() else Path(ref.path).parent)
            claimed += [Path(p).parent for p in ref.files.values()]
    refs += list(SOURCES.get("generic").discover(root, exclude=claimed))
    return refs


def load_scene(scene: Union[Scene, dict, str, Path]) -> LoadedScene:
    """Load a scene again from the files its record names (``scene.files``).

    ``scene`` is a Scene record, its dict, or the path of a ``scene.json``. The returned record is the one given
    (the authoritative scene.json, floors and object classes included) when it has objects or floors; otherwise
    the freshly loaded one.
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
    src = SOURCES.get(scene.source)
    ref = src.ref_from_files(scene.env_id, dict(scene.files), scene.split_hint)
    loaded = ref.load()
    if scene.objects or scene.floors:
        loaded.extras.setdefault("loaded_record", loaded.record)
        loaded.record = scene
    return loaded
