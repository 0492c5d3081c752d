"""The compiled / vectorised paths of the scan and the navigation grid give the numbers of the numpy code they
replaced (kept here, in its old form, as the reference): the navgrid occupancy, the HM3D id decoding, face-id
estimate and instance boxes, the floors' height candidates and bounds."""
import warnings

import numpy as np
import pytest

from ltrrie.geometry import navgrid
from ltrrie.geometry.floors import height_candidates, nan_bounds
from ltrrie.geometry.raycast import face_normals_areas
from ltrrie.sources import hm3d
from ltrrie.sources.base import TexturedMesh, texel_index
from ltrrie.sources.objects import instance_boxes


def _occupancy_numpy(vertices, faces, origin, shape, resolution, z_lo, z_hi):
    v, f = np.asarray(vertices), np.asarray(faces)
    occ = np.zeros(shape, dtype=bool)
    fz = v[f][:, :, 2]
    sel = (fz.max(axis=1) >= z_lo) & (fz.min(axis=1) <= z_hi)
    for pts in navgrid.sample_triangles(v, f[sel], resolution / 2.0):
        pts = pts[(pts[:, 2] >= z_lo) & (pts[:, 2] <= z_hi)]
        c = np.floor((pts[:, 0] - origin[0]) / resolution + 0.5).astype(np.int64)
        r = np.floor((pts[:, 1] - origin[1]) / resolution + 0.5).astype(np.int64)
        ok = (r >= 0) & (r < shape[0]) & (c >= 0) & (c < shape[1])
        occ[r[ok], c[ok]] = True
    return occ


def test_occupancy_matches_sampled_points():
    rng = np.random.default_rng(0)
    for trial in range(12):
        n = int(rng.integers(3, 400))
        scale = float(rng.uniform(0.02, 2.0))
        v = rng.normal(size=(n, 3)) * scale
        if trial % 3 == 0:
            v = v.astype(np.float32)
        if trial % 4 == 1:
            v[rng.integers(0, n, 2), rng.integers(0, 3, 2)] = np.nan
        f = rng.integers(0, n, size=(2 * n, 3))
        res = float(rng.choice([0.05, 0.037, 0.1]))
        origin = rng.normal(size=2) * 0.3 - 2 * scale
        shape = (int(rng.integers(5, 90)), int(rng.integers(5, 90)))
        z_lo = float(rng.normal() * scale)
        z_hi = z_lo + abs(float(rng.normal())) * scale
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the numpy reference casts nan to int
            want = _occupancy_numpy(v, f, origin, shape, res, z_lo, z_hi)
        got = navgrid.occupancy(v, f, origin, shape, res, z_lo, z_hi)
        assert got.any() or not want.any()
        np.testing.assert_array_equal(got, want)


def _decode_ids_lut(texture, entries):
    lut = np.zeros(1 << 24, np.int32)
    lut[np.array([e.rgb for e in entries], np.int64)] = np.array([e.instance_id for e in entries], np.int32)
    return lut[hm3d.pack_rgb(texture)]


def _estimate_numpy(mesh, id_textures):
    out = np.zeros(mesh.triangle_count, np.int32)
    uv = np.asarray(mesh.uv, np.float32)
    for t, ids_img in enumerate(id_textures):
        sel = np.flatnonzero(mesh.face_texture == t)
        if not len(sel):
            continue
        f = mesh.faces[sel]
        corners = [uv[f[:, k]] for k in range(3)]
        cen = (corners[0] + corners[1] + corners[2]) / 3.0
        ids = ids_img[texel_index(cen, *ids_img.shape, mesh.wrap_of(t))]
        for c in corners:
            miss = np.flatnonzero(ids == 0)
            ids[miss] = ids_img[texel_index(0.6 * c[miss] + 0.4 * cen[miss], *ids_img.shape, mesh.wrap_of(t))]
        out[sel] = ids
    return out


def _boxes_numpy(mesh, id_textures, face_ids):
    """sampled_instance_boxes as it was: every face's 10 samples with numpy, the boxes by instance_boxes."""
    uv = np.asarray(mesh.uv, np.float32)
    verts = np.asarray(mesh.vertices, np.float32)
    mixed = np.zeros(len(face_ids), bool)
    pid_parts, pts_parts = [], []
    for t, ids_img in enumerate(id_textures):
        sel = np.flatnonzero(mesh.face_texture == t)
        f = mesh.faces[sel]
        suv = np.einsum("kc,ncd->nkd", hm3d._SAMPLE_W, uv[f])
        ids = ids_img[texel_index(suv, *ids_img.shape, mesh.wrap_of(t))]
        mix = ((ids > 0) & (ids != face_ids[sel][:, None])).any(axis=1)
        if not mix.any():
            continue
        mixed[sel[mix]] = True
        n_idx, k_idx = np.nonzero(ids[mix] > 0)
        pts_parts.append(np.einsum("mc,mcd->md", hm3d._SAMPLE_W[k_idx], verts[f[mix][n_idx]]))
        pid_parts.append(ids[mix][n_idx, k_idx])
    boxes = instance_boxes(mesh.vertices, mesh.faces, np.where(mixed, 0, face_ids))
    pid, pts = np.concatenate(pid_parts), np.concatenate(pts_parts).astype(np.float64)
    for i in np.unique(pid):
        a_, b_ = pts[pid == i].min(axis=0), pts[pid == i].max(axis=0)
        old = boxes.get(int(i))
        boxes[int(i)] = np.stack([a_, b_]) if old is None else np.stack([np.minimum(old[0], a_),
                                                                          np.maximum(old[1], b_)])
    return boxes


