"""A small, strict glTF 2.0 reader (``.glb`` and ``.gltf``) into :class:`~ltrrie.sources.base.TexturedMesh`.

Why not trimesh: the loaders need exact control over three things trimesh decides for us. (1) Frames: HM3D and
MP3D store **Z-up** vertices in their glb files (against the glTF Y-up convention); this reader applies the file's
own node transforms and nothing else, so a vertex written at z=2.5 comes back at z=2.5. (2) Texture coordinates:
glTF's TEXCOORD has (0, 0) at the top-left of the image, v down; :class:`TexturedMesh` stores OpenGL-style v up
(``uv_ours = (u, 1 - v_gltf)``, the same flip trimesh applies), so texel ``row = (1 - v) * H = v_gltf * H``.
(3) Images: HM3D ``.basis.glb`` and habitat MP3D glbs carry Basis Universal images (legacy ``GOOGLE_texture_basis``
with ``image/x-basis``, or ``KHR_texture_basisu`` KTX 2), which trimesh and pygltflib cannot decode; they are
transcoded here with ``opengl-basisu`` (:mod:`ltrrie.sources.formats.basis`).

Every problem raises :class:`~ltrrie.core.errors.InputError` naming the file and what was wrong.
"""
from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.sources.base import GLTF_WRAP, WRAP_REPEAT, TexturedMesh

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZE_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0, 5125: 4294967295.0}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
BASIS_MIMES = {"image/x-basis", "image/ktx2"}
BASIS_EXTENSIONS = ("GOOGLE_texture_basis", "KHR_texture_basisu")


@dataclass
class GltfFile:
    path: Path
    doc: dict
    buffers: list  # bytes per buffer, loaded lazily
    warnings: list = field(default_factory=list)

    def buffer(self, i: int) -> bytes:
        if self.buffers[i] is None:
            self.buffers[i] = _external_buffer(self, i)
        return self.buffers[i]


