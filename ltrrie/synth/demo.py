"""Procedural demo homes written in the real on-disk formats of HM3D v0.2 and Matterport3D (habitat or original
layout).

``generate(out, hm3d=N, mp3d=M, seed=S, size="small"|"large") -> list[DemoHome]`` writes

    OUT/hm3d/<split>/NNNNN-<hash>/<hash>.glb, <hash>.semantic.glb, <hash>.semantic.txt
    OUT/mp3d/<scan>/<scan>.glb, <scan>.house, <scan>_semantic.ply
    (mp3d_layout="v1": OUT/mp3d/v1/scans/<scan>/matterport_mesh/<id>/<id>.obj + .mtl + JPEGs,
     house_segmentations/<scan>.house and <scan>.ply, as the original release)

and nothing else into those folders (the real layout only). The ground truth a test needs (number of floors,
floor heights, every object's id, raw name and box, what stands on or in what) is returned as
:class:`DemoHome` records instead. Same seed, same bytes.

Homes: one or two storeys (two-storey homes have a hall with a staircase and a stairwell upstairs), rooms from a
binary split of the footprint, walls with door openings and door frames, windows, pictures, floors and ceilings
(every structural part is an annotated object, as in HM3D), furniture of the receptacle classes built from boxes,
and small target objects placed on and in the furniture. ``small`` homes keep tests fast (tens of thousands of
triangles, 512 px textures); ``large`` ones (about a million triangles, 2048 px textures) are for benchmarks.
"""
from __future__ import annotations

import math
import string
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core.seeds import derive_seed
from ltrrie.synth import writers as wr
from ltrrie.synth.categories import MP3D_CATEGORIES
from ltrrie.synth.plan import HomeBuilder, Plan
from ltrrie.synth.mesh import MeshData
from ltrrie.synth.textures import NAMES as MATERIALS
from ltrrie.synth.textures import make_textures

SIZES = {
    # cell: subdivision of every rectangle (metres); None: chosen to reach `triangles`
    "small": {"texture": 512, "cell": 0.3, "triangles": None},
    "large": {"texture": 2048, "cell": None, "triangles": 1_000_000},
}
HM3D_SPLITS = {"train": (0, 799), "val": (800, 899), "test": (900, 999)}
SPLIT_CYCLE = ("train", "val", "train", "test")
ID_CHARS = string.ascii_letters + string.digits


@dataclass
class DemoObject:
    """One annotated object of a demo home.

    instance_id: the id the loaders report: HM3D the semantic.txt id, MP3D the .house O index + 1.
    raw_name: as written in the files (HM3D spelling; MP3D with spaces, the .house writes them with #).
    key: the generator's own name for it (e.g. "lower kitchen cabinet" for "Kitchen  Cabinet, Lower").
    kind: structure | receptacle | target | other (what the generator meant; the vocabulary decides the class).
    aabb: [[xmin, ymin, zmin], [xmax, ymax, zmax]] of its triangles, world frame (Z up, metres).
    obb: (centre, axes as rows, half extents) as the .house O line writes it; relation: ("on"|"in", receptacle id).
    """

    instance_id: int
    raw_name: str
    key: str
    kind: str
    aabb: list
    obb: tuple
    region: int
    level: int
    relation: Optional[tuple[str, int]] = None
    color: Optional[str] = None  # HM3D: the RRGGBB hex of .semantic.txt
    triangles: int = 0


