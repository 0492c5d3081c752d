"""Texture wrap modes from glTF samplers (wrapS / wrapT: REPEAT, CLAMP_TO_EDGE, MIRRORED_REPEAT): read by the glTF
loader, honoured by the raycast renderer's colour and id kernels and by the HM3D object boxes."""
import math

import numpy as np
import pygltflib as gl
import pytest

from ltrrie.core.errors import InputError
from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov, project
from ltrrie.core.records import Scene
from ltrrie.stages.render.raycast import RaycastBackend
from ltrrie.sources.base import (WRAP_CLAMP, WRAP_MIRROR, WRAP_REPEAT, LoadedScene, SemanticLayer, TexturedMesh,
                                texel_index, wrap_index)
from ltrrie.sources.formats.gltf import load_mesh

# a 2x2 texture: (row, col) -> colour; row 0 is the top (v = 1)
TEX = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
SIZE = 3.0  # metres; uv runs from -1 to 2 across the quad: three tiles a side


def test_wrap_index_by_hand():
    i = np.arange(-4, 6)
    assert wrap_index(i, 2, WRAP_REPEAT).tolist() == [0, 1, 0, 1, 0, 1, 0, 1, 0, 1]
    assert wrap_index(i, 2, WRAP_CLAMP).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 1, 1]
    # mirrored: ... 1 0 | 0 1 | 1 0 | 0 1 ...  (the texture, then its mirror image)
    assert wrap_index(i, 2, WRAP_MIRROR).tolist() == [0, 1, 1, 0, 0, 1, 1, 0, 0, 1]


