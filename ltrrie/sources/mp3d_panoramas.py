"""Matterport3D as the Matterport3DSimulator sees it: the skybox panoramas of each scan at its connectivity
viewpoints (peteanderson80/Matterport3DSimulator and the R2R / REVERIE connectivity files; conventions in
:mod:`ltrrie.sources.formats.skybox`).

A scan is a folder ``<scan>/`` (``v1/scans/<scan>/`` in the release) holding ``matterport_skybox_images/`` with the
six ``<pano>_skybox<i>_sami.jpg`` faces of each panorama (or the simulator's ``<pano>_skybox_small.jpg`` strip), and
where present ``house_segmentations/<scan>.house`` (objects, levels) and ``house_segmentations/<scan>.ply`` (the
segmentation mesh: per-face segment -> E line -> object, for instance ids and depth by ray casting). The viewpoints
are the ``included`` entries of ``connectivity/<scan>_connectivity.json``, from ``--connectivity DIR`` or the nearest
``connectivity/`` folder beside the scan or above it (up to the scanned root), as the simulator's repository keeps it.

Environment id ``mp3d-<scan>``; the scene record's ``source`` is ``mp3d`` (the dataset: MP3D-FC) and its ``reader``
``mp3d-panoramas``. Instance id = O index + 1, as for the mesh source. A broken connectivity entry, a panorama
without its skybox or with a face of the wrong size is reported (a warning naming the file and the panorama) and
left out; the other panoramas load. A scan none of whose panoramas loads is an error.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core.errors import InputError
from ltrrie.core.records import Floor
from ltrrie.sources.base import LoadedScene, SceneRef, TexturedMesh, find_folders
from ltrrie.sources.formats import skybox as sb
from ltrrie.sources.formats.connectivity import Connectivity, Panorama, connectivity_file, read_connectivity
from ltrrie.sources.formats.house import parse_house
from ltrrie.sources.hm3d import split_hint_for
from ltrrie.sources.mp3d import env_id_for, house_objects, load_segmentation_ply
from ltrrie.sources.mp3d_splits import SPLIT_OF
from ltrrie.sources.objects import scene_record

NAME = "mp3d-panoramas"
DATASET = "mp3d"  # the scene record's source: these are MP3D-FC environments
CONNECTIVITY_DIR = "connectivity"
SCAN_RE = re.compile(r"^[A-Za-z0-9]{6,16}$")
SKYBOX_ROLE = "skybox/"  # files roles of the faces: skybox/<file name>
STOREY_GAP = 1.5  # connectivity floors further apart than this (m) are two storeys (when there is no .house)


@dataclass
class PanoramaSource:
    """A connectivity panorama whose skybox is there: what the viewpoints and the skybox renderer read."""

    pano: Panorama
    skybox: sb.SkyboxFiles
    face_size: int
    kind: str  # faces | small


def _connectivity_for(d: Path, scan: str, root: Path, connectivity: Optional[Path]) -> Optional[Path]:
    if connectivity is not None:
        return connectivity_file(connectivity, scan)
    for a in [d, *d.parents]:
        p = connectivity_file(a / CONNECTIVITY_DIR, scan)
        if p.is_file():
            return p
        if a == root or a == a.parent:
            break
    return None


def _files(d: Path, scan: str, root: Path, connectivity: Optional[Path]) -> dict:
    files: dict = {}
    sky = d / sb.SKYBOX_DIR
    if sky.is_dir():
        files.update({f"{SKYBOX_ROLE}{p.name}": p for p in sorted(sky.iterdir())
                      if p.is_file() and p.suffix.lower() in (".jpg", ".jpeg")})
    elif (d / f"{sb.SKYBOX_DIR}.zip").is_file():
        files["zip_skybox"] = d / f"{sb.SKYBOX_DIR}.zip"
    c = _connectivity_for(d, scan, root, connectivity)
    if c is not None:
        files["connectivity"] = c
    for role, p in (("house", d / "house_segmentations" / f"{scan}.house"),
                    ("segmentation_ply", d / "house_segmentations" / f"{scan}.ply")):
        if p.is_file():
            files[role] = p
    files.setdefault("skybox_dir", sky)
    return files


def _is_scan(d: Path) -> bool:
    return bool(SCAN_RE.match(d.name)) and ((d / sb.SKYBOX_DIR).is_dir() or (d / f"{sb.SKYBOX_DIR}.zip").is_file())


class Options(BaseModel):
    """The source's settings (``ltrrie scan --connectivity DIR``, ``scenes[].connectivity`` of a build config)."""

    model_config = ConfigDict(extra="forbid")
    connectivity: Optional[str] = Field(None, description="folder of the <scan>_connectivity.json files (the "
                                        "simulator's connectivity/); default: a connectivity/ folder beside the scans "
                                        "or above them")