@dataclass
class DemoHome:
    source: str  # hm3d | mp3d
    scene_id: str  # HM3D hash or MP3D scan id (11 characters)
    env_id: str  # hm3d-NNNNN-<hash> | mp3d-<scan>
    split: Optional[str]
    folder: Path
    files: dict[str, Path]
    num_floors: int
    floor_heights: list[float]  # z of each storey's walkable floor
    storey_height: float
    ceiling_height: float  # above each storey's floor
    rooms: list[dict]  # region, level, kind, label, rect [x0, y0, x1, y1], z
    objects: list[DemoObject]
    triangle_count: int
    bounds: list
    seed: int
    texture_size: int
    stairs: Optional[list] = None  # footprint [x0, y0, x1, y1] of the flight, two-storey homes
    panoramas: Optional[list] = None  # the panorama layout's DemoPanorama records (ltrrie.synth.panoramas)

    def to_dict(self) -> dict:
        """JSON-ready ground truth (paths as strings)."""
        d = asdict(self)
        d["folder"] = str(self.folder)
        d["files"] = {k: str(v) for k, v in self.files.items()}
        return d

    def object(self, instance_id: int) -> DemoObject:
        return next(o for o in self.objects if o.instance_id == instance_id)

    def by_kind(self, kind: str) -> list[DemoObject]:
        return [o for o in self.objects if o.kind == kind]


def _random_id(rng: np.random.Generator, taken: set) -> str:
    while True:
        s = "".join(ID_CHARS[i] for i in rng.integers(len(ID_CHARS), size=11))
        if s not in taken and any(ch.isalpha() for ch in s):
            taken.add(s)
            return s


def _floors_for(source: str, k: int, rng: np.random.Generator) -> int:
    """HM3D homes alternate 1, 2, ... storeys and MP3D homes 2, 1, ... so any two homes of a source differ."""
    if k < 2:
        return 1 + (k % 2 if source == "hm3d" else 1 - k % 2)
    return int(rng.integers(1, 3))


def generate(out, hm3d: int = 2, mp3d: int = 1, seed: int = 0, size: str = "small", mp3d_panoramas: bool = False,
             skybox_size: int = 1024, panoramas_per_floor: int = 6, mp3d_layout: str = "habitat") -> list[DemoHome]:
    """Write ``hm3d`` HM3D-layout and ``mp3d`` MP3D-layout homes under ``out``; returns their ground truth.
    ``mp3d_layout``: ``habitat`` (``OUT/mp3d/<scan>/``) or ``v1``, the original release's ``OUT/mp3d/v1/scans/<scan>/``
    (``matterport_mesh/<id>/<id>.obj``, ``house_segmentations/``).
    ``mp3d_panoramas``: the MP3D homes in the Matterport3DSimulator's layout instead of habitat's
    (``OUT/mp3d/v1/scans/<scan>/`` with skybox faces of ``skybox_size`` px, ``panoramas_per_floor`` panoramas per
    storey, ``OUT/mp3d/connectivity/``; see :mod:`ltrrie.synth.panoramas`)."""
    if size not in SIZES:
        raise ValueError(f"size must be one of {sorted(SIZES)}, not {size!r}")
    if mp3d_layout not in ("habitat", "v1"):
        raise ValueError(f"mp3d_layout must be habitat or v1, not {mp3d_layout!r}")
    out = Path(out)
    homes = []
    textures = Textures(SIZES[size]["texture"], derive_seed(seed, "demo-textures"))  # shared by the homes
    taken: set = set()
    numbers: set = set()
    for source, n in (("hm3d", hm3d), ("mp3d", mp3d)):
        for k in range(int(n)):
            home_seed = derive_seed(seed, "demo", source, str(k))
            id_rng = np.random.default_rng(derive_seed(seed, "demo-id", source, str(k)))
            scene_id = _random_id(id_rng, taken)
            if source == "hm3d":
                split = SPLIT_CYCLE[k % len(SPLIT_CYCLE)]
                lo, hi = HM3D_SPLITS[split]
                number = int(id_rng.integers(lo, hi + 1))
                while number in numbers:
                    number = lo + (number - lo + 1) % (hi - lo + 1)
                numbers.add(number)
                folder = out / "hm3d" / split / f"{number:05d}-{scene_id}"
                env_id = f"hm3d-{number:05d}-{scene_id}"
            else:
                v1 = mp3d_layout == "v1" and not mp3d_panoramas
                folder = out / "mp3d" / ("v1/scans" if v1 else "") / scene_id
                split, env_id = None, f"mp3d-{scene_id}"
            floors = _floors_for(source, k, id_rng)
            home = build_home(source, scene_id, env_id, split, folder, home_seed, size, floors, textures,
                              mp3d_layout="v1" if source == "mp3d" and v1 else "habitat")
            if source == "mp3d" and mp3d_panoramas:
                from ltrrie.synth.panoramas import panorama_home

                home = panorama_home(home, out / "mp3d", home_seed, skybox_size, panoramas_per_floor)
            homes.append(home)
    return homes


