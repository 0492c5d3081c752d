"""Small synthetic environments in the BUILD layout, for tests and ``ltrrie bench pipeline`` when no renderer is
installed: a room of axis-aligned boxes (each a labelled instance), views ray cast with open3d into real
``views.jsonl`` + view files written by the view codec (:mod:`ltrrie.core.views`: JPEG, uint16 depth PNG, instance
PNG in ``uint16`` or, where an id exceeds 65535, ``rgb24``), plus the LoadedScene (semantic mesh with
per-face ids) that the semantic detector's geometry loader would return.

The default room is built so that its truths are known: a fully visible table, a cup on it that is tiny, a book
half hidden behind a panel, a bottle cut by the image border, a shelf and a sofa; optional depth defects (a no-hit
patch, a far-depth speckle) mark boxes the artifact filter must drop.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core import layout
from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov
from ltrrie.core.io import write_json, write_jsonl
from ltrrie.core.records import Intrinsics, Scene, SceneObject, View


@dataclass
class Box:
    instance_id: int  # 0 = unlabelled structure (floor, walls, panels)
    lo: tuple
    hi: tuple
    raw: str = ""
    class_: Optional[str] = None
    role: Optional[str] = None


@dataclass
class Camera:
    position: tuple
    yaw_deg: float
    pitch_deg: float = 0.0


@dataclass
class DepthDefect:
    view: int
    rect: tuple  # x0, y0, x1, y1 pixels
    kind: str = "nohit"  # nohit: depth 0; far: depth 25 m in a checkerboard (a hole seen through)


def default_room() -> list[Box]:
    return [
        Box(0, (-1, -6, -0.02), (9, 6, 0.0), "floor"),
        Box(0, (8.0, -6, 0), (8.1, 6, 3.0), "wall"),
        Box(0, (-1.1, -6, 0), (-1.0, 6, 3.0), "wall"),
        Box(0, (-1, 6.0, 0), (9, 6.1, 3.0), "wall"),
        Box(0, (-1, -6.1, 0), (9, -6.0, 3.0), "wall"),
        Box(0, (-1, -6, 3.0), (9, 6, 3.02), "ceiling"),
        Box(1, (3.6, -0.7, 0.0), (4.4, 0.7, 0.75), "dining table", "table", "receptacle"),
        Box(2, (3.9, 0.3, 0.75), (3.96, 0.36, 0.83), "mug", "cup", "target"),
        Box(3, (3.0, -2.0, 0.6), (3.1, -1.2, 1.4), "books", "book", "target"),
        Box(0, (2.0, -1.65, 0.4), (2.05, -1.0, 1.6), "panel"),
        Box(4, (2.0, 1.7, 0.5), (2.4, 2.3, 1.6), "bottle", "bottle", "target"),
        Box(5, (6.0, -3.5, 0.0), (6.5, -2.3, 1.8), "bookshelf", "shelf", "receptacle"),
        Box(6, (6.5, 1.0, 0.0), (7.4, 3.0, 0.9), "couch", "sofa", "receptacle"),
        Box(7, (5.0, 2.9, 0.0), (5.4, 3.3, 0.5), "cushion", "pillow", "target"),
    ]


def default_cameras() -> list[Camera]:
    return [Camera((0.0, 0.0, 1.0), 0.0), Camera((0.0, 0.0, 1.0), 25.0), Camera((0.0, 0.0, 1.0), -25.0)]


def box_mesh(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[lo[0] if i & 4 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1], lo[2] if i & 1 == 0 else hi[2]]
                  for i in range(8)])
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def scene_mesh(boxes: list[Box]):
    """One mesh of all boxes and its per-face instance ids."""
    from ltrrie.sources.base import TexturedMesh

    vs, fs, ids = [], [], []
    n = 0
    for b in boxes:
        v, f = box_mesh(b.lo, b.hi)
        vs.append(v)
        fs.append(f + n)
        ids.append(np.full(len(f), b.instance_id))
        n += len(v)
    mesh = TexturedMesh(vertices=np.concatenate(vs), faces=np.concatenate(fs))
    return mesh, np.concatenate(ids)


@dataclass
class SyntheticEnv:
    env_id: str
    env_dir: Path
    scene: Scene
    boxes: list[Box]
    loaded: object = field(repr=False, default=None)

    def geometry_loader(self, scene: Scene):
        return self.loaded


def render(boxes: list[Box], cameras: list[Camera], width: int, height: int, hfov_deg: float = 90.0):
    """Ray cast instance ids and depth (z along the optical axis) for each camera; and RGB by instance."""
    from ltrrie.core.frames import pixel_rays
    from ltrrie.geometry.raycast import Caster

    mesh, face_ids = scene_mesh(boxes)
    caster = Caster(mesh)
    intr = intrinsics_from_hfov(width, height, hfov_deg)
    palette = np.random.default_rng(7).integers(40, 230, size=(max(b.instance_id for b in boxes) + 2, 3))
    out = []
    for cam in cameras:
        T = camera_to_world_from_yaw(cam.position, math.radians(cam.yaw_deg), math.radians(cam.pitch_deg))
        origins, dirs = pixel_rays(intr, T)
        hits = caster.cast(origins, dirs)
        hit = hits.hit
        prim = np.where(hit, hits.primitive, 0).astype(np.int64)
        ids = np.where(hit, face_ids[prim], 0).astype(np.int32)
        d_cam = dirs @ T[:3, :3]  # world -> camera directions (rotation inverse = transpose)
        depth = np.where(hit, hits.t * d_cam[..., 2], 0.0).astype(np.float32)
        shade = np.clip(np.abs(hits.normal @ np.array([0.3, 0.5, 0.8])), 0.3, 1.0)
        base = palette[ids.astype(np.int64)]
        base[~hit] = 0
        base[hit & (ids == 0)] = 150
        rgb = np.clip(base * np.where(hit, shade, 1.0)[..., None], 0, 255).astype(np.uint8)
        out.append({"camera_to_world": T, "ids": ids, "depth": depth, "rgb": rgb, "intr": intr})
    return out


def write_env(build, env_id: str = "synth-00000", boxes: Optional[list[Box]] = None,
              cameras: Optional[list[Camera]] = None, width: int = 320, height: int = 240, hfov_deg: float = 90.0,
              defects: Optional[list[DepthDefect]] = None, write_instances: bool = True,
              write_mesh: bool = True) -> SyntheticEnv:
    """Write ``scenes/<env_id>/`` (scene.json, views.jsonl, images/, depth/, instances/) under ``build``; with
    ``write_mesh`` also the room as a generic labelled mesh (``raw/<env_id>/room.ply`` + ``room.labels.npy``)
    named in ``scene.files``, so ``ltrrie.sources.load_scene`` reads the geometry back."""
    from ltrrie.core.views import write_view_files
    from ltrrie.sources.base import LoadedScene, SemanticLayer

    boxes = boxes if boxes is not None else default_room()
    cameras = cameras if cameras is not None else default_cameras()
    env = layout.env_dir(build, env_id)
    env.mkdir(parents=True, exist_ok=True)
    objects = [SceneObject(instance_id=b.instance_id, raw_category=b.raw, class_=b.class_, role=b.role,
                           aabb=[list(map(float, b.lo)), list(map(float, b.hi))]) for b in boxes if b.instance_id]
    mesh, face_ids = scene_mesh(boxes)
    files = {}
    if write_mesh:
        import trimesh

        raw = Path(build) / "raw" / env_id
        raw.mkdir(parents=True, exist_ok=True)
        trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(raw / "room.ply")
        np.save(raw / "room.labels.npy", face_ids.astype(np.int32))
        files = {"mesh": str((raw / "room.ply").resolve()), "labels": str((raw / "room.labels.npy").resolve())}
    scene = Scene(env_id=env_id, source="generic", scene_id=env_id, objects=objects, has_semantics=True,
                  triangle_count=int(len(mesh.faces)), bounds=mesh.bounds().tolist(), files=files)
    write_json(env / layout.SCENE_JSON, scene.to_dict())
    views = []
    for k, r in enumerate(render(boxes, cameras, width, height, hfov_deg)):
        depth = r["depth"].copy()
        for d in defects or []:
            if d.view != k:
                continue
            x0, y0, x1, y1 = d.rect
            if d.kind == "nohit":
                depth[y0:y1, x0:x1] = 0.0
            else:
                yy, xx = np.mgrid[y0:y1, x0:x1]
                patch = depth[y0:y1, x0:x1]
                patch[(yy + xx) % 2 == 0] = 25.0
        vid = f"{env_id}_v{k:03d}"
        files = write_view_files(env, vid, r["rgb"], depth, r["ids"] if write_instances else None)
        views.append(View(
            view_id=vid, env_id=env_id, viewpoint_id=f"{env_id}_p000", yaw_offset_deg=0.0,
            intrinsics=Intrinsics(**r["intr"]), camera_to_world=r["camera_to_world"].tolist(), width=width,
            height=height, **files, renderer="synthetic", no_hit_pixels=int((depth == 0).sum()),
        ))
    write_jsonl(env / layout.VIEWS, views)
    loaded = LoadedScene(record=scene, color=mesh, semantic=SemanticLayer(mesh=mesh, face_instance=face_ids))
    return SyntheticEnv(env_id, env, scene, boxes, loaded)
