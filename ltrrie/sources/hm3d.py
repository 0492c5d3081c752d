"""HM3D v0.2 scenes (``NNNNN-<hash>/`` folders), read as the HM3D v0.2 release ships them (its glb and
semantic-annotation downloads, in the layout habitat-sim loads: matterport/habitat-matterport-3dresearch).

- colour: ``<hash>.glb`` (plain JPEG textures), or ``<hash>.basis.glb`` when the plain one is missing (Basis
  textures transcoded with opengl-basisu).
- identity: ``<hash>.semantic.txt`` (``<id>,<RRGGBB>,"<raw name>",<region>``, split on the double quotes) and
  ``<hash>.semantic.glb``, whose *texture colours* are the instance ids: each texture decodes to an (H, W) int32
  id image (colours not in the txt -> 0), sampled nearest-texel at a pixel's own UV by the renderer. Object
  boxes come from the faces, sampled at interior points, since one face's texels may show several instances.
- Vertices are Z-up in the files; only the files' own node transforms are applied.

A real download splits a scene over several trees (``hm3d-train-glb-v0.2/00000-x/``,
``hm3d-train-semantic-annots-v0.2/00000-x/``): folders with the same name are merged into one scene.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.sources.base import (SKIP_DIRS, LoadedScene, SceneRef, SemanticLayer, TexturedMesh,
                                 deferring_textures, texel_index)
from ltrrie.sources.formats.gltf import check_geometry, load_mesh
from ltrrie.sources.objects import instance_boxes, make_object, scene_record

NAME = "hm3d"
FOLDER_RE = re.compile(r"^(\d{5})-([A-Za-z0-9]{6,16})$")
SPLITS = ("train", "val", "test", "minival")
TXT_HEADER = "HM3D Semantic Annotations"
_LINE_HEAD = re.compile(r"^\s*(-?\d+)\s*,\s*([0-9A-Fa-f]{6})\s*,\s*$")
_LINE_TAIL = re.compile(r"^\s*,\s*(-?\d+)\s*$")


@dataclass
class TxtEntry:
    instance_id: int
    hex: str
    rgb: int  # packed 0xRRGGBB
    name: str
    region_id: int
    line: int


def env_id_for(folder_name: str) -> str:
    return f"hm3d-{folder_name}"


def split_hint_for(folder: Path) -> Optional[str]:
    """The split folder a scene sits in (its parent): ``train`` ... ``minival``, also within download names like
    ``hm3d-val-glb-v0.2``."""
    name = folder.parent.name.lower()
    if name in SPLITS:
        return name
    tokens = re.split(r"[-.]", name)
    return next((s for s in SPLITS if s in tokens), None)


def _iter_dirs(root: Path) -> Iterator[Path]:
    stack = [root]
    while stack:
        d = stack.pop()
        try:
            entries = sorted(d.iterdir())
        except OSError:
            continue
        for e in entries:
            if e.is_dir() and e.name not in SKIP_DIRS and not e.name.startswith("."):
                if FOLDER_RE.match(e.name):
                    yield e
                else:
                    stack.append(e)


def files_in(folder: Path, hash_: str) -> dict:
    roles = {
        "glb": f"{hash_}.glb",
        "basis_glb": f"{hash_}.basis.glb",
        "semantic_glb": f"{hash_}.semantic.glb",
        "semantic_txt": f"{hash_}.semantic.txt",
        "navmesh": f"{hash_}.basis.navmesh",
    }
    return {role: folder / fn for role, fn in roles.items() if (folder / fn).exists()}


def _folder_order(folder: Path) -> tuple:
    """Merged same-named folders in this order: a split's own folders before minival's (HM3D's minival download is
    a copy of val's first ten scenes: the scene is val's, and its files are taken from there), then by path."""
    return (split_hint_for(folder) == "minival", folder)


def discover(root) -> Iterator[SceneRef]:
    """Every ``NNNNN-<hash>/`` folder under ``root`` (or ``root`` itself), same-named folders merged (the split
    downloads of one scene, glb and semantic annotations apart; minival's copy of a val scene: the val one)."""
    root = Path(root)
    dirs = [root] if FOLDER_RE.match(root.name) else list(_iter_dirs(root))
    groups: dict[str, list[Path]] = {}
    for d in dirs:
        groups.setdefault(d.name, []).append(d)
    for name in sorted(groups):
        folders = sorted(groups[name], key=_folder_order)
        hash_ = FOLDER_RE.match(name).group(2)
        files: dict = {}
        for f in folders:
            for role, p in files_in(f, hash_).items():
                files.setdefault(role, p)
        main = files.get("glb") or files.get("basis_glb")
        path = main.parent if main else folders[0]
        yield SceneRef(env_id=env_id_for(name), source=NAME, path=path, files=files,
                       split_hint=next((h for h in map(split_hint_for, folders) if h), None), loader=load,
                       copies=tuple(f for f in folders if f != path))


def read_semantic_txt(path) -> list[TxtEntry]:
    """Parse ``.semantic.txt``; a malformed line raises InputError with the file and line number."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(path, f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    lines = text.splitlines()
    if not lines or TXT_HEADER not in lines[0]:
        raise InputError(path, f"line 1 should contain {TXT_HEADER!r}", 1)
    out, by_id, by_rgb = [], {}, {}
    for n, line in enumerate(lines[1:], 2):
        if not line.strip():
            continue
        first, last = line.find('"'), line.rfind('"')
        head = _LINE_HEAD.match(line[:first]) if first >= 0 else None
        tail = _LINE_TAIL.match(line[last + 1:]) if last > first else None
        if not (head and tail):
            raise InputError(path, f'expected <instance id>,<RRGGBB hex>,"<raw category>",<region id>; got {line!r}', n)
        iid, hx, name, region = int(head.group(1)), head.group(2).upper(), line[first + 1:last], int(tail.group(1))
        if iid == 0 and hx == "000000":  # the implicit unknown (black) spelled out: nothing to add
            continue
        if iid <= 0:
            raise InputError(path, f"instance id {iid}: ids start at 1 (0 is the implicit unknown, black 000000)", n)
        if iid in by_id:
            raise InputError(path, f"instance id {iid} repeats line {by_id[iid]}", n)
        rgb = int(hx, 16)
        if rgb in by_rgb:
            raise InputError(path, f"colour {hx} repeats line {by_rgb[rgb]} (colours must identify one instance)", n)
        by_id[iid], by_rgb[rgb] = n, n
        out.append(TxtEntry(iid, hx, rgb, name, region, n))
    return out


def pack_rgb(img: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 -> (...) uint32 0xRRGGBB."""
    img = np.asarray(img, np.uint8)
    return (img[..., 0].astype(np.uint32) << 16) | (img[..., 1].astype(np.uint32) << 8) | img[..., 2]


def decode_ids(texture: np.ndarray, entries: list[TxtEntry]) -> np.ndarray:
    """(H, W, 3) uint8 semantic texture -> (H, W) int32 instance ids; colours not in the table are 0.

    A large texture: a 2**24-entry lookup table indexed by the packed colour (np.zeros is lazily zeroed memory, so
    only the pages of listed and present colours are ever touched, and the lookup is one gather: a 2048^2 texture
    in ~30 ms). A small one (up to 2**20 texels): a binary search of the packed colours in the table's, which
    skips the table's page faults (they dominate there).
    """
    packed = pack_rgb(texture)
    if not entries:
        return np.zeros(packed.shape, np.int32)
    if packed.size > _SEARCH_MAX:
        lut = np.zeros(1 << 24, np.int32)
        lut[np.array([e.rgb for e in entries], np.int64)] = np.array([e.instance_id for e in entries], np.int32)
        return lut[packed]
    table = {e.rgb: e.instance_id for e in entries}  # a repeated colour: the last entry's id (as the table's)
    keys = np.array(sorted(table), np.uint32)
    vals = np.array([table[k] for k in keys.tolist()], np.int32)
    i = np.minimum(np.searchsorted(keys, packed), len(keys) - 1)
    return np.where(keys[i] == packed, vals[i], np.int32(0))


_SEARCH_MAX = 1 << 20  # decode_ids: textures up to this many texels are searched, larger ones looked up


def estimate_face_ids(mesh: TexturedMesh, id_textures: list) -> np.ndarray:
    """One id per face, for object boxes (pixels use the id textures themselves): the id texel under the face's
    UV centroid (its most interior point, away from neighbouring patches of the atlas); where that is 0, the
    first non-zero id at the three corners pulled 40% towards the centroid (float32 uv arithmetic, compiled:
    :func:`ltrrie.sources.hm3d_kernels.estimate_ids`)."""
    out = np.zeros(mesh.triangle_count, np.int32)
    if mesh.uv is None or mesh.face_texture is None or not id_textures:
        return out
    from ltrrie.sources import hm3d_kernels

    faces, us, vs = _kernel_inputs(mesh)
    for t, ids_img in enumerate(id_textures):
        sel = np.flatnonzero(mesh.face_texture == t)
        if not len(sel):
            continue
        wrap = mesh.wrap_of(t)
        hm3d_kernels.estimate_ids(faces, sel, us, vs, np.ascontiguousarray(ids_img), int(wrap[0]), int(wrap[1]), out)
    return out


def _kernel_inputs(mesh: TexturedMesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(faces as contiguous int64, u and v as contiguous float32) for the compiled loops."""
    uv = np.asarray(mesh.uv, np.float32)
    return (np.ascontiguousarray(mesh.faces, dtype=np.int64), np.ascontiguousarray(uv[:, 0]),
            np.ascontiguousarray(uv[:, 1]))


# barycentric weights of 10 points inside a triangle (every weight >= 1/6: away from the atlas seams)
_SAMPLE_W = np.array([(i, j, 6 - i - j) for i in range(1, 5) for j in range(1, 6 - i)], np.float32) / 6.0


def sampled_instance_boxes(mesh: TexturedMesh, id_textures: list, face_ids: np.ndarray,
                           chunk: int = 1 << 18) -> dict[int, np.ndarray]:
    """Boxes per instance id. A face's texels may show several ids: each face is sampled at 10 interior points;
    a face whose samples all show its own id (or 0) gives its id its whole triangle, a mixed face gives every id
    it shows only that id's sample points. So an instance with texels in faces it does not own still gets a box,
    and the owner of a mixed face does not take the whole face."""
    face_ids = np.asarray(face_ids)
    if mesh.uv is None or mesh.face_texture is None or not id_textures:
        return instance_boxes(mesh.vertices, mesh.faces, face_ids)
    uv = np.asarray(mesh.uv, np.float32)
    verts = np.asarray(mesh.vertices, np.float32)
    mixed = np.zeros(len(face_ids), bool)
    pid_parts, pts_parts = [], []
    from ltrrie.sources import hm3d_kernels

    faces, us, vs = _kernel_inputs(mesh)
    fid = np.ascontiguousarray(face_ids, dtype=np.int64)
    for t, ids_img in enumerate(id_textures):
        sel_all = np.flatnonzero(mesh.face_texture == t)
        if not len(sel_all):
            continue
        wrap = mesh.wrap_of(t)
        # which faces are mixed: one compiled pass over all faces' samples (no (n, 10) arrays); the few that are
        # get their samples again here, with numpy
        mix_all = np.zeros(len(sel_all), np.bool_)
        hm3d_kernels.mixed_faces(faces, sel_all, us, vs, fid, _SAMPLE_W, np.ascontiguousarray(ids_img),
                                 int(wrap[0]), int(wrap[1]), mix_all)
        sel_mixed = sel_all[mix_all]
        for s0 in range(0, len(sel_mixed), chunk):
            sel = sel_mixed[s0:s0 + chunk]
            f = mesh.faces[sel]
            suv = np.einsum("kc,ncd->nkd", _SAMPLE_W, uv[f])  # (n, 10, 2)
            ids = ids_img[texel_index(suv, *ids_img.shape, wrap)]  # (n, 10)
            mix = ((ids > 0) & (ids != face_ids[sel][:, None])).any(axis=1)
            if not mix.any():
                continue
            mixed[sel[mix]] = True
            n_idx, k_idx = np.nonzero(ids[mix] > 0)
            pts_parts.append(np.einsum("mc,mcd->md", _SAMPLE_W[k_idx], verts[f[mix][n_idx]]))
            pid_parts.append(ids[mix][n_idx, k_idx])
    boxes = _face_boxes(verts, faces, np.where(mixed, 0, face_ids))
    if pid_parts:
        pid, pts = np.concatenate(pid_parts), np.concatenate(pts_parts).astype(np.float64)
        order = np.argsort(pid, kind="stable")
        pid, pts = pid[order], pts[order]
        starts = np.flatnonzero(np.r_[True, pid[1:] != pid[:-1]])
        lo, hi = np.minimum.reduceat(pts, starts, axis=0), np.maximum.reduceat(pts, starts, axis=0)
        for i, a_, b_ in zip(pid[starts], lo, hi):
            old = boxes.get(int(i))
            boxes[int(i)] = np.stack([a_, b_]) if old is None else np.stack([np.minimum(old[0], a_),
                                                                              np.maximum(old[1], b_)])
    return boxes


def _face_boxes(verts: np.ndarray, faces: np.ndarray, face_ids: np.ndarray) -> dict[int, np.ndarray]:
    """:func:`ltrrie.sources.objects.instance_boxes` of float32 ``verts`` (the same boxes, ids ascending) in one
    compiled pass; instance_boxes itself where a bound might differ (a nan, a bound of 0 among both +0.0 and
    -0.0: which zero numpy's minimum keeps depends on its order) or the ids are large."""
    ids = np.ascontiguousarray(face_ids, dtype=np.int64)
    top = int(ids.max()) if len(ids) else 0
    if top <= 0:
        return {}
    if top > (1 << 24) or np.isnan(verts).any():
        return instance_boxes(verts, faces, face_ids)
    from ltrrie.sources import hm3d_kernels

    lo, hi = np.zeros((top + 1, 3), np.float32), np.zeros((top + 1, 3), np.float32)
    seen, zero_signs = np.zeros(top + 1, np.bool_), np.zeros((top + 1, 3), np.uint8)
    hm3d_kernels.face_boxes(np.ascontiguousarray(verts), faces, ids, lo, hi, seen, zero_signs)
    if ((zero_signs == 3) & ((lo == 0) | (hi == 0))).any():
        return instance_boxes(verts, faces, face_ids)
    lo64, hi64 = lo.astype(np.float64), hi.astype(np.float64)
    return {int(i): np.stack([lo64[i], hi64[i]]) for i in np.flatnonzero(seen)}


def load_semantics(glb: Path, txt: Path) -> tuple[SemanticLayer, list[TxtEntry]]:
    entries = read_semantic_txt(txt)
    mesh, _ = load_mesh(glb)
    check_geometry(glb, mesh)
    if not mesh.textures:
        if mesh.vertex_colors is None:
            raise InputError(glb, "the semantic glb has neither base-colour textures nor vertex colours (instance "
                                  "ids are texture colours)")
        # no id texture: the identity the mesh also carries in its vertex colours (COLOR_0, linear, read as sRGB)
        ids = decode_ids(np.asarray(mesh.vertex_colors)[:, :3], entries)[np.asarray(mesh.faces)]  # (M, 3)
        face = np.where((ids[:, 1] == ids[:, 2]) & (ids[:, 1] != ids[:, 0]), ids[:, 1], ids[:, 0])  # majority
        if entries and not face.any():
            raise InputError(glb, "the semantic glb has no base-colour texture, and its vertex colours match none "
                                  "of the .semantic.txt colours (instance ids are texture colours)")
        return SemanticLayer(mesh=mesh, face_instance=face.astype(np.int32)), entries
    id_textures = [decode_ids(t, entries) for t in mesh.textures]
    layer = SemanticLayer(mesh=mesh, id_textures=id_textures)
    layer.face_instance_estimate = estimate_face_ids(mesh, id_textures)
    return layer, entries


def load(ref: SceneRef) -> LoadedScene:
    files = dict(ref.files)
    glb = files.get("glb") or files.get("basis_glb")
    folder = Path(ref.path)
    name = folder.name if FOLDER_RE.match(folder.name) else ref.env_id.removeprefix("hm3d-")
    hash_ = name.split("-", 1)[-1]
    if glb is None:
        raise InputError(folder / f"{hash_}.glb", f"missing: neither {hash_}.glb nor {hash_}.basis.glb is in the scene folder")
    glb = Path(glb)
    color, g = load_mesh(glb, decode_textures="background" if deferring_textures() else True)
    check_geometry(glb, color)
    used = {"glb": glb} if files.get("glb") else {"basis_glb": glb}
    semantic, objects, extras = None, [], {"warnings": list(g.warnings)}
    sem_glb, sem_txt = files.get("semantic_glb"), files.get("semantic_txt")
    if sem_glb or sem_txt:
        if not sem_txt:
            raise InputError(folder / f"{hash_}.semantic.txt", "missing: the scene has a .semantic.glb but no .semantic.txt")
        if not sem_glb:
            raise InputError(folder / f"{hash_}.semantic.glb", "missing: the scene has a .semantic.txt but no .semantic.glb")
        semantic, entries = load_semantics(Path(sem_glb), Path(sem_txt))
        used.update(semantic_glb=sem_glb, semantic_txt=sem_txt)
        boxes = (sampled_instance_boxes(semantic.mesh, semantic.id_textures, semantic.face_instance_estimate)
                 if semantic.id_textures else instance_boxes(semantic.mesh.vertices, semantic.mesh.faces,
                                                             semantic.face_instance))
        missing = []
        for e in entries:
            box = boxes.get(e.instance_id)
            if box is None:
                missing.append(e.instance_id)
                continue
            objects.append(make_object(e.instance_id, e.name, box, region_id=e.region_id))
        if missing:
            extras["objects_without_faces"] = missing
            extras["warnings"].append(f"{len(missing)} instance(s) of {Path(sem_txt).name} have no faces in the "
                                      f"semantic mesh and get no object: {missing[:10]}")
        extras["semantic_entries"] = entries
    record = scene_record(ref.env_id, NAME, hash_, color, objects, used, split_hint=ref.split_hint,
                          has_semantics=semantic is not None)
    return LoadedScene(record=record, color=color, semantic=semantic, extras=extras)


def ref_from_files(env_id: str, files: dict, split_hint: Optional[str] = None) -> SceneRef:
    files = {k: Path(v) for k, v in files.items()}
    main = files.get("glb") or files.get("basis_glb") or next(iter(files.values()), None)
    path = main.parent if main is not None else Path(env_id.removeprefix("hm3d-"))
    return SceneRef(env_id=env_id, source=NAME, path=path, files=files, split_hint=split_hint, loader=load)