@pytest.mark.parametrize("wrap", [None, (1, 1), (2, 0), (0, 2)])
def test_hm3d_ids_estimate_and_boxes_match_numpy(wrap):
    rng = np.random.default_rng(3)
    for trial in range(6):
        nv, nf, ntex = int(rng.integers(3, 300)), int(rng.integers(1, 600)), int(rng.integers(1, 3))
        h, w = int(rng.integers(1, 40)), int(rng.integers(1, 40))
        entries = [hm3d.TxtEntry(i + 1, "", int(c), "x", 0, i)
                   for i, c in enumerate(rng.choice(1 << 24, size=int(rng.integers(1, 20)), replace=False))]
        colours = np.array([e.rgb for e in entries] + [0, 12345])
        textures = []
        for _ in range(ntex):
            packed = rng.choice(colours, size=(h, w))
            textures.append(np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], -1).astype(np.uint8))
        ids = [hm3d.decode_ids(t, entries) for t in textures]
        for got, t in zip(ids, textures):
            np.testing.assert_array_equal(got, _decode_ids_lut(t, entries))
        uv = rng.normal(size=(nv, 2)) * rng.choice([0.3, 3.0])
        uv[:5] = rng.integers(-2 * w, 2 * w, size=(5, 2)) / w  # on texel edges
        mesh = TexturedMesh(rng.normal(size=(nv, 3)), rng.integers(0, nv, size=(nf, 3)), uv=uv.astype(np.float32),
                            face_texture=rng.integers(-1, ntex, size=nf).astype(np.int32))
        if trial % 2:  # zeros of both signs: the boxes' zero bounds must come out as numpy's
            mesh.vertices[rng.integers(0, nv, nv // 2)] = rng.choice([0.0, -0.0, 1.0], size=(nv // 2, 3))
        if wrap is not None:
            mesh.texture_wrap = np.array([wrap] * ntex)
        est = hm3d.estimate_face_ids(mesh, ids)
        np.testing.assert_array_equal(est, _estimate_numpy(mesh, ids))
        face_ids = rng.integers(0, len(entries) + 1, size=nf).astype(np.int32)
        got, want = hm3d.sampled_instance_boxes(mesh, ids, face_ids), _boxes_numpy(mesh, ids, face_ids)
        assert sorted(got) == sorted(want)
        for k in want:
            np.testing.assert_array_equal(got[k], want[k])
            np.testing.assert_array_equal(np.signbit(got[k]), np.signbit(want[k]))


def test_decode_ids_search_and_table_agree():
    rng = np.random.default_rng(1)
    entries = [hm3d.TxtEntry(i + 1, "", int(c), "x", 0, i) for i, c in enumerate(rng.choice(1 << 24, 50, False))]
    tex = rng.integers(0, 256, size=(1100, 1000, 3)).astype(np.uint8)  # above the search's size: the table
    tex[::7, ::3] = [[(entries[3].rgb >> 16) & 255, (entries[3].rgb >> 8) & 255, entries[3].rgb & 255]]
    small = tex[:64, :64]
    np.testing.assert_array_equal(hm3d.decode_ids(tex, entries), _decode_ids_lut(tex, entries))
    np.testing.assert_array_equal(hm3d.decode_ids(small, entries), _decode_ids_lut(small, entries))
    assert (hm3d.decode_ids(small, entries) == 4).any()
    assert not hm3d.decode_ids(small, []).any()


def test_height_candidates_chunks_and_bounds():
    rng = np.random.default_rng(2)
    # flat floors at three heights (triangles of a jittered grid) among random clutter
    xy = rng.uniform(0, 6, size=(1500, 2))
    floors = [np.column_stack([xy, np.full(len(xy), z)]) for z in (0.0, 1.21, 2.93)]
    v = np.concatenate(floors + [rng.normal(size=(1500, 3)) * 3])
    f = np.concatenate([np.sort(rng.integers(0, 1500, size=(3000, 3)), axis=1) + 1500 * k for k in range(4)])
    f = np.concatenate([f, f[:, ::-1]])  # both windings: one of each pair faces up
    whole = height_candidates(v, f, chunk=1 << 30)
    assert len(whole) >= 3
    for chunk in (1, 7, 1000):
        assert height_candidates(v, f, chunk=chunk) == whole
    n_, area = face_normals_areas(v, f)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    np.testing.assert_array_equal(area, 0.5 * np.linalg.norm(cross, axis=1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for vv in (v, v.astype(np.float32), rng.choice([-1.0, -0.0, 0.0, 2.0, np.nan], size=(37, 3))):
            want = np.stack([np.nanmin(vv, axis=0), np.nanmax(vv, axis=0)])
            got = nan_bounds(vv)
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