def build_home(source: str, scene_id: str, env_id: str, split, folder: Path, seed: int, size: str,
               num_floors: int, textures: Optional["Textures"] = None, mp3d_layout: str = "habitat") -> DemoHome:
    """Generate and write one home; ``textures`` default to a set drawn from ``seed``; ``mp3d_layout``: habitat
    or v1 (an MP3D home's files, in ``folder``)."""
    cfg = SIZES[size]
    rng = np.random.default_rng(seed)
    hb = HomeBuilder(rng, source, size, num_floors)
    plan = hb.build()
    cell = cfg["cell"] if cfg["cell"] is not None else hb.mb.cell_for(cfg["triangles"])
    meshes = hb.mb.build(cell, list(MATERIALS))
    if textures is None:
        textures = Textures(cfg["texture"], derive_seed(seed, "textures"))
    n_inst = len(plan.instances)
    lo, hi, tris, area = _instance_stats(meshes, n_inst)
    objects = []
    colors = _instance_colors(np.random.default_rng(derive_seed(seed, "colors")), n_inst) if source == "hm3d" else None
    for inst in plan.instances:
        c, axes, half = inst.obb
        objects.append(DemoObject(
            instance_id=inst.id, raw_name=inst.name, key=inst.key, kind=inst.kind,
            aabb=[[float(v) for v in lo[inst.id]], [float(v) for v in hi[inst.id]]],
            obb=([float(v) for v in c], [[float(v) for v in a] for a in axes], [float(v) for v in half]),
            region=inst.region, level=inst.level, relation=inst.relation,
            color=_hex(colors[inst.id]) if colors is not None else None, triangles=int(tris[inst.id])))
    allpos = np.concatenate([m.positions for m in meshes.values()])
    bounds = [allpos.min(0).astype(float).tolist(), allpos.max(0).astype(float).tolist()]
    if source == "hm3d":
        files = _write_hm3d(folder, scene_id, plan, meshes, textures, colors)
    else:
        write = _write_mp3d_v1 if mp3d_layout == "v1" else _write_mp3d
        files = write(folder, scene_id, plan, meshes, textures, objects, area, bounds)
    return DemoHome(
        source=source, scene_id=scene_id, env_id=env_id, split=split, folder=folder, files=files,
        num_floors=plan.num_floors, floor_heights=plan.floor_heights, storey_height=plan.storey_height,
        ceiling_height=plan.ceiling_height,
        rooms=[{"region": r.region, "level": r.level, "kind": r.kind, "label": r.label, "rect": list(r.rect), "z": r.z}
               for r in plan.rooms],
        objects=objects, triangle_count=int(sum(len(m.faces) for m in meshes.values())), bounds=bounds, seed=seed,
        texture_size=cfg["texture"], stairs=list(plan.stairs) if plan.stairs else None)


def _instance_stats(meshes: dict[str, MeshData], n: int):
    """Per instance id (0..n): bounding box of its triangles, triangle count and surface area."""
    lo = np.full((n + 1, 3), np.inf)
    hi = np.full((n + 1, 3), -np.inf)
    tris = np.zeros(n + 1, np.int64)
    area = np.zeros(n + 1)
    for m in meshes.values():
        order = np.argsort(m.instance, kind="stable")
        inst = m.instance[order]
        tri = m.positions[m.faces[order]]  # (F, 3, 3) float32: exact copies of the stored vertices
        ids, starts = np.unique(inst, return_index=True)
        lo[ids] = np.minimum(lo[ids], np.minimum.reduceat(tri.min(axis=1), starts))
        hi[ids] = np.maximum(hi[ids], np.maximum.reduceat(tri.max(axis=1), starts))
        tris += np.bincount(inst, minlength=n + 1)
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        a = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
        area += np.bincount(inst, weights=a, minlength=n + 1)
    return lo, hi, tris, area


