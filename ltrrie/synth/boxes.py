"""Small synthetic scenes built from boxes (trimesh primitives): fixtures for the floor, grid, viewpoint and renderer
tests, and the benchmark's stand-in when no demo home is at hand. Not a scene source; the demo homes of
:mod:`ltrrie.synth.demo` are the realistic ones."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ltrrie.core.records import Floor, Scene, SceneObject
from ltrrie.sources.base import LoadedScene, SemanticLayer, TexturedMesh


@dataclass
class Part:
    mesh: object  # trimesh.Trimesh
    instance_id: int
    raw_category: str
    class_: Optional[str] = None
    role: Optional[str] = None
    color: tuple = (180, 180, 180)


@dataclass
class SceneBuilder:
    parts: list = field(default_factory=list)
    next_id: int = 1

    def box(self, lo, hi, raw: str, class_: Optional[str] = None, role: Optional[str] = None,
            color=(180, 180, 180), subdivide: int = 0) -> int:
        import trimesh

        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        m = trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))
        for _ in range(subdivide):
            m = m.subdivide()
        iid = self.next_id
        self.next_id += 1
        self.parts.append(Part(m, iid, raw, class_, role, tuple(color)))
        return iid

    def build(self, env_id: str = "generic-synthetic", floors: Optional[list[Floor]] = None) -> LoadedScene:
        verts, faces, face_inst, face_col, objects = [], [], [], [], []
        off = 0
        for p in self.parts:
            v = np.asarray(p.mesh.vertices, dtype=np.float64)
            f = np.asarray(p.mesh.faces, dtype=np.int64) + off
            off += len(v)
            verts.append(v)
            faces.append(f)
            face_inst.append(np.full(len(f), p.instance_id, np.int32))
            face_col.append(np.tile(np.asarray(p.color, np.uint8), (len(f), 1)))
            objects.append(SceneObject(instance_id=p.instance_id, raw_category=p.raw_category, class_=p.class_,
                                       role=p.role, aabb=[v.min(0).tolist(), v.max(0).tolist()]))
        mesh = TexturedMesh(vertices=np.concatenate(verts), faces=np.concatenate(faces),
                            face_colors=np.concatenate(face_col))
        record = Scene(env_id=env_id, source="generic", scene_id=env_id.split("-", 1)[-1], floors=floors or [],
                       bounds=mesh.bounds().tolist(), triangle_count=mesh.triangle_count, has_semantics=True,
                       objects=objects)
        return LoadedScene(record=record, color=mesh,
                           semantic=SemanticLayer(mesh=mesh, face_instance=np.concatenate(face_inst)))


def box_house(storeys: int = 2, size=(8.0, 6.0), storey_height: float = 3.0, slab: float = 0.2,
              furniture: bool = True, subdivide: int = 0, roof: bool = True) -> LoadedScene:
    """A house of ``storeys`` storeys (floors at 0, 3, 6 m ... by default), each one room with four walls (a door
    gap in one), a table with a cup, a bed with a pillow, a shelf; stairs between storeys; a flat roof."""
    b = SceneBuilder()
    W, D = size
    t = 0.1  # wall thickness
    for k in range(storeys):
        z = k * storey_height
        b.box((0, 0, z - slab), (W, D, z), "floor", color=(150, 120, 90), subdivide=subdivide)
        top = z + storey_height - slab
        b.box((-t, -t, z), (0, D + t, top), "wall", color=(220, 220, 210), subdivide=subdivide)
        b.box((W, -t, z), (W + t, D + t, top), "wall", color=(220, 220, 210), subdivide=subdivide)
        b.box((0, D, z), (W, D + t, top), "wall", color=(210, 215, 220), subdivide=subdivide)
        b.box((0, -t, z), (W * 0.4, 0, top), "wall", color=(210, 215, 220), subdivide=subdivide)
        b.box((W * 0.4 + 1.0, -t, z), (W, 0, top), "wall", color=(210, 215, 220), subdivide=subdivide)
        if furniture:
            b.box((1.0 + 0.1 * k, 3.5, z), (2.2, 4.3, z + 0.75), "table", "table", "receptacle", (120, 80, 40))
            b.box((1.5, 3.8, z + 0.75), (1.58, 3.88, z + 0.85), "cup", "cup", "target", (200, 30, 30))
            b.box((5.5, 0.5, z), (7.5, 2.1, z + 0.5), "bed", "bed", "receptacle", (60, 90, 160))
            b.box((6.6, 0.7, z + 0.5), (7.3, 1.2, z + 0.65), "pillow", "pillow", "target", (230, 230, 240))
            b.box((7.6, 4.0, z), (7.95, 5.5, z + 1.8), "shelf", "shelf", "receptacle", (100, 70, 50))
        if k + 1 < storeys:
            # stairs along the left wall from this floor to the next: 0.3 m treads, rise storey_height / n
            n = 15
            rise = storey_height / n
            for i in range(n - 1):
                b.box((0.05 + 0.3 * i, 5.0, z + i * rise), (0.05 + 0.3 * (i + 1), 5.95, z + (i + 1) * rise), "stairs",
                      color=(140, 110, 80))
    if roof:
        z = storeys * storey_height
        b.box((-t, -t, z - slab), (W + t, D + t, z), "ceiling", color=(240, 240, 240), subdivide=subdivide)
    return b.build()


def write_generic(scene: LoadedScene, folder, stem: str = "house"):
    """A box scene as the generic source reads it: ``folder/<stem>.ply`` (face colours) with its per-face labels
    ``<stem>.labels.npy`` and their raw names ``<stem>.labels.json``; the mesh's path."""
    import json
    from pathlib import Path

    import trimesh

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mesh = folder / f"{stem}.ply"
    trimesh.Trimesh(scene.color.vertices, scene.color.faces, face_colors=scene.color.face_colors,
                    process=False).export(mesh)
    np.save(folder / f"{stem}.labels.npy", scene.semantic.face_instance)
    (folder / f"{stem}.labels.json").write_text(json.dumps({str(o.instance_id): o.raw_category
                                                            for o in scene.record.objects}))
    return mesh


def textured_quad(texture: np.ndarray, size: float = 2.0, z: float = 0.0) -> LoadedScene:
    """One textured square on the plane z, facing up, x and y in [0, size]: uv (0,0) at (0,0), u along +x, v along
    +y (image row 0 = v 1 = the +y edge, per :class:`TexturedMesh`)."""
    v = np.array([[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    mesh = TexturedMesh(vertices=v, faces=f, uv=uv, face_texture=np.zeros(2, np.int32), textures=[texture])
    rec = Scene(env_id="generic-quad", source="generic", scene_id="quad", triangle_count=2,
                bounds=mesh.bounds().tolist())
    return LoadedScene(record=rec, color=mesh)