def _quad(wrap, ids=None):
    v = np.array([[0, 0, 0], [SIZE, 0, 0], [SIZE, SIZE, 0], [0, SIZE, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    uv = v[:, :2] / SIZE * 3.0 - 1.0
    mesh = TexturedMesh(vertices=v, faces=f, uv=uv, face_texture=np.zeros(2, np.int32), textures=[TEX],
                        texture_wrap=np.array([wrap]))
    sem = None if ids is None else SemanticLayer(mesh=mesh, id_textures=[ids])
    rec = Scene(env_id="generic-wrap", source="generic", scene_id="wrap", triangle_count=2,
                bounds=mesh.bounds().tolist())
    return LoadedScene(record=rec, color=mesh, semantic=sem)


def _expected(u, v, wrap):
    row, col = texel_index(np.array([[u, v]]), 2, 2, wrap)
    return tuple(TEX[row[0], col[0]])


@pytest.mark.parametrize("wrap", [(WRAP_REPEAT, WRAP_REPEAT), (WRAP_CLAMP, WRAP_CLAMP), (WRAP_MIRROR, WRAP_MIRROR),
                                  (WRAP_CLAMP, WRAP_MIRROR)])
@pytest.mark.parametrize("texture_filter", ["bilinear", "mipmap"])
def test_colour_and_ids_follow_the_wrap_mode_outside_the_texture(wrap, texture_filter):
    ids = np.array([[1, 2], [3, 4]], np.int32)
    scene = _quad(wrap, ids)
    intr = intrinsics_from_hfov(360, 360, 90)
    T = camera_to_world_from_yaw([SIZE / 2, SIZE / 2, SIZE / 2], math.radians(90), math.radians(-90))
    r = RaycastBackend(scene, texture_filter=texture_filter).render(intr, T)
    # at every texel centre of the nine tiles (u, v = k + 0.25 or k + 0.75), the texel the mode names
    checked = 0
    for u in np.arange(-0.75, 2.0, 0.5):
        for v in np.arange(-0.75, 2.0, 0.5):
            xy = (np.array([u, v]) + 1.0) / 3.0 * SIZE
            px, _ = project(np.array([[xy[0], xy[1], 0.0]]), T, intr)
            c, rr = int(px[0, 0]), int(px[0, 1])
            want = _expected(u, v, wrap)
            assert np.abs(r.rgb[rr, c].astype(int) - want).max() <= 8, (u, v, wrap, r.rgb[rr, c], want)  # 60 px a texel
            row, col = texel_index(np.array([[u, v]]), 2, 2, wrap)
            assert r.instances[rr, c] == ids[row[0], col[0]], (u, v)
            checked += 1
    assert checked == 36
    # the hand-checked cases: u = 1.25 is texel column 2 -> REPEAT 0, CLAMP 1, MIRROR 1; u = 1.75 (column 3) -> 1, 1, 0
    by_hand = {WRAP_REPEAT: (0, 1), WRAP_CLAMP: (1, 1), WRAP_MIRROR: (1, 0)}[wrap[0]]
    assert [texel_index(np.array([[u, 0.75]]), 2, 2, wrap)[1][0] for u in (1.25, 1.75)] == list(by_hand)


def test_clamped_bilinear_does_not_blend_in_the_opposite_edge():
    """Just inside the right edge of a 1x2 texture (black | white), REPEAT blends towards the first texel (black),
    CLAMP_TO_EDGE stays white."""
    tex = np.zeros((1, 2, 3), np.uint8)
    tex[0, 1] = 255
    out = {}
    for mode in (WRAP_REPEAT, WRAP_CLAMP):
        v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
        mesh = TexturedMesh(vertices=v, faces=np.array([[0, 1, 2], [0, 2, 3]]), uv=v[:, :2],
                            face_texture=np.zeros(2, np.int32), textures=[tex], texture_wrap=np.array([[mode, mode]]))
        scene = LoadedScene(record=Scene(env_id="generic-edge", source="generic", scene_id="edge"), color=mesh)
        intr = intrinsics_from_hfov(200, 200, 60)
        T = camera_to_world_from_yaw([0.5, 0.5, 1.2], math.radians(90), math.radians(-90))
        rgb = RaycastBackend(scene, texture_filter="bilinear").render(intr, T).rgb
        px, _ = project(np.array([[0.98, 0.5, 0.0]]), T, intr)  # u = 0.98: texel coordinate x = 1.46
        out[mode] = int(rgb[int(px[0, 1]), int(px[0, 0]), 0])
    assert out[WRAP_CLAMP] == 255
    assert 90 < out[WRAP_REPEAT] < 180  # 46 % of the way to the black first texel


def _glb(path, samplers, texture_samplers):
    """A glb of one textured quad per texture, every texture showing the same PNG image."""
    import cv2

    png = cv2.imencode(".png", TEX[..., ::-1])[1].tobytes()
    blob = bytearray()

    def view(data: bytes, target=None):
        while len(blob) % 4:
            blob.append(0)
        off = len(blob)
        blob.extend(data)
        views.append(gl.BufferView(buffer=0, byteOffset=off, byteLength=len(data), target=target))
        return len(views) - 1

    views, accessors, prims = [], [], []
    for k in range(len(texture_samplers)):
        pos = np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], np.float32) + [2 * k, 0, 0]
        uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
        idx = np.array([0, 1, 2, 0, 2, 3], np.uint32)
        accessors.append(gl.Accessor(bufferView=view(pos.astype(np.float32).tobytes(), gl.ARRAY_BUFFER),
                                     componentType=gl.FLOAT, count=4, type=gl.VEC3, min=pos.min(0).tolist(),
                                     max=pos.max(0).tolist()))
        accessors.append(gl.Accessor(bufferView=view(uv.tobytes(), gl.ARRAY_BUFFER), componentType=gl.FLOAT,
                                     count=4, type=gl.VEC2))
        accessors.append(gl.Accessor(bufferView=view(idx.tobytes(), gl.ELEMENT_ARRAY_BUFFER),
                                     componentType=gl.UNSIGNED_INT, count=6, type=gl.SCALAR))
        prims.append(gl.Primitive(attributes=gl.Attributes(POSITION=3 * k, TEXCOORD_0=3 * k + 1), indices=3 * k + 2,
                                  material=k))
    image = gl.Image(bufferView=view(png), mimeType="image/png")
    doc = gl.GLTF2(
        asset=gl.Asset(version="2.0"), scene=0, scenes=[gl.Scene(nodes=[0])], nodes=[gl.Node(mesh=0)],
        meshes=[gl.Mesh(primitives=prims)], accessors=accessors, bufferViews=views, images=[image],
        buffers=[gl.Buffer(byteLength=len(blob))], samplers=[gl.Sampler(**s) for s in samplers],
        textures=[gl.Texture(source=0, sampler=s) for s in texture_samplers],
        materials=[gl.Material(pbrMetallicRoughness=gl.PbrMetallicRoughness(baseColorTexture=gl.TextureInfo(index=k)))
                   for k in range(len(texture_samplers))])
    doc.set_binary_blob(bytes(blob))
    path.write_bytes(b"".join(doc.save_to_bytes()))
    return path


def test_gltf_samplers_are_read_per_texture(tmp_path):
    samplers = [{"wrapS": 33071, "wrapT": 33648}, {}]  # CLAMP_TO_EDGE / MIRRORED_REPEAT; defaults (REPEAT)
    mesh, _ = load_mesh(_glb(tmp_path / "s.glb", samplers, [0, 1, None, 0]))
    # one slot per (image, wrap modes): the sampler-less texture and the default sampler are both REPEAT
    assert mesh.texture_wrap.tolist() == [[WRAP_CLAMP, WRAP_MIRROR], [WRAP_REPEAT, WRAP_REPEAT]]
    assert len(mesh.textures) == 2 and mesh.textures[0] is mesh.textures[1]  # the image is decoded once
    assert mesh.face_texture.tolist() == [0, 0, 1, 1, 1, 1, 0, 0]
    plain, _ = load_mesh(_glb(tmp_path / "p.glb", [{}], [0]))
    assert plain.texture_wrap is None and plain.wrap_of(0) == (WRAP_REPEAT, WRAP_REPEAT)


@pytest.mark.parametrize("samplers,tex_sampler,why", [
    ([{"wrapS": 12345}], 0, "sampler 0: wrapS is 12345, not a glTF wrap mode"),
    ([{}], 3, "texture 0: sampler 3 does not exist"),
])
def test_a_bad_sampler_names_the_file(tmp_path, samplers, tex_sampler, why):
    path = _glb(tmp_path / "bad.glb", samplers, [tex_sampler])
    with pytest.raises(InputError, match=why) as e:
        load_mesh(path)
    assert "bad.glb" in str(e.value)