def _instance_colors(rng: np.random.Generator, n: int) -> np.ndarray:
    """Distinct non-black sRGB colours, row 0 = black (id 0, unknown)."""
    out = [(0, 0, 0)]
    seen = {0}
    while len(out) <= n:
        v = int(rng.integers(1, 1 << 24))
        if v not in seen:
            seen.add(v)
            out.append((v >> 16, (v >> 8) & 255, v & 255))
    return np.array(out, np.uint8)


def _hex(c) -> str:
    return "%02X%02X%02X" % tuple(int(x) for x in c)


class Textures:
    """The material textures of a run (shared by its homes), each encoded to JPEG once."""

    def __init__(self, size: int, seed: int):
        self.images = make_textures(size, seed)
        self._jpeg: dict[str, bytes] = {}

    def jpeg(self, name: str) -> bytes:
        if name not in self._jpeg:
            self._jpeg[name] = wr.encode_image(self.images[name], "JPEG")
        return self._jpeg[name]


def _colour_images(textures: Textures, names: list[str]) -> list[tuple[bytes, str]]:
    return [(textures.jpeg(m), "image/jpeg") for m in names]


def _colour_glb(meshes: dict[str, MeshData], textures) -> bytes:
    names = list(meshes)
    prims = [{"positions": m.positions, "uv": m.uv, "faces": m.faces, "material": i} for i, m in enumerate(meshes.values())]
    return wr.glb_bytes(prims, _colour_images(textures, names), [(n, i) for i, n in enumerate(names)], semantic=False)


def _write_hm3d(folder: Path, h: str, plan: Plan, meshes, textures, colors: np.ndarray) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    files = {"glb": folder / f"{h}.glb", "semantic_glb": folder / f"{h}.semantic.glb",
             "semantic_txt": folder / f"{h}.semantic.txt"}
    wr.write_bytes(files["glb"], _colour_glb(meshes, textures))
    # two id atlas pages with different patch orders; primitives alternate between them
    n = len(colors)
    perm = np.concatenate([[0], 1 + np.random.default_rng(n).permutation(n - 1)])
    pages = [wr.id_atlas(colors, np.arange(n)), wr.id_atlas(colors, perm)]
    linear = wr.srgb_to_linear(colors / 255.0).astype(np.float32)
    prims = []
    for i, m in enumerate(meshes.values()):
        vinst = np.zeros(len(m.positions), np.int64)
        vinst[m.faces.reshape(-1)] = np.repeat(m.instance, 3)
        page = i % len(pages)
        prims.append({"positions": m.positions, "uv": pages[page][1][vinst], "faces": m.faces, "material": page,
                      "colors": linear[vinst]})
    images = [(wr.encode_image(img, "PNG"), "image/png") for img, _ in pages]
    wr.write_bytes(files["semantic_glb"], wr.glb_bytes(prims, images, [(f"semantic_{k}", k) for k in range(len(pages))],
                                                       semantic=True))
    rows = [(inst.id, _hex(colors[inst.id]), inst.name, inst.region) for inst in plan.instances]
    wr.write_bytes(files["semantic_txt"], wr.semantic_txt(rows).encode("utf-8"))
    return files


def _write_mp3d(folder: Path, scan: str, plan: Plan, meshes, textures, objects: list[DemoObject], area,
                bounds) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    files = {"glb": folder / f"{scan}.glb", "house": folder / f"{scan}.house",
             "semantic_ply": folder / f"{scan}_semantic.ply"}
    wr.write_bytes(files["glb"], _colour_glb(meshes, textures))
    ply = wr.semantic_ply(*_coloured_triangles(meshes, textures))
    wr.write_bytes(files["semantic_ply"], ply)
    wr.write_bytes(files["house"], house_text(scan, plan, objects, area, bounds).encode("ascii"))
    return files