def discover(root, options: Optional[Options] = None) -> Iterator[SceneRef]:
    """Scans under ``root`` with a ``matterport_skybox_images/`` folder (or its zip, not unpacked yet)."""
    root = Path(root)
    conn = Path(options.connectivity) if options is not None and options.connectivity else None
    if conn is not None and not conn.is_dir():
        raise InputError(conn, "--connectivity: not a folder (the simulator's connectivity/ with "
                               "<scan>_connectivity.json files)")
    for d, _ in find_folders(root, lambda d: _is_scan(d) or None):
        files = _files(d, d.name, root, conn)
        if conn is not None:
            files.setdefault("connectivity", connectivity_file(conn, d.name))
        yield SceneRef(env_id=env_id_for(d.name), source=NAME, path=d, files=files,
                       split_hint=split_hint_for(d / "x") or SPLIT_OF.get(d.name), loader=load)


def ref_from_files(env_id: str, files: dict, split_hint: Optional[str] = None) -> SceneRef:
    f = {k: Path(v) for k, v in files.items()}
    faces = [p for k, p in f.items() if k.startswith(SKYBOX_ROLE)]
    sky = faces[0].parent if faces else f.get("skybox_dir", Path(env_id.removeprefix("mp3d-")) / sb.SKYBOX_DIR)
    return SceneRef(env_id=env_id, source=NAME, path=sky.parent, files=f, split_hint=split_hint, loader=load)


def read_panoramas(conn: Connectivity, skybox_dir: Path, warnings: list) -> tuple[list, dict]:
    """The included panoramas whose skybox is there and well formed, and counts; every panorama left out is a
    warning naming the file and the panorama."""
    counts = {"entries": conn.size, "broken_entries": len(conn.errors), "excluded": 0, "no_skybox": 0,
              "bad_skybox": 0, "panoramas": 0}
    warnings += [f"skipped: {e}" for e in conn.errors]
    out = []
    for p in conn.panoramas:
        if not p.included:
            counts["excluded"] += 1
            continue
        files = sb.find_skybox(skybox_dir, p.image_id)
        try:
            kind = files.use()
        except InputError as e:
            counts["no_skybox"] += 1
            warnings.append(f"skipped: {e} (connectivity {conn.path.name} names it)")
            continue
        try:
            size = sb.check_skybox(files)
        except InputError as e:
            counts["bad_skybox"] += 1
            warnings.append(f"skipped: {e}")
            continue
        out.append(PanoramaSource(pano=p, skybox=files, face_size=size, kind=kind))
    counts["panoramas"] = len(out)
    return out, counts


def segmentation_geometry(path) -> TexturedMesh:
    """The triangles of a segmentation PLY (vertex colours where it has them), without ids."""
    from ltrrie.sources.formats.gltf import check_geometry
    from ltrrie.sources.formats.ply import read_ply, triangles

    ply = read_ply(path)
    if "vertex" not in ply or "face" not in ply:
        raise InputError(path, "the PLY needs 'vertex' and 'face' elements")
    v, f = ply["vertex"], ply["face"]
    lists = f.get("vertex_indices", f.get("vertex_index"))
    if lists is None or not all(k in v for k in ("x", "y", "z")):
        raise InputError(path, "vertices need x, y, z and faces vertex_indices")
    tri, _ = triangles(path, lists)
    colors = np.stack([v[c] for c in ("red", "green", "blue")], axis=1).astype(np.uint8) \
        if all(c in v for c in ("red", "green", "blue")) else None
    mesh = TexturedMesh(vertices=np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64), faces=tri,
                        vertex_colors=colors)
    check_geometry(path, mesh)
    if len(tri) and (tri.min() < 0 or tri.max() >= len(mesh.vertices)):
        raise InputError(path, f"a face index points past the {len(mesh.vertices)} vertices")
    return mesh


