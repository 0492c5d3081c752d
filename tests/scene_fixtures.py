"""Small hand-written scene files in the HM3D v0.2 and Matterport3D release formats, written with pygltflib /
numpy / struct, independent of both the loaders and the demo generator (so neither can share one misunderstanding
with the other). Used by tests/test_scenes_*.py, test_house.py and test_scan.py."""
from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pygltflib
from PIL import Image


def png_bytes(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def jpeg_bytes(img: np.ndarray, quality: int = 95) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.asarray(img, np.uint8)).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def write_glb(path, prims, node: dict | None = None, image_mime: str = "image/png", basis_ext: str | None = None) -> Path:
    """prims: list of dicts with ``positions`` (N,3), ``indices`` (M,3), optional ``uv`` (N,2) in glTF
    convention (v down: (0,0) = top-left of the image), ``image`` (encoded bytes) and ``colors`` (N,3 float,
    linear). ``node``: extra fields of the one node (matrix / rotation / translation / scale).
    ``basis_ext``: images are referenced through this texture extension (GOOGLE_texture_basis, the legacy one of
    HM3D .basis.glb, or KHR_texture_basisu)."""
    blob = bytearray()
    views, accessors, meshes_prims, images, textures, materials = [], [], [], [], [], []

    def add_view(data: bytes, target=None):
        while len(blob) % 4:
            blob.append(0)
        v = pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data))
        if target:
            v.target = target
        blob.extend(data)
        views.append(v)
        return len(views) - 1

    def add_acc(arr, ctype, typ, target=None, minmax=False):
        arr = np.ascontiguousarray(arr)
        vi = add_view(arr.tobytes(), target)
        a = pygltflib.Accessor(bufferView=vi, componentType=ctype, count=len(arr), type=typ)
        if minmax and len(arr) and np.isfinite(arr).all():
            a.min = arr.min(axis=0).tolist()
            a.max = arr.max(axis=0).tolist()
        accessors.append(a)
        return len(accessors) - 1

    for p in prims:
        attrs = pygltflib.Attributes(POSITION=add_acc(np.asarray(p["positions"], np.float32), pygltflib.FLOAT,
                                                      pygltflib.VEC3, pygltflib.ARRAY_BUFFER, minmax=True))
        if "uv" in p:
            attrs.TEXCOORD_0 = add_acc(np.asarray(p["uv"], np.float32), pygltflib.FLOAT, pygltflib.VEC2,
                                       pygltflib.ARRAY_BUFFER)
        if "colors" in p:
            attrs.COLOR_0 = add_acc(np.asarray(p["colors"], np.float32), pygltflib.FLOAT, pygltflib.VEC3,
                                    pygltflib.ARRAY_BUFFER)
        ind = add_acc(np.asarray(p["indices"], np.uint32).reshape(-1), pygltflib.UNSIGNED_INT, pygltflib.SCALAR,
                      pygltflib.ELEMENT_ARRAY_BUFFER)
        prim = pygltflib.Primitive(attributes=attrs, indices=ind)
        if "image" in p:
            images.append(pygltflib.Image(bufferView=add_view(p["image"]), mimeType=p.get("mime", image_mime)))
            if basis_ext:
                textures.append(pygltflib.Texture(extensions={basis_ext: {"source": len(images) - 1}}))
            else:
                textures.append(pygltflib.Texture(source=len(images) - 1))
            materials.append(pygltflib.Material(pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                baseColorTexture=pygltflib.TextureInfo(index=len(textures) - 1))))
            prim.material = len(materials) - 1
        meshes_prims.append(prim)
    g = pygltflib.GLTF2(
        scene=0, scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(mesh=0, **(node or {}))],
        meshes=[pygltflib.Mesh(primitives=meshes_prims)],
        accessors=accessors, bufferViews=views, buffers=[pygltflib.Buffer(byteLength=len(blob))],
        images=images, textures=textures, materials=materials,
    )
    if basis_ext:
        g.extensionsUsed = [basis_ext]
    g.set_binary_blob(bytes(blob))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    g.save_binary(str(path))
    return path


def quad(x0, y0, x1, y1, z=0.0):
    """A horizontal quad (two triangles, facing +Z) with glTF UVs: u along x, v down along -y."""
    pos = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], np.float64)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float64)
    return pos, np.array([[0, 1, 2], [0, 2, 3]]), uv


# ---- HM3D -------------------------------------------------------------------------------------------------
SEM_TXT = (
    "HM3D Semantic Annotations\n"
    '1,FF0000,"Kitchen  Cabinet, Lower",0\n'
    '2,00FF00,"chair",3\n'
    '7,0000FF,"unused thing",1\n'
)