def _write_mp3d_v1(folder: Path, scan: str, plan: Plan, meshes, textures, objects: list[DemoObject], area,
                   bounds) -> dict[str, Path]:
    """The original release's ``v1/scans/<scan>/``: ``matterport_mesh/<id>/<id>.obj`` (+ ``.mtl``, one JPEG per
    material), ``house_segmentations/<scan>.house`` and ``<scan>.ply`` (face_segment = the E line, which names the
    object)."""
    from ltrrie.sources.formats.house import parse_house
    from ltrrie.synth.panoramas import object_categories, segmentation_ply

    mesh_id = "".join("0123456789abcdef"[i] for i in np.random.default_rng(
        derive_seed(0, "matterport_mesh", scan)).integers(16, size=32))
    mesh_dir, seg = folder / "matterport_mesh" / mesh_id, folder / "house_segmentations"
    mesh_dir.mkdir(parents=True, exist_ok=True)
    seg.mkdir(parents=True, exist_ok=True)
    files = {"obj": mesh_dir / f"{mesh_id}.obj", "house": seg / f"{scan}.house",
             "segmentation_ply": seg / f"{scan}.ply"}
    obj, mtl, base = [f"mtllib {mesh_id}.mtl"], [], 1
    for k, (name, m) in enumerate(meshes.items()):
        tex = f"{mesh_id}_{k:03d}.jpg"
        wr.write_bytes(mesh_dir / tex, textures.jpeg(name))
        mtl += [f"newmtl {name}", "Ka 1 1 1", "Kd 1 1 1", f"map_Kd {tex}", ""]
        n = len(m.positions)
        obj += [f"usemtl {name}"] + [f"v {x:.6g} {y:.6g} {z:.6g}" for x, y, z in m.positions]
        obj += [f"vt {u:.6g} {1.0 - v:.6g}" for u, v in m.uv]  # OBJ's v points up, glTF's down
        obj += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in m.faces.astype(np.int64) + base]
        base += n
    files["obj"].write_text("\n".join(obj) + "\n", encoding="ascii")
    (mesh_dir / f"{mesh_id}.mtl").write_text("\n".join(mtl), encoding="ascii")
    wr.write_bytes(files["house"], house_text(scan, plan, objects, area, bounds).encode("ascii"))
    pos, col, faces, obj_index = _coloured_triangles(meshes, textures)
    cats = object_categories(parse_house(files["house"]))
    category = np.full(len(obj_index), -1, np.int64)  # the C index of the face's object (-1: none)
    category[obj_index >= 0] = cats[obj_index[obj_index >= 0]]
    wr.write_bytes(files["segmentation_ply"], segmentation_ply(pos, col, faces, obj_index, category))
    return files


def _coloured_triangles(meshes, textures):
    """(positions, vertex colours, faces, O index per face or -1) of all meshes together: the MP3D semantic and
    segmentation PLYs' triangles (vertex colours sampled from the textures)."""
    pos, col, faces, obj = [], [], [], []
    base = 0
    for name, m in meshes.items():
        tex = textures.images[name]
        th, tw = tex.shape[:2]
        u = np.mod(m.uv[:, 0], 1.0)
        v = np.mod(m.uv[:, 1], 1.0)
        col.append(tex[np.minimum((v * th).astype(int), th - 1), np.minimum((u * tw).astype(int), tw - 1)])
        pos.append(m.positions)
        faces.append(m.faces.astype(np.int64) + base)
        obj.append(np.where(m.instance > 0, m.instance - 1, -1))
        base += len(m.positions)
    return np.concatenate(pos), np.concatenate(col), np.concatenate(faces), np.concatenate(obj)


