"""In-memory scene geometry shared by the loaders (producers) and the floors/viewpoints/renderer (consumers).

Every loader returns a :class:`LoadedScene`: the colour mesh (what RGB comes from), an optional semantic layer
(what instance ids come from; it may be a different mesh, as HM3D's ``.semantic.glb`` and MP3D's
``_semantic.ply`` are), and the :class:`ltrrie.records.Scene` record. All geometry is in the world frame of
:mod:`ltrrie.geometry.frames` (Z up, metres).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Optional

import numpy as np

from ..records import Scene


@dataclass
class TexturedMesh:
    """A triangle soup with optional textures.

    uv: per-vertex texture coordinates in the glTF/image convention *after* trimesh's flip, i.e. OpenGL style:
        u to the right, v **up**, (0, 0) = bottom-left of the image. Texel of (u, v) in a texture of shape (H, W):
        col = u * W, row = (1 - v) * H.
    face_texture: per-face index into ``textures`` (-1: untextured, use vertex/face colours or grey).
    textures: images as uint8 arrays (H, W, 3), row 0 = top of the image, sRGB.
    vertex_colors: (N, 3) uint8 sRGB, optional. face_colors: (M, 3) uint8 sRGB, optional.
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: Optional[np.ndarray] = None
    face_texture: Optional[np.ndarray] = None
    textures: list = field(default_factory=list)
    vertex_colors: Optional[np.ndarray] = None
    face_colors: Optional[np.ndarray] = None

    @property
    def triangle_count(self) -> int:
        return int(len(self.faces))

    def bounds(self) -> np.ndarray:
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


@dataclass
class SemanticLayer:
    """Where instance ids come from.

    Either ``face_instance`` (per-face ids, MP3D ``_semantic.ply`` / generic labels) or ``id_textures`` (per-texel
    ids decoded from the colour-coded HM3D ``.semantic.glb`` texture; sample with nearest-texel lookup at the pixel's
    own UV, using ``mesh.uv`` and ``mesh.face_texture``). 0 means no object.
    """

    mesh: TexturedMesh
    face_instance: Optional[np.ndarray] = None
    id_textures: Optional[list] = None  # list of (H, W) int32 arrays, parallel to mesh.textures
    # HM3D only: one id per face voted from id-texture samples at the centroid and inset corners. An estimate
    # for picking an instance's faces (boxes, per-object ray casting); pixels must use ``id_textures``.
    face_instance_estimate: Optional[np.ndarray] = None


def texel_index(uv: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Nearest texel (row, col) of OpenGL-style ``uv`` (v up, as stored in TexturedMesh.uv) in an (H, W) image.

    col = floor(u * W), row = floor((1 - v) * H), wrapped (glTF's default REPEAT sampler); no filtering.
    """
    uv = np.asarray(uv)
    col = np.floor(uv[..., 0] * width).astype(np.int64) % width
    row = np.floor((1.0 - uv[..., 1]) * height).astype(np.int64) % height
    return row, col


@dataclass
class LoadedScene:
    record: Scene
    color: TexturedMesh
    semantic: Optional[SemanticLayer] = None
    extras: dict = field(default_factory=dict)  # e.g. parsed .house for MP3D


@dataclass
class SceneRef:
    """A scene found on disk by a source's ``discover``; ``load()`` reads it."""

    env_id: str
    source: str
    path: Path  # the scene folder or main file
    files: dict  # role -> Path
    split_hint: Optional[str] = None
    loader: Optional[Callable[["SceneRef"], LoadedScene]] = None

    def load(self) -> LoadedScene:
        assert self.loader is not None
        return self.loader(self)


DiscoverFn = Callable[[Path], Iterator[SceneRef]]
