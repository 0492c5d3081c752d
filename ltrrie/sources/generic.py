"""Generic meshes: any file trimesh loads (obj, ply, off, stl, glb/gltf, ...), optionally labelled.

Labels: a per-face integer array ``<mesh>.labels.npy`` beside the mesh (or a path given), in the face order of
the loaded mesh (for a single-mesh file that is the file's order), 0 or negative = no object; and optionally a
JSON object ``<mesh>.labels.json`` mapping label id -> raw category name (``{"3": "chair"}``). Each label > 0 is
one object (instance id = the label), its box from its faces.

glb/gltf files go through :mod:`ltrrie.sources.formats.gltf` (node transforms only, Z-up kept, Basis textures); other
formats through trimesh with ``process=False`` (no merging or reordering). Vertices are taken as world (Z-up).
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable, Iterator, Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.sources.base import LoadedScene, SceneRef, SemanticLayer, TexturedMesh
from ltrrie.sources.formats.gltf import check_geometry, load_mesh as load_gltf_mesh
from ltrrie.sources.objects import instance_boxes, make_object, scene_record

NAME = "generic"
MESH_EXTENSIONS = (".obj", ".ply", ".glb", ".gltf", ".off", ".stl", ".dae", ".3mf")
# files that belong to another source's scene (a semantic twin, a compressed duplicate), never scenes themselves
_NOT_SCENES = (".semantic.glb", ".basis.glb", "_semantic.ply")


def _is_mesh_file(p: Path) -> bool:
    name = p.name.lower()
    return p.suffix.lower() in MESH_EXTENSIONS and not any(name.endswith(s) for s in _NOT_SCENES)


def discover(root, exclude: Iterable = ()) -> Iterator[SceneRef]:
    """Every mesh file under ``root`` (or ``root`` itself when it is a file), skipping folders in ``exclude``."""
    root = Path(root)
    excluded = [Path(e).resolve() for e in exclude]
    if root.is_file():
        paths = [root]
    else:
        paths = []
        for dirpath, dirnames, filenames in os.walk(root):
            d = Path(dirpath)
            rd = d.resolve()
            if any(rd == e or e in rd.parents for e in excluded):
                dirnames[:] = []
                continue
            dirnames[:] = sorted(n for n in dirnames if not n.startswith(".") and n != "__pycache__")
            paths += [d / f for f in sorted(filenames) if _is_mesh_file(d / f)]
    stems: dict[str, int] = {}
    for p in sorted(paths):
        stem = _slug(p.stem)
        stems[stem] = stems.get(stem, 0) + 1
        env = f"generic-{stem}" if stems[stem] == 1 else f"generic-{stem}-{stems[stem]}"
        yield ref_for(p, env)


def _slug(s: str) -> str:
    out = "".join(c if c.isalnum() or c in "-_." else "_" for c in s)
    return out or "mesh"


def _beside(p: Path, suffix: str) -> Optional[Path]:
    for c in (p.with_name(p.name + suffix), p.with_suffix(suffix)):  # room.obj.labels.npy or room.labels.npy
        if c.exists():
            return c
    return None


def ref_for(mesh_path, env_id: Optional[str] = None, labels=None, labels_json=None) -> SceneRef:
    """A generic scene for one mesh file; labels and names are found beside it unless given."""
    p = Path(mesh_path)
    files = {"mesh": p}
    lab = Path(labels) if labels else _beside(p, ".labels.npy")
    names = Path(labels_json) if labels_json else _beside(p, ".labels.json")
    if lab is not None:
        files["labels"] = lab
    if names is not None:
        files["labels_json"] = names
    return SceneRef(env_id=env_id or f"generic-{_slug(p.stem)}", source=NAME, path=p, files=files, loader=load)


def ref_from_files(env_id: str, files: dict, split_hint: Optional[str] = None) -> SceneRef:
    f = {k: Path(v) for k, v in files.items()}
    return SceneRef(env_id=env_id, source=NAME, path=f["mesh"], files=f, split_hint=split_hint, loader=load)


def trimesh_to_textured(obj) -> TexturedMesh:
    """Flatten a trimesh Trimesh or Scene (node transforms applied) into one TexturedMesh.

    trimesh's uv is already OpenGL-style (v up), the TexturedMesh convention; images become (H, W, 3) uint8.
    """
    import trimesh

    if isinstance(obj, trimesh.Trimesh):
        parts = [(obj, None)]
    elif isinstance(obj, trimesh.Scene):
        parts = []
        for node in obj.graph.nodes_geometry:
            T, gname = obj.graph[node]
            g = obj.geometry[gname]
            if isinstance(g, trimesh.Trimesh):
                parts.append((g, T))
    else:
        parts = []
    verts, faces, uvs, ftex, vcols, textures = [], [], [], [], [], []
    tex_ids: dict[int, int] = {}
    any_tex = any_col = False
    nv = 0
    for g, T in parts:
        v = np.asarray(g.vertices, np.float64)
        if T is not None and not np.allclose(T, np.eye(4)):
            v = v @ T[:3, :3].T + T[:3, 3]
        f = np.asarray(g.faces, np.int64)
        vis = g.visual
        slot, uv, col = -1, None, None
        if getattr(vis, "kind", None) == "texture" and getattr(vis, "uv", None) is not None:
            img = _material_image(vis.material)
            if img is not None:
                key = id(img)
                if key not in tex_ids:
                    tex_ids[key] = len(textures)
                    textures.append(np.ascontiguousarray(np.asarray(img.convert("RGB"), np.uint8)))
                slot, uv, any_tex = tex_ids[key], np.asarray(vis.uv, np.float32)[:, :2], True
            else:
                col = _material_color(vis.material, len(v))
        elif getattr(vis, "kind", None) in ("vertex", "face"):
            col = np.asarray(vis.vertex_colors, np.uint8)[:, :3]
        if col is not None:
            any_col = True
        verts.append(v)
        faces.append(f + nv)
        uvs.append(uv if uv is not None else np.zeros((len(v), 2), np.float32))
        ftex.append(np.full(len(f), slot, np.int32))
        vcols.append(col if col is not None else np.full((len(v), 3), 200, np.uint8))
        nv += len(v)
    if not faces:
        return TexturedMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    return TexturedMesh(
        vertices=np.concatenate(verts), faces=np.concatenate(faces),
        uv=np.concatenate(uvs) if any_tex else None, face_texture=np.concatenate(ftex) if any_tex else None,
        textures=textures, vertex_colors=np.concatenate(vcols) if (any_col or not any_tex) else None,
    )


def _material_image(mat):
    img = getattr(mat, "image", None)
    if img is None:
        img = getattr(mat, "baseColorTexture", None)
    return img


def _material_color(mat, n: int) -> np.ndarray:
    c = getattr(mat, "main_color", None)
    if c is None:
        c = np.array([200, 200, 200, 255], np.uint8)
    return np.broadcast_to(np.asarray(c, np.uint8)[:3], (n, 3)).copy()


def load_any_mesh(path) -> TexturedMesh:
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    if path.suffix.lower() in (".glb", ".gltf"):
        mesh, _ = load_gltf_mesh(path)
        return mesh
    import trimesh

    try:
        obj = trimesh.load(str(path), process=False)
    except Exception as e:  # trimesh raises many kinds; the user needs the file and the reason
        raise InputError(path, f"trimesh cannot load it ({type(e).__name__}: {e})") from None
    return trimesh_to_textured(obj)


def read_labels(path, n_faces: int) -> np.ndarray:
    path = Path(path)
    if not path.exists():
        raise InputError(path, "labels file not found")
    try:
        lab = np.load(path, allow_pickle=False)
    except Exception as e:
        raise InputError(path, f"not a .npy array ({e})") from None
    lab = np.asarray(lab).reshape(-1)
    if not np.issubdtype(lab.dtype, np.integer):
        raise InputError(path, f"labels must be integers, got {lab.dtype}")
    if len(lab) != n_faces:
        raise InputError(path, f"{len(lab)} labels for a mesh of {n_faces} triangles (one label per face)")
    return np.where(lab > 0, lab, 0).astype(np.int32)


def read_label_names(path) -> dict[int, str]:
    path = Path(path)
    if not path.exists():
        raise InputError(path, "labels JSON not found")
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
        return {int(k): str(v) for k, v in obj.items()}
    except (json.JSONDecodeError, ValueError, AttributeError) as e:
        raise InputError(path, f'expected a JSON object {{"<label id>": "<raw name>"}} ({e})') from None


def load(ref: SceneRef) -> LoadedScene:
    path = Path(ref.files["mesh"])
    mesh = load_any_mesh(path)
    check_geometry(path, mesh)
    semantic, objects = None, []
    if "labels" in ref.files:
        labels = read_labels(ref.files["labels"], mesh.triangle_count)
        names = read_label_names(ref.files["labels_json"]) if "labels_json" in ref.files else {}
        semantic = SemanticLayer(mesh=mesh, face_instance=labels)
        for iid, box in sorted(instance_boxes(mesh.vertices, mesh.faces, labels).items()):
            objects.append(make_object(iid, names.get(iid, f"label {iid}"), box))
    record = scene_record(ref.env_id, NAME, path.stem, mesh, objects, ref.files, split_hint=ref.split_hint,
                          has_semantics=semantic is not None)
    return LoadedScene(record=record, color=mesh, semantic=semantic)
