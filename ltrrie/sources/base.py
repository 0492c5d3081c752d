"""In-memory scene geometry shared by the loaders (producers) and the floors/viewpoints/renderer (consumers).

Every loader returns a :class:`LoadedScene`: the colour mesh (what RGB comes from), an optional semantic layer
(what instance ids come from; it may be a different mesh, as HM3D's ``.semantic.glb`` and MP3D's
``_semantic.ply`` are), and the :class:`ltrrie.core.records.Scene` record. All geometry is in the world frame of
:mod:`ltrrie.core.frames` (Z up, metres).
"""
from __future__ import annotations

import contextvars
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import numpy as np

from ltrrie.core.arrays import column_bounds
from ltrrie.core.records import Scene


@dataclass
class TexturedMesh:
    """A triangle soup with optional textures.

    uv: per-vertex texture coordinates in the glTF/image convention *after* trimesh's flip, i.e. OpenGL style:
        u to the right, v **up**, (0, 0) = bottom-left of the image. Texel of (u, v) in a texture of shape (H, W):
        col = u * W, row = (1 - v) * H.
    face_texture: per-face index into ``textures`` (-1: untextured, use vertex/face colours or grey).
    textures: images as uint8 arrays (H, W, 3), row 0 = top of the image, sRGB.
    vertex_colors: (N, 3) uint8 sRGB, optional. face_colors: (M, 3) uint8 sRGB, optional.
    texture_wrap: (len(textures), 2) wrap modes (u, v) per texture (WRAP_REPEAT, WRAP_CLAMP, WRAP_MIRROR: glTF's
        sampler wrapS / wrapT), optional: None = REPEAT on both axes (glTF's default).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: Optional[np.ndarray] = None
    face_texture: Optional[np.ndarray] = None
    textures: list = field(default_factory=list)
    vertex_colors: Optional[np.ndarray] = None
    face_colors: Optional[np.ndarray] = None
    texture_wrap: Optional[np.ndarray] = None

    @property
    def triangle_count(self) -> int:
        return int(len(self.faces))

    def wrap_of(self, texture: int) -> tuple[int, int]:
        """(u, v) wrap modes of one texture."""
        if self.texture_wrap is None:
            return WRAP_REPEAT, WRAP_REPEAT
        return int(self.texture_wrap[texture][0]), int(self.texture_wrap[texture][1])

    def bounds(self) -> np.ndarray:
        """``np.stack([vertices.min(axis=0), vertices.max(axis=0)])`` (:func:`column_bounds`)."""
        return column_bounds(self.vertices)

    def __getstate__(self) -> dict:
        """Pickled and copied with its textures decoded (the pending decodes' futures do not pickle)."""
        state = dict(self.__dict__)
        if state.pop("_pending_textures", None) is not None:
            state["_textures"] = self.textures
        return state


class PendingTextures:
    """The textures of a mesh still being decoded in background threads (:meth:`SceneRef.load` with
    ``defer_textures``): ``result()`` waits for them and returns the list of arrays, the same list every time; a
    decode that failed raises its error (the first failing image in the list's order, as decoding them in the
    foreground would)."""

    def __init__(self, finish: Callable[[], list]):
        self._finish = finish
        self._value: Optional[list] = None
        self._lock = threading.Lock()

    def result(self) -> list:
        with self._lock:
            if self._value is None:
                self._value = self._finish()
            return self._value


def _get_textures(self: TexturedMesh) -> list:
    state = self.__dict__
    pending = state.get("_pending_textures")
    if pending is not None:
        state["_textures"] = pending.result()
        state.pop("_pending_textures", None)
    return state["_textures"]


def _set_textures(self: TexturedMesh, value) -> None:
    state = self.__dict__
    if isinstance(value, PendingTextures):
        state["_pending_textures"], state["_textures"] = value, []
    else:
        state.pop("_pending_textures", None)
        state["_textures"] = value


# ``textures`` as a property: a mesh may be handed on while its textures are still decoding (the scan does not
# need them, the renderer does, and the decodes run while the scan's ray-casting structure is built); reading
# ``mesh.textures`` waits for them. Assigning a PendingTextures sets that up; assigning a list, the textures.
TexturedMesh.textures = property(_get_textures, _set_textures,
                                 doc="images as uint8 arrays (H, W, 3), row 0 = top of the image, sRGB")


def textures_pending(mesh) -> bool:
    """Whether ``mesh``'s textures are still being decoded (reading ``mesh.textures`` would wait for them)."""
    return getattr(mesh, "__dict__", {}).get("_pending_textures") is not None


def settle_textures(*meshes) -> None:
    """Wait for the meshes' background texture decodes; a decode that failed raises its error here."""
    for m in meshes:
        if m is not None:
            m.textures  # noqa: B018 (reading it waits for the decodes)


# The texture decodes a loader may leave running in the background (:meth:`SceneRef.load` with
# ``defer_textures``): None, or the list of PendingTextures started during that load.
_DEFERRED: contextvars.ContextVar = contextvars.ContextVar("ltrrie_deferred_textures", default=None)


def deferring_textures() -> bool:
    """Whether a loader may leave its colour textures decoding in the background (:meth:`SceneRef.load`)."""
    return _DEFERRED.get() is not None


def deferred(pending: PendingTextures) -> PendingTextures:
    """Note ``pending`` as started during the current deferred load (its error is raised first when the load
    fails)."""
    started = _DEFERRED.get()
    if started is not None:
        started.append(pending)
    return pending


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


# texture wrap modes per axis, as glTF samplers name them (wrapS: u, wrapT: v)
WRAP_REPEAT, WRAP_CLAMP, WRAP_MIRROR = 0, 1, 2
GLTF_WRAP = {10497: WRAP_REPEAT, 33071: WRAP_CLAMP, 33648: WRAP_MIRROR}  # REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT


def wrap_index(i: np.ndarray, n: int, mode: int = WRAP_REPEAT) -> np.ndarray:
    """Texel indices ``i`` (any integers) of an axis of ``n`` texels, wrapped by ``mode``."""
    i = np.asarray(i, dtype=np.int64)
    if mode == WRAP_CLAMP:
        return np.clip(i, 0, n - 1)
    if mode == WRAP_MIRROR:
        m = i % (2 * n)
        return np.where(m < n, m, 2 * n - 1 - m)
    return i % n


def texel_index(uv: np.ndarray, height: int, width: int,
                wrap: tuple[int, int] = (WRAP_REPEAT, WRAP_REPEAT)) -> tuple[np.ndarray, np.ndarray]:
    """Nearest texel (row, col) of OpenGL-style ``uv`` (v up, as stored in TexturedMesh.uv) in an (H, W) image.

    col = floor(u * W), row = floor((1 - v) * H), wrapped by the (u, v) modes (default: glTF's REPEAT); no
    filtering.
    """
    uv = np.asarray(uv)
    col = wrap_index(np.floor(uv[..., 0] * width), width, wrap[0])
    row = wrap_index(np.floor((1.0 - uv[..., 1]) * height), height, wrap[1])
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
    # other folders holding copies of this scene's files (HM3D's minival download repeats val's first scenes):
    # claimed with it, so that no later source takes them for another scene
    copies: tuple = ()

    def load(self, defer_textures: bool = False) -> LoadedScene:
        """The loaded scene. ``defer_textures``: the loader may leave the colour mesh's textures decoding in
        background threads (what the HM3D and MP3D glb loaders do), so that the caller's next work (the scan's
        floors, whose first ray cast builds the acceleration structure while holding the GIL) runs meanwhile;
        reading ``color.textures`` waits for them, :func:`settle_textures` raises a decode's error. When the load
        itself fails, a failed texture decode is raised first (the colour textures were decoded before the other
        files were read)."""
        assert self.loader is not None
        if not defer_textures:
            return self.loader(self)
        started: list = []
        token = _DEFERRED.set(started)
        try:
            return self.loader(self)
        except BaseException:
            for pending in started:
                pending.result()
            raise
        finally:
            _DEFERRED.reset(token)


DiscoverFn = Callable[[Path], Iterator[SceneRef]]


SKIP_DIRS = {".git", "__pycache__"}  # never searched for scenes (nor are hidden folders)


def find_folders(root: Path, claim: Callable[[Path], Any]) -> list[tuple[Path, Any]]:
    """``(folder, claim(folder))`` for each folder under ``root`` (``root`` included) that ``claim`` returns a value
    other than None for, sorted by folder name; a claimed folder is not searched further."""
    stack, found = [Path(root)], []
    while stack:
        d = stack.pop()
        value = claim(d)
        if value is not None:
            found.append((d, value))
            continue
        try:
            stack += sorted((e for e in d.iterdir() if e.is_dir() and e.name not in SKIP_DIRS
                             and not e.name.startswith(".")), reverse=True)
        except OSError:
            continue
    return sorted(found, key=lambda t: t[0].name)