def house_text(scan: str, plan: Plan, objects: list[DemoObject], area, bounds) -> str:
    """The .house file (ASCII 1.1) in the field order of :mod:`ltrrie.sources.formats.house`."""
    L = wr.house_line
    rng = np.random.default_rng(derive_seed(0, "house", scan))
    z0s = plan.floor_heights
    W, D = plan.footprint
    rooms = plan.rooms
    levels, regions, portals, surfaces, verts, panos, images, cats, objs, segs = ([] for _ in range(10))
    (bx0, by0, bz0), (bx1, by1, bz1) = bounds
    for lv, z in enumerate(z0s):
        rs = [r for r in rooms if r.level == lv]
        top = z + plan.ceiling_height
        levels.append(L("L", lv, len(rs), "-", W / 2, D / 2, z, bx0, by0, z, bx1, by1, top, 0, 0, 0, 0, 0))
    for r in rooms:
        x0, y0, x1, y1 = r.rect
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        regions.append(L("R", r.region, r.level, 0, 0, r.label, cx, cy, r.z, x0, y0, r.z, x1, y1, r.ceiling,
                         plan.ceiling_height, 0, 0, 0, 0))
        surfaces.append(L("S", r.region, r.region, 0, r.label, cx, cy, r.z, 0, 0, 1, x0, y0, r.z, x1, y1, r.z, 0, 0, 0, 0, 0))
        for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
            verts.append(L("V", len(verts), r.region, r.label, x, y, r.z, 0, 0, 1, 0, 0, 0))
        pano = "".join("0123456789abcdef"[i] for i in rng.integers(16, size=32))
        pano = "a" + pano[1:]
        p = len(panos)
        pz = r.z + 1.55
        panos.append(L("P", pano, p, r.region, 0, cx, cy, pz, 0, 0, 0, 0, 0))
        for cam, pitch in enumerate((30.0, 0.0, -30.0)):
            for yaw_i in range(6):
                c2w = _camera_to_world(math.radians(yaw_i * 60.0), math.radians(pitch), (cx, cy, pz))
                K = (1076.0, 0, 640.0, 0, 1076.0, 512.0, 0, 0, 1)
                images.append(L("I", len(images), p, f"{pano}_i{cam}_{yaw_i}.jpg", cam, yaw_i,
                                *c2w.reshape(-1), *K, 1280, 1024, cx, cy, pz, 0, 0, 0, 0, 0))
    for d in plan.doors:
        portals.append(L("P", len(portals), d.rooms[0], d.rooms[1], "door", *d.box, 0, 0, 0, 0))
    cat_index: dict[str, int] = {}
    for o in objects:
        if o.raw_name not in cat_index:
            mapping, mpcat, mpname = MP3D_CATEGORIES[o.raw_name]
            cat_index[o.raw_name] = len(cats)
            cats.append(L("C", len(cats), mapping, o.raw_name.replace(" ", "#"), mpcat, mpname, 0, 0, 0, 0, 0))
        c, axes, half = o.obb
        k = o.instance_id - 1
        objs.append(L("O", k, o.region, cat_index[o.raw_name], *c, *axes[0], *axes[1], *half, 0, 0, 0, 0, 0, 0, 0, 0))
        (x0, y0, z0), (x1, y1, z1) = o.aabb
        segs.append(L("E", k, k, k, float(area[o.instance_id]), (x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2,
                      x0, y0, z0, x1, y1, z1, 0, 0, 0, 0, 0))
    header = L("H", scan, "house", len(images), len(panos), len(verts), len(surfaces), len(segs), len(objs), len(cats),
               len(regions), len(portals), len(levels), 0, 0, 0, 0, 0, bx0, by0, bz0, bx1, by1, bz1, 0, 0, 0, 0, 0)
    lines = ["ASCII 1.1", header] + levels + regions + portals + surfaces + verts + panos + images + cats + objs + segs
    return "\n".join(lines) + "\n"


def _camera_to_world(yaw: float, pitch: float, centre) -> np.ndarray:
    """4x4 camera-to-world, OpenGL camera axes (x right, y up, looking along -z)."""
    f = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    r = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    u = np.cross(r, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, u, -f, centre
    return m