def read_gltf(path) -> GltfFile:
    """Parse the container (glb header and chunks, or a .gltf JSON file); buffers are not copied."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file not found")
    data = path.read_bytes()
    if path.suffix.lower() == ".gltf" or data[:1] == b"{":
        try:
            doc = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InputError(path, f"not valid glTF JSON ({e})") from None
        return _checked(GltfFile(path, doc, [None] * len(doc.get("buffers", []))))
    if len(data) < 12:
        raise InputError(path, f"truncated glb: {len(data)} bytes, a glb header alone is 12")
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != GLB_MAGIC:
        raise InputError(path, f"not a glb file (starts {data[:4]!r}, expected b'glTF')")
    if version != 2:
        raise InputError(path, f"glb version {version}; only glTF 2 is supported")
    if length > len(data):
        raise InputError(path, f"truncated glb: the header says {length} bytes, the file has {len(data)}")
    pos, doc, bin_chunk = 12, None, None
    mv = memoryview(data)
    while pos + 8 <= length:
        clen, ctype = struct.unpack_from("<II", data, pos)
        if pos + 8 + clen > length:
            raise InputError(path, f"truncated glb: chunk at byte {pos} runs past the end of the file")
        body = mv[pos + 8: pos + 8 + clen]
        if ctype == CHUNK_JSON and doc is None:
            try:
                doc = json.loads(bytes(body).decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise InputError(path, f"the glb JSON chunk is not valid JSON ({e})") from None
        elif ctype == CHUNK_BIN and bin_chunk is None:
            bin_chunk = body
        pos += 8 + clen  # chunk lengths include their padding
    if doc is None:
        raise InputError(path, "glb has no JSON chunk")
    buffers = [None] * len(doc.get("buffers", []))
    if buffers and "uri" not in doc["buffers"][0]:
        if bin_chunk is None:
            raise InputError(path, "glb buffer 0 has no uri and the file has no BIN chunk (truncated?)")
        buffers[0] = bin_chunk
    return _checked(GltfFile(path, doc, buffers))


# extensions a file may *require* that this reader honours (or that do not change geometry, ids or base colour)
SUPPORTED_REQUIRED = set(BASIS_EXTENSIONS) | {"EXT_texture_webp", "KHR_mesh_quantization", "KHR_materials_unlit",
                                              "KHR_materials_emissive_strength", "KHR_texture_transform"}


def _checked(g: GltfFile) -> GltfFile:
    asset = g.doc.get("asset", {})
    ver = str(asset.get("version", ""))
    if not ver.startswith("2"):
        raise InputError(g.path, f"glTF asset.version is {ver!r}; only 2.x is supported")
    missing = sorted(set(g.doc.get("extensionsRequired", [])) - SUPPORTED_REQUIRED)
    if missing:  # e.g. Draco or meshopt compression: the accessors hold no plain data
        raise InputError(g.path, f"requires glTF extension(s) {missing}, which ltrrie does not read "
                                 f"(decompress the file first, e.g. with gltf-transform)")
    if "KHR_texture_transform" in g.doc.get("extensionsUsed", []):
        g.warnings.append("KHR_texture_transform is ignored: texture coordinates are used as stored")
    return g


def _external_buffer(g: GltfFile, i: int) -> bytes:
    uri = g.doc["buffers"][i].get("uri")
    if uri is None:
        raise InputError(g.path, f"buffer {i} has no uri and is not the glb BIN chunk")
    return _read_uri(g, uri, f"buffer {i}")


def _read_uri(g: GltfFile, uri: str, what: str) -> bytes:
    if uri.startswith("data:"):
        try:
            return base64.b64decode(uri.split(",", 1)[1])
        except Exception as e:
            raise InputError(g.path, f"{what}: bad data URI ({e})") from None
    from urllib.parse import unquote

    p = g.path.parent / unquote(uri)
    if not p.exists():
        raise InputError(p, f"{what} of {g.path.name} is missing")
    return p.read_bytes()


def _view_bytes(g: GltfFile, view_index: int, what: str) -> tuple[memoryview, int]:
    try:
        bv = g.doc["bufferViews"][view_index]
    except (KeyError, IndexError, TypeError):
        raise InputError(g.path, f"{what}: bufferView {view_index} does not exist") from None
    buf = g.buffer(bv.get("buffer", 0))
    off, n = bv.get("byteOffset", 0), bv["byteLength"]
    if off + n > len(buf):
        raise InputError(g.path, f"{what}: bufferView {view_index} ends at byte {off + n}, the buffer has "
                                 f"{len(buf)} (truncated file?)")
    return memoryview(buf)[off: off + n], bv.get("byteStride", 0)


def read_accessor(g: GltfFile, index: int) -> np.ndarray:
    """The accessor's data as (count, ncomp) (or (count,) for SCALAR); normalised integers become float32."""
    what = f"accessor {index}"
    try:
        acc = g.doc["accessors"][index]
        dtype = np.dtype(_COMPONENT[acc["componentType"]]).newbyteorder("<")
        ncomp = _NCOMP[acc["type"]]
        count = int(acc["count"])
    except (KeyError, IndexError, TypeError):
        raise InputError(g.path, f"{what} is missing or malformed") from None
    if "sparse" in acc:
        raise InputError(g.path, f"{what} is sparse; sparse accessors are not supported")
    if "bufferView" not in acc:
        out = np.zeros((count, ncomp), dtype=dtype)
    else:
        raw, stride = _view_bytes(g, acc["bufferView"], what)
        start = acc.get("byteOffset", 0)
        elem = dtype.itemsize * ncomp
        stride = stride or elem
        need = start + (count - 1) * stride + elem if count else 0
        if need > len(raw):
            raise InputError(g.path, f"{what} needs {need} bytes of its bufferView, which has {len(raw)}")
        if stride == elem:
            out = np.frombuffer(raw, dtype=dtype, count=count * ncomp, offset=start).reshape(count, ncomp)
        else:
            out = np.lib.stride_tricks.as_strided(
                np.frombuffer(raw, dtype=np.uint8, offset=start), shape=(count, elem), strides=(stride, 1)
            ).copy().view(dtype).reshape(count, ncomp)
    if acc.get("normalized") and acc["componentType"] in _NORMALIZE_DIV:
        out = out.astype(np.float32) / _NORMALIZE_DIV[acc["componentType"]]
        if acc["componentType"] in (5120, 5122):
            out = np.maximum(out, -1.0)
    return out[:, 0] if ncomp == 1 else out


def _node_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # glTF stores column-major
    T = np.eye(4)
    if "scale" in node:
        T = np.diag(list(node["scale"]) + [1.0])
    if "rotation" in node:
        x, y, z, w = node["rotation"]
        R = np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])
        M = np.eye(4)
        M[:3, :3] = R
        T = M @ T
    if "translation" in node:
        M = np.eye(4)
        M[:3, 3] = node["translation"]
        T = M @ T
    return T


