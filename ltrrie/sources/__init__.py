"""Scene sources: hm3d, mp3d, generic (any trimesh mesh), demo (procedural generator); robot logs in ingest.

``load_scene(scene_record)`` reads a scanned scene again from the files its ``scene.json`` names;
``discover(root, source="auto")`` finds scenes; ``get_source(name)`` / ``known_sources()`` give the sources (built-in and the ``ltrrie.sources`` entry points).
"""
from ltrrie.sources.base import LoadedScene, SceneRef, SemanticLayer, TexturedMesh
from ltrrie.sources.registry import ENTRY_POINT_GROUP, UnknownSource, discover, get_source, known_sources, load_scene

__all__ = ["LoadedScene", "SceneRef", "SemanticLayer", "TexturedMesh", "load_scene", "get_source", "known_sources",
           "UnknownSource", "ENTRY_POINT_GROUP", "discover"]