def write_hm3d_scene(root, folder="00800-TEEsavR23oF", split="val", txt=SEM_TXT) -> Path:
    """One HM3D scene: a colour glb (one textured quad at z=0 from x 0..2, y 0..1, plus a 'table top' at
    z=2.5) and a semantic glb over the same quad whose 4x2 texture has two colour patches: the left half red
    (instance 1), the right half green (instance 2); plus a grey texel column never listed (-> id 0)."""
    hash_ = folder.split("-", 1)[1]
    d = Path(root) / split / folder if split else Path(root) / folder
    d.mkdir(parents=True, exist_ok=True)
    pos, tri, uv = quad(0, 0, 2, 1)
    top_pos, top_tri, top_uv = quad(0.5, 0.2, 1.0, 0.7, z=2.5)
    color_img = np.zeros((8, 8, 3), np.uint8)
    color_img[:4] = (200, 30, 30)  # top half red, bottom half blue: checks the V convention
    color_img[4:] = (30, 30, 200)
    write_glb(d / f"{hash_}.glb", [
        {"positions": pos, "indices": tri, "uv": uv, "image": png_bytes(color_img)},
        {"positions": top_pos, "indices": top_tri, "uv": top_uv, "image": png_bytes(color_img)},
    ])
    # the semantic quad is split in two halves along x, each with its own faces (like HM3D per-instance islands)
    spos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0]], float)
    stri = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    # texture 4 wide x 2 high: columns 0-1 red, column 2 green, column 3 grey (unlisted)
    sem = np.zeros((2, 4, 3), np.uint8)
    sem[:, 0:2] = (255, 0, 0)
    sem[:, 2] = (0, 255, 0)
    sem[:, 3] = (128, 128, 128)
    # left half faces: UVs inside columns 0-1 (u in 0.05..0.45); right half: column 2 (u in 0.55..0.7)
    suv = np.array([[0.05, 0.9], [0.45, 0.9], [0.45, 0.1], [0.05, 0.1],
                    [0.55, 0.9], [0.7, 0.9], [0.7, 0.1], [0.55, 0.1]], float)
    colors = np.full((8, 3), 0.5)
    write_glb(d / f"{hash_}.semantic.glb", [{"positions": spos, "indices": stri, "uv": suv,
                                              "image": png_bytes(sem), "colors": colors}])
    if txt is not None:
        (d / f"{hash_}.semantic.txt").write_text(txt)
    return d


# ---- MP3D -------------------------------------------------------------------------------------------------
def write_ply(path, vertices, faces, object_ids, colors=None, face_props=None) -> Path:
    """Binary little-endian PLY: vertex float x,y,z + uchar red,green,blue; face list uchar int + int props."""
    vertices = np.asarray(vertices, np.float32)
    faces = np.asarray(faces, np.int32)
    colors = np.full((len(vertices), 3), 128, np.uint8) if colors is None else np.asarray(colors, np.uint8)
    props = face_props or {"object_id": object_ids}
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {len(vertices)}",
            "property float x", "property float y", "property float z",
            "property uchar red", "property uchar green", "property uchar blue",
            f"element face {len(faces)}", "property list uchar int vertex_indices"]
    head += [f"property int {k}" for k in props]
    out = bytearray(("\n".join(head + ["end_header"]) + "\n").encode("ascii"))
    for v, c in zip(vertices, colors):
        out += struct.pack("<fffBBB", *v, *c)
    cols = [np.asarray(v, np.int32) for v in props.values()]
    for i, f in enumerate(faces):
        out += struct.pack("<B3i", 3, *f) + struct.pack("<" + "i" * len(cols), *[int(c[i]) for c in cols])
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(bytes(out))
    return Path(path)


HOUSE = """ASCII 1.1
H  test_house house  0 0 0 0 2 2 3 2 0 2  0 0 0 0 0  -1 -1 -0.1 6 5 6  0 0 0 0 0
L  0 1 -  2 2 0.0  -1 -1 -0.1 6 5 2.9  0 0 0 0 0
L  1 1 -  2 2 3.0  -1 -1 2.9 6 5 6  0 0 0 0 0
R  0 0 0 0 k  1 1 0.0  -1 -1 -0.1 3 5 2.8  2.8 0 0 0 0
R  1 1 0 0 b  1 1 3.0  -1 -1 2.9 3 5 5.8  2.8 0 0 0 0
C  0 3 chair 3 chair 0 0 0 0 0
C  1 24 kitchen#cabinet 7 cabinet 0 0 0 0 0
C  2 1 wall 1 wall 0 0 0 0 0
O  0 0 0  1 1 0.5  1 0 0  0 1 0  0.25 0.5 0.5  0 0 0 0 0 0 0 0
O  1 1 1  2 1 3.5  0.70710678 0.70710678 0  -0.70710678 0.70710678 0  1 0.5 0.5  0 0 0 0 0 0 0 0
E  0 0 11 1.0  1 1 0.5  0.75 0.5 0 1.25 1.5 1  0 0 0 0 0
E  1 1 12 1.0  2 1 3.5  1 0 3 3 2 4  0 0 0 0 0
"""