def mesh_instances(g: GltfFile) -> list[tuple[int, np.ndarray]]:
    """(mesh index, world matrix) for every node that holds a mesh, walking the default scene."""
    nodes = g.doc.get("nodes", [])
    scenes = g.doc.get("scenes")
    if scenes:
        roots = scenes[g.doc.get("scene", 0)].get("nodes", [])
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
    out, stack, seen = [], [(r, np.eye(4)) for r in roots], 0
    while stack:
        i, parent = stack.pop()
        seen += 1
        if seen > 10 * max(len(nodes), 1) + 10:
            raise InputError(g.path, "node hierarchy has a cycle")
        try:
            node = nodes[i]
        except IndexError:
            raise InputError(g.path, f"node {i} does not exist") from None
        M = parent @ _node_matrix(node)
        if "mesh" in node:
            out.append((node["mesh"], M))
        stack.extend((c, M) for c in node.get("children", []))
    if not out and not nodes and g.doc.get("meshes"):
        out = [(i, np.eye(4)) for i in range(len(g.doc["meshes"]))]
    return sorted(out, key=lambda t: t[0])


def _triangles(mode: int, idx: np.ndarray) -> Optional[np.ndarray]:
    if mode == 4:
        return idx[: len(idx) // 3 * 3].reshape(-1, 3)
    if mode == 5:  # strip: alternate winding
        if len(idx) < 3:
            return idx[:0].reshape(0, 3)
        k = np.arange(len(idx) - 2)
        tri = np.stack([idx[k], idx[k + 1], idx[k + 2]], axis=1)
        odd = k % 2 == 1
        tri[odd] = tri[odd][:, [1, 0, 2]]
        return tri
    if mode == 6:  # fan
        if len(idx) < 3:
            return idx[:0].reshape(0, 3)
        k = np.arange(1, len(idx) - 1)
        return np.stack([np.full_like(k, idx[0]), idx[k], idx[k + 1]], axis=1)
    return None  # points / lines


def image_source(g: GltfFile, texture_index: int) -> Optional[int]:
    """The image a texture shows, preferring a Basis or WebP extension source (what the file's authors meant)."""
    try:
        tex = g.doc["textures"][texture_index]
    except (KeyError, IndexError, TypeError):
        raise InputError(g.path, f"texture {texture_index} does not exist") from None
    ext = tex.get("extensions", {})
    for name in BASIS_EXTENSIONS + ("EXT_texture_webp",):
        if name in ext and "source" in ext[name]:
            return ext[name]["source"]
    return tex.get("source")


def texture_wrap(g: GltfFile, texture_index: int) -> tuple[int, int]:
    """(u, v) wrap modes of a texture from its sampler's wrapS / wrapT (REPEAT where not given)."""
    tex = g.doc["textures"][texture_index]
    s = tex.get("sampler")
    if s is None:
        return WRAP_REPEAT, WRAP_REPEAT
    try:
        sampler = g.doc["samplers"][s]
    except (KeyError, IndexError, TypeError):
        raise InputError(g.path, f"texture {texture_index}: sampler {s} does not exist") from None
    out = []
    for axis in ("wrapS", "wrapT"):
        v = sampler.get(axis, 10497)
        if v not in GLTF_WRAP:
            raise InputError(g.path, f"sampler {s}: {axis} is {v!r}, not a glTF wrap mode (10497 REPEAT, "
                                     "33071 CLAMP_TO_EDGE, 33648 MIRRORED_REPEAT)")
        out.append(GLTF_WRAP[v])
    return out[0], out[1]


def image_bytes(g: GltfFile, image_index: int) -> tuple[bytes, str]:
    try:
        img = g.doc["images"][image_index]
    except (KeyError, IndexError, TypeError):
        raise InputError(g.path, f"image {image_index} does not exist") from None
    mime = img.get("mimeType", "")
    if "bufferView" in img:
        raw, _ = _view_bytes(g, img["bufferView"], f"image {image_index}")
        data = bytes(raw)
    elif "uri" in img:
        data = _read_uri(g, img["uri"], f"image {image_index}")
        if not mime:
            low = img["uri"].lower()
            mime = "image/x-basis" if low.endswith(".basis") else "image/ktx2" if low.endswith(".ktx2") else ""
    else:
        raise InputError(g.path, f"image {image_index} has neither bufferView nor uri")
    return data, mime


def decode_image(g: GltfFile, image_index: int) -> np.ndarray:
    """(H, W, 3) uint8, row 0 = top of the image, no colour conversion."""
    data, mime = image_bytes(g, image_index)
    what = f"image {image_index} ({mime or 'no mimeType'}, {len(data)} bytes)"
    from ltrrie.sources.formats import basis

    if mime in BASIS_MIMES or basis.is_basis(data):
        try:
            rgba = basis.decode(data)
        except InputError as e:
            raise InputError(g.path, f"{what} does not decode: {e.reason}") from None
        return np.ascontiguousarray(rgba[..., :3])
    import cv2

    rgb = getattr(cv2, "IMREAD_COLOR_RGB", None)
    if rgb is not None and data[:3] == b"\xff\xd8\xff":  # JPEG: libjpeg writes RGB itself (no BGR image to swap)
        arr = cv2.imdecode(np.frombuffer(data, np.uint8), rgb | cv2.IMREAD_IGNORE_ORIENTATION)
        if arr is None:
            raise InputError(g.path, f"{what} does not decode")
        return arr
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION)
    if arr is None:
        raise InputError(g.path, f"{what} does not decode")
    if arr.ndim == 3 and arr.shape[2] == 3 and arr.dtype == np.uint8:
        return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)  # the channels swapped, as arr[..., ::-1] copied (~10x faster)
    return np.ascontiguousarray(arr[..., ::-1])


