"""Demo MP3D homes in the Matterport3DSimulator's layout: skybox panoramas at connectivity viewpoints (conventions
in :mod:`ltrrie.sources.formats.skybox`), so the ``mp3d-panoramas`` source, the ``skybox`` renderer and the box
detectors run end to end without the licensed scans.

From a demo home written in the habitat layout (``<scan>.glb``, ``.house``, ``_semantic.ply``) and loaded,
:func:`write_panorama_scan` writes

    ROOT/v1/scans/<scan>/matterport_skybox_images/<pano>_skybox<i>_sami.jpg   six faces, rendered by the raycast
                                                                              renderer through each face's camera
    ROOT/v1/scans/<scan>/house_segmentations/<scan>.house                     the home's .house
    ROOT/v1/scans/<scan>/house_segmentations/<scan>.ply                       the segmentation mesh (face_segment)
    ROOT/connectivity/<scan>_connectivity.json                                poses, included, visible,
                                                                              unobstructed, height

Panoramas stand on the navigable grid of each floor, at least ``spacing`` apart, the camera ``height`` above the
floor (1.45-1.6 m, a tripod), turned by a random yaw and tilted by up to half a degree as real poses are; one more
panorama per home, 0.2 m from another, is a duplicate marked ``included: false`` (real files have them).
``visible``: the line between the two cameras is clear; ``unobstructed``: visible, the same floor, at most
``max_edge`` apart and the line 0.3 m above the floor clear too. Same seed, same bytes.
"""
from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ltrrie.core.seeds import derive_seed
from ltrrie.sources.formats import skybox as sb
from ltrrie.sources.formats.connectivity import Panorama, connectivity_json

FACE_SIZE = 1024  # the release's face size
MAX_EDGE = 3.5  # metres: the longest navigable edge
LOW_RAY = 0.3  # the second line-of-sight check, this far above the floor


@dataclass
class DemoPanorama:
    image_id: str
    floor_index: int
    pose: list  # 16 numbers, row major
    height: float
    included: bool


def _pano_id(rng: np.random.Generator) -> str:
    return "".join("0123456789abcdef"[i] for i in rng.integers(16, size=32))


def _pose(position, yaw: float, tilt_x: float, tilt_z: float) -> np.ndarray:
    """Connectivity pose: face 3 (the frame's z) along world heading ``yaw`` (radians from +x towards +y), y down,
    then small tilts about the frame's x and z axes."""
    z = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    y = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    R = np.stack([x, y, z], axis=1)
    cx, sx, cz, sz = math.cos(tilt_x), math.sin(tilt_x), math.cos(tilt_z), math.sin(tilt_z)
    R = R @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]) @ np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = position
    return T


def place_panoramas(loaded, seed: int, spacing: float = 2.0, per_floor: int = 6) -> list:
    """(floor index, floor point (3,), camera height) of the panoramas of each floor of a loaded demo home: grid
    points at least ``spacing`` apart, in a seeded order, at most ``per_floor`` per floor."""
    from ltrrie.geometry.navgrid import NavParams, navigable_grid
    from ltrrie.geometry.raycast import Caster

    caster = Caster(loaded.color)
    out = []
    for floor in loaded.record.floors:
        grid = navigable_grid(loaded, floor, NavParams(spacing=0.5), caster)
        rng = np.random.default_rng(derive_seed(seed, "panoramas", str(floor.index)))
        chosen: list = []
        for i in rng.permutation(len(grid.points)):
            p = grid.points[i]
            if all(np.linalg.norm(p[:2] - q[:2]) >= spacing for q in chosen):
                chosen.append(p)
            if len(chosen) >= per_floor:
                break
        for p in chosen:
            out.append((floor.index, np.asarray(p, float), float(rng.uniform(1.45, 1.6))))
    return out


def segmentation_ply(vertices: np.ndarray, colors, faces: np.ndarray, segment: np.ndarray,
                     category: np.ndarray) -> bytes:
    """``house_segmentations/<scan>.ply`` (binary little-endian): vertex x, y, z, red, green, blue; face
    vertex_indices, face_material, face_segment, face_category."""
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(vertices)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {len(faces)}\n"
        "property list uchar int vertex_indices\nproperty int face_material\nproperty int face_segment\n"
        "property int face_category\nend_header\n"
    ).encode("ascii")
    vdt = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
    v = np.empty(len(vertices), vdt)
    v["p"] = vertices
    v["c"] = colors if colors is not None else 128
    fdt = np.dtype([("n", "u1"), ("v", "<i4", 3), ("m", "<i4"), ("s", "<i4"), ("k", "<i4")])
    f = np.empty(len(faces), fdt)
    f["n"], f["v"], f["m"], f["s"], f["k"] = 3, faces, 0, segment, category
    return header + v.tobytes() + f.tobytes()