def connectivity_floors(panoramas: list) -> list[Floor]:
    """Storeys from the panoramas' floor heights (pose z - height) when there is no .house: heights more than
    ``STOREY_GAP`` apart are different floors; each floor's height is the median of its panoramas'."""
    zs = sorted(p.pano.floor_z for p in panoramas if p.pano.floor_z is not None)
    if not zs:
        zs = sorted(float(p.pano.pose[2, 3]) - 1.5 for p in panoramas)
    groups: list[list[float]] = []
    for z in zs:
        if groups and z - groups[-1][-1] <= STOREY_GAP:
            groups[-1].append(z)
        else:
            groups.append([z])
    heights = [float(np.median(g)) for g in groups]
    floors = []
    for i, h in enumerate(heights):
        lo = h - 0.5
        hi = heights[i + 1] - 0.5 if i + 1 < len(heights) else h + 10.0
        floors.append(Floor(index=i, height=round(h, 4), z_min=round(lo, 4), z_max=round(hi, 4), source="given"))
    return floors


def load(ref: SceneRef) -> LoadedScene:
    files = {k: Path(v) for k, v in ref.files.items()}
    scan = ref.env_id.removeprefix("mp3d-")
    folder = Path(ref.path)
    if "zip_skybox" in files and not any(k.startswith(SKYBOX_ROLE) for k in files):
        raise InputError(files["zip_skybox"], f"the skyboxes are still zipped: unzip it so that "
                                              f"{folder / sb.SKYBOX_DIR}/ holds the <pano>_skybox<i>_sami.jpg faces")
    if "connectivity" not in files:
        raise InputError(folder.parent / CONNECTIVITY_DIR / f"{scan}_connectivity.json",
                         "missing: no connectivity file beside the scans (give --connectivity DIR, the "
                         "Matterport3DSimulator's connectivity/ folder)")
    warnings: list = []
    conn = read_connectivity(files["connectivity"])
    skybox_dir = files.get("skybox_dir") or folder / sb.SKYBOX_DIR
    faces = [p for k, p in files.items() if k.startswith(SKYBOX_ROLE)]
    if faces:
        skybox_dir = faces[0].parent
    panoramas, counts = read_panoramas(conn, skybox_dir, warnings)
    if not panoramas:
        first = next((w for w in warnings), None)
        why = f"; first: {first}" if first else ""
        raise InputError(files["connectivity"], f"no panorama of {scan} loads ({counts['entries']} entries, "
                                                f"{counts['excluded']} excluded){why}")
    used: dict = {"connectivity": files["connectivity"]}
    used.update({f"{SKYBOX_ROLE}{q.name}": q for p in panoramas
                 for q in (p.skybox.faces if p.kind == "faces" else [p.skybox.small])})
    house, semantic, objects = None, None, []
    if "house" in files:
        house = parse_house(files["house"])
        warnings += house.warnings
        used["house"] = files["house"]
        objects = house_objects(house)
    else:
        warnings.append(f"{scan}: no house_segmentations/{scan}.house: no objects (boxes come from a detector, "
                        f"e.g. reverie-bboxes)")
    if "segmentation_ply" in files and house is not None:
        semantic = load_segmentation_ply(files["segmentation_ply"], house, warnings)
        used["segmentation_ply"] = files["segmentation_ply"]
    elif house is not None:
        warnings.append(f"{scan}: no house_segmentations/{scan}.ply: no instance images or depth by ray casting")
    if semantic is not None:
        mesh = semantic.mesh
    elif "segmentation_ply" in files:  # without the .house its segments name no objects: geometry only
        mesh = segmentation_geometry(files["segmentation_ply"])
        used["segmentation_ply"] = files["segmentation_ply"]
        warnings.append(f"{files['segmentation_ply'].name}: geometry only (depth, line of sight, the geometry aim): "
                        f"without the .house file its segments name no objects")
    else:
        mesh = TexturedMesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), np.int64))
    floors = house.floors() if house is not None and house.levels else connectivity_floors(panoramas)
    record = scene_record(ref.env_id, DATASET, scan, mesh, objects, used, split_hint=ref.split_hint,
                          has_semantics=semantic is not None, floors=floors)
    record.reader = NAME
    if record.bounds is None:
        pos = np.array([p.pano.position for p in panoramas])
        record.bounds = [pos.min(0).tolist(), pos.max(0).tolist()]
    extras = {"house": house, "warnings": warnings, "panoramas": panoramas, "connectivity": conn,
              "panorama_counts": counts}
    if house is None:
        extras.pop("house")
    return LoadedScene(record=record, color=mesh, semantic=semantic, extras=extras)
