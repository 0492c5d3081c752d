"""Writers of the real HM3D v0.2 and Matterport3D on-disk formats (the files those releases ship, as
:mod:`ltrrie.sources.hm3d` and :mod:`ltrrie.sources.mp3d` describe them) for the demo homes.

- glb (glTF 2.0 binary, pygltflib): one node without a transform, one mesh, one primitive per material;
  vertices stored Z-up exactly as HM3D and MP3D files store them; JPEG base-colour textures.
- HM3D ``.semantic.glb``: the same triangles, each primitive textured with a colour-coded id atlas (PNG, nearest
  sampling): every instance owns a 4 x 4 texel patch of its colour and its faces' UVs sit on the patch centre;
  COLOR_0 holds the same colour, linear (glTF vertex colours are linear).
- HM3D ``.semantic.txt``; MP3D ``.house`` (ASCII 1.1) and ``_semantic.ply`` (binary little-endian).
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pygltflib as gl
from PIL import Image

PATCH = 4  # texels per side of an instance's colour patch in the semantic atlas

NEAREST, LINEAR, LINEAR_MIPMAP_LINEAR = 9728, 9729, 9987
REPEAT, CLAMP_TO_EDGE = 10497, 33071


def encode_image(img: np.ndarray, fmt: str) -> bytes:
    buf = io.BytesIO()
    if fmt == "JPEG":
        Image.fromarray(img).save(buf, format="JPEG", quality=90, optimize=False)
    else:
        Image.fromarray(img).save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def glb_bytes(primitives: list[dict], images: list[tuple[bytes, str]], materials: list[tuple[str, int]],
              semantic: bool, generator: str = "ltrrie demo-scenes") -> bytes:
    """primitives: dicts with positions (V,3) float32, uv (V,2) float32, faces (F,3) uint32, material (index),
    optional colors (V,3) float32 (linear). images: (bytes, mime). materials: (name, image index)."""
    blob = bytearray()
    views: list[gl.BufferView] = []
    accessors: list[gl.Accessor] = []

    def add_view(data: bytes, target=None) -> int:
        while len(blob) % 4:
            blob.append(0)
        views.append(gl.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        return len(views) - 1

    def add_accessor(arr: np.ndarray, ctype: int, atype: str, target, minmax=False) -> int:
        v = add_view(np.ascontiguousarray(arr).tobytes(), target)
        acc = gl.Accessor(bufferView=v, byteOffset=0, componentType=ctype, count=int(arr.shape[0]), type=atype)
        if minmax:
            acc.min = [float(x) for x in arr.min(axis=0)]
            acc.max = [float(x) for x in arr.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    prims = []
    for p in primitives:
        idx = add_accessor(p["faces"].reshape(-1).astype(np.uint32), gl.UNSIGNED_INT, gl.SCALAR, gl.ELEMENT_ARRAY_BUFFER)
        attrs = gl.Attributes(
            POSITION=add_accessor(p["positions"].astype(np.float32), gl.FLOAT, gl.VEC3, gl.ARRAY_BUFFER, minmax=True),
            TEXCOORD_0=add_accessor(p["uv"].astype(np.float32), gl.FLOAT, gl.VEC2, gl.ARRAY_BUFFER),
        )
        if p.get("colors") is not None:
            attrs.COLOR_0 = add_accessor(p["colors"].astype(np.float32), gl.FLOAT, gl.VEC3, gl.ARRAY_BUFFER)
        prims.append(gl.Primitive(attributes=attrs, indices=idx, material=p["material"], mode=gl.TRIANGLES))
    image_objs = [gl.Image(bufferView=add_view(data), mimeType=mime) for data, mime in images]
    sampler = (gl.Sampler(magFilter=NEAREST, minFilter=NEAREST, wrapS=CLAMP_TO_EDGE, wrapT=CLAMP_TO_EDGE) if semantic
               else gl.Sampler(magFilter=LINEAR, minFilter=LINEAR_MIPMAP_LINEAR, wrapS=REPEAT, wrapT=REPEAT))
    mats = [gl.Material(name=name, doubleSided=False,
                        pbrMetallicRoughness=gl.PbrMetallicRoughness(baseColorTexture=gl.TextureInfo(index=img),
                                                                     metallicFactor=0.0, roughnessFactor=1.0))
            for name, img in materials]
    while len(blob) % 4:
        blob.append(0)
    gltf = gl.GLTF2(
        asset=gl.Asset(version="2.0", generator=generator),
        scene=0,
        scenes=[gl.Scene(nodes=[0])],
        nodes=[gl.Node(mesh=0, name="mesh")],
        meshes=[gl.Mesh(primitives=prims, name="mesh")],
        accessors=accessors,
        bufferViews=views,
        buffers=[gl.Buffer(byteLength=len(blob))],
        images=image_objs,
        samplers=[sampler],
        textures=[gl.Texture(source=i, sampler=0) for i in range(len(image_objs))],
        materials=mats,
    )
    gltf.set_binary_blob(bytes(blob))
    return b"".join(gltf.save_to_bytes())


def write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


# --- HM3D ----------------------------------------------------------------------------------------------------
def semantic_txt(rows: list[tuple[int, str, str, int]]) -> str:
    """rows: (instance id, RRGGBB, raw name, region id)."""
    lines = ["HM3D Semantic Annotations"]
    lines += [f'{i},{hexc},"{name}",{region}' for i, hexc, name, region in rows]
    return "\n".join(lines) + "\n"


def id_atlas(colors: np.ndarray, order: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A colour-coded id texture: instance k (colors[k], k = 0 is black "unknown") fills the patch at position
    order[k]. Returns the image and the glTF UV (N, 2) of each instance's patch centre (a texel centre)."""
    n = len(colors)
    cols = 1
    while cols * cols < n:
        cols *= 2
    cols = max(cols, 16)
    size = cols * PATCH
    img = np.zeros((cols, cols, 3), np.uint8)
    r, c = np.divmod(order, cols)
    img[r, c] = colors
    img = np.repeat(np.repeat(img, PATCH, axis=0), PATCH, axis=1)
    centre = PATCH // 2 + 0.5  # the texel just past the middle: its neighbours are in the same patch
    uv = np.stack([(c * PATCH + centre) / size, (r * PATCH + centre) / size], 1).astype(np.float32)
    return img, uv


# --- MP3D ----------------------------------------------------------------------------------------------------
def semantic_ply(positions: np.ndarray, colors: np.ndarray, faces: np.ndarray, object_id: np.ndarray) -> bytes:
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(positions)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {len(faces)}\n"
        "property list uchar int vertex_indices\nproperty int object_id\nend_header\n"
    ).encode("ascii")
    vdt = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
    v = np.empty(len(positions), vdt)
    v["p"], v["c"] = positions, colors
    fdt = np.dtype([("n", "u1"), ("v", "<i4", 3), ("o", "<i4")])
    f = np.empty(len(faces), fdt)
    f["n"], f["v"], f["o"] = 3, faces.astype(np.int64), object_id
    return header + v.tobytes() + f.tobytes()


def fmt(x) -> str:
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, str):
        return x
    v = float(x)
    s = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def house_line(tag: str, *fields) -> str:
    return "  ".join([tag] + [fmt(f) for f in fields])
