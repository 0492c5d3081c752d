"""Scene sources: hm3d, mp3d, generic (any trimesh mesh), demo (procedural generator); robot logs in ingest.

``load_scene(scene_record)`` reads a scanned scene again from the files its ``scene.json`` names;
``discover(root, source="auto")`` finds scenes; ``SOURCES`` (:class:`ltrrie.core.plugins.Registry`) knows the
sources, built in and from the ``ltrrie.sources`` entry points.
"""
from ltrrie.sources.base import LoadedScene, SceneRef, SemanticLayer, TexturedMesh
from ltrrie.sources.registry import SOURCES, discover, load_scene

__all__ = ["LoadedScene", "SceneRef", "SemanticLayer", "TexturedMesh", "SOURCES", "discover", "load_scene"]