def _connectivity(loaded, panos: list, floors_z: list) -> tuple[np.ndarray, np.ndarray]:
    """(visible, unobstructed) between every pair of panoramas: a clear line between the cameras; and also 0.3 m
    above the floor, on one floor, at most ``MAX_EDGE`` apart."""
    from ltrrie.geometry.raycast import Caster

    caster = Caster(loaded.color)
    n = len(panos)
    cams = np.array([np.asarray(p.pose)[:3, 3] for p in panos])
    low = cams.copy()
    low[:, 2] = np.array(floors_z) + LOW_RAY
    vis = np.zeros((n, n), bool)
    free_low = np.zeros((n, n), bool)
    for src, out in ((cams, vis), (low, free_low)):
        o = np.repeat(src, n, axis=0)
        d = np.tile(src, (n, 1)) - o
        t = caster.cast(o, d).t.reshape(n, n)
        out[:] = t >= 1.0 - 1e-4  # nothing before the other camera (t = 1 reaches it)
    np.fill_diagonal(vis, False)
    dist = np.linalg.norm(cams[:, None, :2] - cams[None, :, :2], axis=-1)
    same_floor = np.array([[a.floor == b.floor for b in panos] for a in panos])
    unob = vis & free_low & same_floor & (dist <= MAX_EDGE)
    return vis, unob


@dataclass
class _Pano:
    image_id: str
    pose: np.ndarray
    height: float
    floor: int
    included: bool


def write_panorama_scan(loaded, scan: str, root, seed: int, face_size: int = FACE_SIZE, spacing: float = 2.0,
                        per_floor: int = 6, quality: int = 95) -> tuple[dict, list]:
    """Write the panorama layout of a loaded demo MP3D home (habitat files in ``loaded.record.files``) under
    ``root``; returns (files by role, [DemoPanorama])."""
    from ltrrie.stages.render.raycast import RaycastBackend

    root = Path(root)
    rng = np.random.default_rng(derive_seed(seed, "panorama-poses", scan))
    places = place_panoramas(loaded, seed, spacing, per_floor)
    if not places:
        raise RuntimeError(f"{scan}: no navigable point for a panorama")
    panos = []
    for floor, p, h in places:
        pose = _pose(p + [0.0, 0.0, h], rng.uniform(-math.pi, math.pi), *np.radians(rng.uniform(-0.5, 0.5, 2)))
        panos.append(_Pano(_pano_id(rng), pose, h, floor, True))
    dup = panos[int(rng.integers(len(panos)))]  # a duplicate, as the released files have: excluded
    a = rng.uniform(-math.pi, math.pi)
    pose = dup.pose.copy()
    pose[:2, 3] += 0.2 * np.array([math.cos(a), math.sin(a)])
    panos.append(_Pano(_pano_id(rng), pose, dup.height, dup.floor, False))
    floors_z = [float(q.pose[2, 3] - q.height) for q in panos]
    vis, unob = _connectivity(loaded, panos, floors_z)

    scan_dir = root / "v1" / "scans" / scan
    sky = scan_dir / sb.SKYBOX_DIR
    seg = scan_dir / "house_segmentations"
    seg.mkdir(parents=True, exist_ok=True)
    backend = RaycastBackend(loaded)
    K = sb.face_intrinsics(face_size)
    for q in panos:
        faces = [backend.render(K, sb.face_camera_to_world(q.pose, i)).rgb for i in range(sb.FACE_COUNT)]
        sb.write_faces(sky, q.image_id, faces, quality)
    src = {k: Path(v) for k, v in loaded.record.files.items()}
    shutil.copyfile(src["house"], seg / f"{scan}.house")
    sem = loaded.semantic
    ids = np.asarray(sem.face_instance, np.int64)
    cat = object_categories(loaded.extras.get("house"))
    segment = np.where(ids > 0, ids - 1, -1)
    category = np.full(len(ids), -1, np.int64)  # the C index of the face's object (-1: none)
    if len(cat):
        category[ids > 0] = cat[ids[ids > 0] - 1]
    (seg / f"{scan}.ply").write_bytes(segmentation_ply(sem.mesh.vertices, sem.mesh.vertex_colors, sem.mesh.faces,
                                                       segment, category))
    records = [Panorama(image_id=q.image_id, index=k, pose=q.pose, included=q.included, visible=list(vis[k]),
                        unobstructed=list(unob[k]), height=round(q.height, 6)) for k, q in enumerate(panos)]
    conn_dir = root / "connectivity"
    conn_dir.mkdir(parents=True, exist_ok=True)
    conn = conn_dir / f"{scan}_connectivity.json"
    conn.write_text(json.dumps(connectivity_json(records)))
    files = {"connectivity": conn, "house": seg / f"{scan}.house", "segmentation_ply": seg / f"{scan}.ply",
             "skybox_dir": sky}
    truth = [DemoPanorama(q.image_id, q.floor, [float(x) for x in q.pose.reshape(-1)], float(q.height), q.included)
             for q in panos]
    return files, truth


def object_categories(house) -> np.ndarray:
    """The C index of every O line (by object index)."""
    if house is None:
        return np.zeros(0, np.int64)
    return np.array([o.category_index for o in house.objects], np.int64)


def panorama_home(home, root, seed: int, face_size: int = FACE_SIZE, per_floor: int = 6):
    """Turn a demo MP3D home just written in the habitat layout (``home.folder``) into the panorama layout under
    ``root`` (the habitat folder is removed): returns the home with its new folder, files and panoramas."""
    from dataclasses import replace

    from ltrrie.sources.mp3d import discover, load

    refs = [r for r in discover(home.folder) if r.env_id == home.env_id]
    loaded = load(refs[0])
    files, panos = write_panorama_scan(loaded, home.scene_id, root, seed, face_size, per_floor=per_floor)
    shutil.rmtree(home.folder)
    return replace(home, folder=Path(root) / "v1" / "scans" / home.scene_id, files=files, panoramas=panos)
