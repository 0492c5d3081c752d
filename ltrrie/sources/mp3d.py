"""Matterport3D scans in either layout: habitat's (as habitat-sim's MP3D scene dataset has them) and the original
release's (``v1/scans/<scan>/``, niessner/Matterport ``data_organization.md``).

- habitat ``<root>/<scan>/``: ``<scan>.glb`` (colour; Basis or plain textures), ``<scan>.house``,
  ``<scan>_semantic.ply`` (per-face ``object_id`` = the O-line index, -1 none).
- original ``v1/scans/<scan>/``: ``matterport_mesh/<id>/<id>.obj`` (+ .mtl, JPEG textures; colour),
  ``house_segmentations/<scan>.house`` and ``<scan>.ply`` (per-face segment -> E line -> object).

Instance id = O index + 1 (0 = none); raw category = the C line's category_mapping_name; the box is the O
line's oriented box (its axis-aligned hull in ``aabb``, the box itself in ``obb``). Floors come from the L lines.
All geometry is Z-up, metres, one frame.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.sources.base import LoadedScene, SceneRef, SemanticLayer, TexturedMesh, deferring_textures, find_folders
from ltrrie.sources.formats.gltf import check_geometry, load_mesh
from ltrrie.sources.formats.house import House, parse_house
from ltrrie.sources.hm3d import split_hint_for
from ltrrie.sources.mp3d_splits import SPLIT_OF
from ltrrie.sources.objects import make_object, scene_record
from ltrrie.sources.formats.ply import read_ply, triangles

NAME = "mp3d"
SCAN_RE = re.compile(r"^[A-Za-z0-9]{6,16}$")
_SEGMENT_NAMES = ("face_segment", "segment_id")


def env_id_for(scan: str) -> str:
    return f"mp3d-{scan}"


def _layout(d: Path) -> Optional[dict]:
    scan = d.name
    hab = {"glb": d / f"{scan}.glb", "house": d / f"{scan}.house", "semantic_ply": d / f"{scan}_semantic.ply",
           "navmesh": d / f"{scan}.navmesh"}
    hab = {k: v for k, v in hab.items() if v.exists()}
    if "house" in hab or "semantic_ply" in hab:  # a lone <name>/<name>.glb is a generic mesh, not a scan
        return hab
    if (d / "house_segmentations").is_dir() or (d / "matterport_mesh").is_dir():
        files = {}
        objs = sorted((d / "matterport_mesh").glob("*/*.obj")) if (d / "matterport_mesh").is_dir() else []
        if objs:
            files["obj"] = objs[0]
        for role, p in (("house", d / "house_segmentations" / f"{scan}.house"),
                        ("segmentation_ply", d / "house_segmentations" / f"{scan}.ply")):
            if p.exists():
                files[role] = p
        files.setdefault("obj_folder", d / "matterport_mesh")
        return files
    zips = {f"zip_{z.stem}": z for z in (d / "house_segmentations.zip", d / "matterport_mesh.zip") if z.exists()}
    if zips:  # the original download, not unzipped yet: found, so that loading says what to do
        return zips
    return None


def discover(root) -> Iterator[SceneRef]:
    for d, files in find_folders(Path(root), lambda d: _layout(d) if SCAN_RE.match(d.name) else None):
        yield SceneRef(env_id=env_id_for(d.name), source=NAME, path=d, files=files,
                       split_hint=split_hint_for(d / "x") or SPLIT_OF.get(d.name), loader=load)


def ref_from_files(env_id: str, files: dict, split_hint: Optional[str] = None) -> SceneRef:
    f = {k: Path(v) for k, v in files.items()}
    some = f.get("house") or f.get("glb") or next(iter(f.values()), None)
    if some is None:
        folder = Path(env_id.removeprefix("mp3d-"))
    else:
        folder = some.parents[1] if some.parent.name in ("house_segmentations", "matterport_mesh") else some.parent
    return SceneRef(env_id=env_id, source=NAME, path=folder, files=f, split_hint=split_hint, loader=load)


def load_semantic_ply(path, house: Optional[House], warnings: list) -> SemanticLayer:
    """``_semantic.ply``: vertex x,y,z,r,g,b; faces with ``object_id`` (O index, -1 none) -> ids O index + 1."""
    ply = read_ply(path)
    if "vertex" not in ply or "face" not in ply:
        raise InputError(path, "the PLY needs 'vertex' and 'face' elements")
    v, f = ply["vertex"], ply["face"]
    for k in ("x", "y", "z"):
        if k not in v:
            raise InputError(path, f"vertex property {k!r} missing")
    lists = f.get("vertex_indices", f.get("vertex_index"))
    if lists is None:
        raise InputError(path, "face property 'vertex_indices' missing")
    if "object_id" not in f:
        raise InputError(path, "face property 'object_id' missing (a Matterport3D _semantic.ply has one)")
    verts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    tri, src = triangles(path, lists)
    ids = np.asarray(f["object_id"], np.int64)[src] + 1
    return _semantic_layer(path, verts, tri, ids, v, house, warnings)


def load_segmentation_ply(path, house: House, warnings: list) -> SemanticLayer:
    """``house_segmentations/<scan>.ply``: per-face segment id -> the E line with that id -> its object."""
    ply = read_ply(path)
    if "vertex" not in ply or "face" not in ply:
        raise InputError(path, "the PLY needs 'vertex' and 'face' elements")
    v, f = ply["vertex"], ply["face"]
    lists = f.get("vertex_indices", f.get("vertex_index"))
    seg_name = next((n for n in _SEGMENT_NAMES if n in f), None)
    if lists is None or seg_name is None:
        raise InputError(path, "faces need 'vertex_indices' and 'face_segment' (or 'segment_id')")
    verts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    tri, src = triangles(path, lists)
    seg = np.asarray(f[seg_name], np.int64)[src]
    s2o = house.segment_to_object()
    if s2o:
        keys = np.array(sorted(s2o), np.int64)
        vals = np.array([s2o[k] for k in keys], np.int64) + 1
        pos = np.searchsorted(keys, seg).clip(0, len(keys) - 1)
        ids = np.where(keys[pos] == seg, vals[pos], 0)
    else:
        ids = np.zeros(len(seg), np.int64)
    return _semantic_layer(path, verts, tri, ids, v, house, warnings)


def _semantic_layer(path, verts, tri, ids, v, house, warnings) -> SemanticLayer:
    colors = np.stack([v[c] for c in ("red", "green", "blue")], axis=1).astype(np.uint8) \
        if all(c in v for c in ("red", "green", "blue")) else None
    mesh = TexturedMesh(vertices=verts, faces=tri, vertex_colors=colors)
    check_geometry(path, mesh)
    if len(tri) and (tri.min() < 0 or tri.max() >= len(verts)):
        raise InputError(path, f"a face index points past the {len(verts)} vertices")
    ids = np.where(ids < 0, 0, ids)
    if house is not None:
        bad = ids > len(house.objects)
        if bad.any():
            warnings.append(f"{path.name}: {int(bad.sum())} faces name objects beyond the "
                            f"{len(house.objects)} O lines of {house.path.name}; they get id 0")
            ids = np.where(bad, 0, ids)
    return SemanticLayer(mesh=mesh, face_instance=ids.astype(np.int32))


def _color_from_obj(path) -> TexturedMesh:
    from ltrrie.sources.generic import load_any_mesh

    return load_any_mesh(path)


def house_objects(house: House) -> list:
    levels = {lv.index: k for k, lv in enumerate(sorted(house.levels, key=lambda lv: lv.position[2]))}
    out = []
    for o in house.objects:
        raw = house.category_name(o.category_index) or "unknown"
        lvl = house.object_level(o)
        out.append(make_object(o.index + 1, raw, o.aabb(), obb=o.obb(),
                               region_id=o.region_index if o.region_index >= 0 else None,
                               floor_index=levels.get(lvl) if lvl is not None else None))
    return out


def load(ref: SceneRef) -> LoadedScene:
    files = {k: Path(v) for k, v in ref.files.items()}
    folder = Path(ref.path)
    scan = ref.env_id.removeprefix("mp3d-")
    warnings: list = []
    used: dict = {}
    zipped = [p for k, p in sorted(files.items()) if k.startswith("zip_")]
    if zipped and "house" not in files:
        raise InputError(zipped[0], f"the scan is still zipped: unzip {' and '.join(p.name for p in zipped)} in "
                                    f"{folder} (they hold the .house file and the mesh)")
    if "house" not in files:
        where = folder / "house_segmentations" if "obj" in files or "obj_folder" in files else folder
        raise InputError(where / f"{scan}.house", "missing: the scan has no .house file")
    house = parse_house(files["house"])
    used["house"] = files["house"]
    warnings += house.warnings
    if "glb" in files:
        color, g = load_mesh(files["glb"], decode_textures="background" if deferring_textures() else True)
        warnings += g.warnings
        check_geometry(files["glb"], color)
        used["glb"] = files["glb"]
    elif "obj" in files:
        color = _color_from_obj(files["obj"])
        check_geometry(files["obj"], color)
        used["obj"] = files["obj"]
    else:
        hint = (f"{scan}.glb" if "semantic_ply" in files or "house" in files and files["house"].parent == folder
                else "matterport_mesh/<id>/<id>.obj (unzip matterport_mesh.zip?)")
        raise InputError(folder / hint.split(" ")[0], f"missing: no colour mesh ({hint})")
    semantic = None
    if "semantic_ply" in files:
        semantic = load_semantic_ply(files["semantic_ply"], house, warnings)
        used["semantic_ply"] = files["semantic_ply"]
    elif "segmentation_ply" in files:
        semantic = load_segmentation_ply(files["segmentation_ply"], house, warnings)
        used["segmentation_ply"] = files["segmentation_ply"]
    else:
        warnings.append(f"{scan}: no _semantic.ply / segmentation .ply: objects have boxes but no per-face ids")
    objects = house_objects(house)
    record = scene_record(ref.env_id, NAME, scan, color, objects, used, split_hint=ref.split_hint,
                          has_semantics=semantic is not None, floors=house.floors())
    return LoadedScene(record=record, color=color, semantic=semantic, extras={"house": house, "warnings": warnings})