def linear_to_srgb_u8(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def _decode_in_background(g: GltfFile, images: list, order: list):
    """The images decoding one after the other in one background thread, as a PendingTextures in the slot order
    of ``order``; its result raises the error of the first image in ``images`` that does not decode (the ones
    after it are not decoded).

    One thread, not one per image: the caller goes on meanwhile on one core (single-threaded: the scene's other
    files, then the floors' ray-casting structure), so one more core is what is idle; more decoding threads take
    their fair share of the caller's core too and delay it by as much as they save. Between images the thread
    needs the GIL for a moment, so while the caller holds it in a long call (the acceleration structure's build)
    the thread waits after the image it is decoding."""
    import threading

    from ltrrie.sources.base import PendingTextures, deferred

    decoded: dict = {}
    failed: list = []
    done = threading.Event()

    def run() -> None:
        try:
            for i in images:
                decoded[i] = decode_image(g, i)
        except BaseException as e:  # noqa: BLE001 - raised again by the waiter
            failed.append(e)
        finally:
            done.set()

    threading.Thread(target=run, name="ltrrie-textures", daemon=True).start()

    def finish() -> list:
        done.wait()
        if failed:
            raise failed[0]
        return [decoded[src] for src, _, _ in order]

    return deferred(PendingTextures(finish))


def load_mesh(path, decode_textures=True) -> tuple[TexturedMesh, GltfFile]:
    """All triangle primitives of the default scene, node transforms applied, concatenated into one mesh.

    ``mesh.textures`` holds each base-colour image once per sampler wrap mode (``face_texture`` indexes it,
    ``texture_wrap`` has the modes). Untextured primitives get
    ``face_texture = -1`` and vertex colours from ``COLOR_0`` (linear -> sRGB) or the material's baseColorFactor.
    ``decode_textures``: False leaves ``mesh.textures`` empty; ``"background"`` leaves them decoding in threads
    (a :class:`~ltrrie.sources.base.PendingTextures`: reading ``mesh.textures`` waits for them, and raises the
    error of an image that does not decode).
    """
    g = read_gltf(path)
    doc = g.doc
    materials = doc.get("materials", [])
    verts, faces, uvs, ftex, colors = [], [], [], [], []
    tex_slot: dict[tuple[int, int, int], int] = {}  # (image, wrap u, wrap v) -> texture slot
    need_colors = False
    skipped_modes = 0
    nv = 0
    for mesh_index, M in mesh_instances(g):
        try:
            prims = doc["meshes"][mesh_index]["primitives"]
        except (KeyError, IndexError, TypeError):
            raise InputError(g.path, f"mesh {mesh_index} does not exist or has no primitives") from None
        for prim in prims:
            attrs = prim.get("attributes", {})
            if "POSITION" not in attrs:
                raise InputError(g.path, f"mesh {mesh_index}: a primitive has no POSITION")
            pos = read_accessor(g, attrs["POSITION"]).astype(np.float64)
            if pos.ndim != 2 or pos.shape[1] != 3:
                raise InputError(g.path, f"mesh {mesh_index}: POSITION is not VEC3")
            idx = read_accessor(g, prim["indices"]).astype(np.int64) if "indices" in prim else np.arange(len(pos))
            tri = _triangles(prim.get("mode", 4), idx)
            if tri is None:
                skipped_modes += 1
                continue
            if len(tri) and (tri.min() < 0 or tri.max() >= len(pos)):
                raise InputError(g.path, f"mesh {mesh_index}: an index points past its {len(pos)} vertices")
            if not np.allclose(M, np.eye(4)):
                pos = pos @ M[:3, :3].T + M[:3, 3]
                if np.linalg.det(M[:3, :3]) < 0:
                    tri = tri[:, [0, 2, 1]]
            mat = materials[prim["material"]] if "material" in prim and prim["material"] < len(materials) else {}
            pbr = mat.get("pbrMetallicRoughness", {})
            bct = pbr.get("baseColorTexture")
            slot = -1
            uv = None
            if bct is not None:
                tc = f"TEXCOORD_{bct.get('texCoord', 0)}"
                src = image_source(g, bct["index"])
                if tc in attrs and src is not None:
                    uv = read_accessor(g, attrs[tc]).astype(np.float32)
                    uv = np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1)  # glTF v down -> ours v up
                    slot = tex_slot.setdefault((src, *texture_wrap(g, bct["index"])), len(tex_slot))
            if uv is None:
                uv = np.zeros((len(pos), 2), np.float32)
            if "COLOR_0" in attrs:
                col = read_accessor(g, attrs["COLOR_0"])
                if col.dtype == np.uint8 or col.dtype == np.uint16:  # not normalised by mistake
                    col = col.astype(np.float32) / np.iinfo(col.dtype).max
                col = linear_to_srgb_u8(col[:, :3])
                need_colors = True
            else:
                factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
                col = np.broadcast_to(linear_to_srgb_u8(np.asarray(factor[:3])), (len(pos), 3))
                need_colors = need_colors or slot < 0
            verts.append(pos)
            faces.append(tri + nv)
            uvs.append(uv)
            ftex.append(np.full(len(tri), slot, np.int32))
            colors.append(col)
            nv += len(pos)
    if skipped_modes:
        g.warnings.append(f"{skipped_modes} point/line primitive(s) skipped")
    if not faces:
        mesh = TexturedMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64))
    else:
        mesh = TexturedMesh(
            vertices=np.concatenate(verts),
            faces=np.concatenate(faces),
            uv=np.concatenate(uvs) if tex_slot else None,
            face_texture=np.concatenate(ftex) if tex_slot else None,
            vertex_colors=np.ascontiguousarray(np.concatenate(colors)) if need_colors else None,
        )
    order = sorted(tex_slot, key=tex_slot.get)
    images = list(dict.fromkeys(src for src, _, _ in order))  # an image with two samplers is decoded once
    if decode_textures == "background" and images:
        mesh.textures = _decode_in_background(g, images, order)
    elif decode_textures and len(images) > 1:
        from concurrent.futures import ThreadPoolExecutor  # the decoders release the GIL

        with ThreadPoolExecutor(max_workers=min(8, len(images))) as ex:
            decoded = dict(zip(images, ex.map(lambda i: decode_image(g, i), images)))
        mesh.textures = [decoded[src] for src, _, _ in order]
    else:
        decoded = {i: decode_image(g, i) for i in images} if decode_textures else {}
        mesh.textures = [decoded[src] for src, _, _ in order] if decode_textures else []
    if any(ws or wt for _, ws, wt in order):
        mesh.texture_wrap = np.array([[ws, wt] for _, ws, wt in order], np.int64)
    return mesh, g


def check_geometry(path, mesh: TexturedMesh) -> None:
    """Empty meshes and non-finite vertices are errors a user must see (they poison every later stage)."""
    if mesh.triangle_count == 0:
        raise InputError(path, "the mesh has no triangles")
    v = np.asarray(mesh.vertices)
    if v.dtype.kind == "f" and np.isfinite(np.add.reduce(v, axis=None)):
        return  # a finite sum has no nan or inf among its terms (one pass, no (N, 3) temporaries)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        first = int(np.argmax(bad))
        raise InputError(path, f"{int(bad.sum())} vertices are NaN or infinite (first: vertex {first})")


__all__ = ["read_gltf", "load_mesh", "read_accessor", "decode_image", "check_geometry", "linear_to_srgb_u8", "mesh_instances", "GltfFile"]
