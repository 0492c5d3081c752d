"""The semantic detector's per-view fast paths give what the per-instance ones gave, bit for bit:
``InstanceMeshes.visibilities`` (projected triangles decide most samples, only those near an edge are ray cast)
against ``InstanceMeshes.visibility`` (a ray per sample), and the one-pass id statistics against ``np.bincount`` +
``ndimage.find_objects``."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from ltrrie.core.records import Intrinsics, View
from ltrrie.stages.detect.visibility import InstanceMeshes


def _grid_box(lo, hi, n):
    """A closed box surface, each side an n x n grid of quads (two triangles each)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    verts, faces = [], []
    t = np.linspace(0, 1, n + 1)
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        for side in (0, 1):
            base = len(verts)
            for i in range(n + 1):
                for j in range(n + 1):
                    p = lo.copy()
                    p[axis] = (lo if side == 0 else hi)[axis]
                    p[a] = lo[a] + t[i] * (hi[a] - lo[a])
                    p[b] = lo[b] + t[j] * (hi[b] - lo[b])
                    verts.append(p)
            for i in range(n):
                for j in range(n):
                    q = base + i * (n + 1) + j
                    faces += [(q, q + 1, q + n + 2), (q, q + n + 2, q + n + 1)]
    return np.array(verts), np.array(faces)


def _scene():
    parts = [  # (lo, hi, grid) per instance 1..5: integer corners, so pixel centres can meet edges exactly
        ((-1, -1, 3), (1, 1, 5), 3), ((1.5, -0.5, 2), (2.5, 0.5, 3), 1), ((-3, -2, 6), (-1, 2, 7), 8),
        ((-0.25, -0.25, 0.5), (0.25, 0.25, 0.75), 2),  # near the camera
        ((-4, -4, -1), (4, 4, 1), 4),  # around the camera: reaches its plane (the kernel gives up on it)
    ]
    verts, faces, inst, boxes = [], [], [], {}
    for k, (lo, hi, n) in enumerate(parts, start=1):
        v, f = _grid_box(lo, hi, n)
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
        inst.append(np.full(len(f), k))
        boxes[k] = [list(map(float, lo)), list(map(float, hi))]
    return InstanceMeshes(np.concatenate(verts), np.concatenate(faces), np.concatenate(inst)), boxes


def _view(T, w=64, h=48, f=40.0):
    return View(view_id="v", env_id="e", viewpoint_id="p", yaw_offset_deg=0.0,
                intrinsics=Intrinsics(width=w, height=h, fx=f, fy=f, cx=w / 2, cy=h / 2),
                camera_to_world=np.asarray(T).tolist(), width=w, height=h, image="x.jpg")


def _pose(yaw, pitch, t):
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    R = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]]) @ np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


POSES = [np.eye(4), _pose(0.3, -0.1, (0.2, 0.1, -0.5)), _pose(-0.5, 0.2, (0.0, 0.0, 1.0)),
         _pose(math.pi / 2, 0.0, (0.0, 0.0, 0.0)), _pose(0.05, 0.02, (0.5, -0.3, 2.2))]


@pytest.mark.parametrize("max_rays", [16, 300, 10000])
def test_visibilities_equal_visibility(max_rays):
    meshes, boxes = _scene()
    ids = sorted(boxes)
    seen = set()
    for T in POSES:
        view = _view(T)
        px = [100 + 7 * i for i in ids]
        got = meshes.visibilities(ids, [boxes[i] for i in ids], view, px, max_rays)
        want = [meshes.visibility(i, boxes[i], view, n, max_rays) for i, n in zip(ids, px)]
        assert got == want
        seen |= {v.method for v in got}
    assert "mesh" in seen


def test_sure_samples_agree_with_rays():
    """The kernel's sure hits and sure misses are what a ray per sample says; only a few samples are left."""
    from ltrrie.stages.detect import visibility as V
    from ltrrie.stages.detect.kernels import SURE_HIT, SURE_MISS, UNSURE, classify_samples

    meshes, boxes = _scene()
    samples = unsure = 0
    for T in POSES:
        view = _view(T, 160, 120, 100.0)
        intr, w2c = view.intrinsics, V.world_to_camera(T)
        for iid in (1, 2, 3, 4):
            uv, _ = V.box_projection(boxes[iid], view, 0.01)
            if uv is None:
                continue
            win, _ = V.pixel_window(uv, view.width, view.height)
            if win[2] <= win[0] or win[3] <= win[1]:
                continue
            cc, rr, weight = V.sample_grid(win, 4000)
            u, v = cc + 0.5, rr + 0.5
            d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1) @ T[:3, :3].T
            hit = meshes.caster(iid).cast(T[:3, 3][None, None, :], d).hit.ravel()
            lv, lf = meshes.local_mesh(iid)
            nr, nc = cc.shape
            state = np.zeros(nr * nc, np.int8)
            outs = [np.empty(1, np.int64), np.empty(1, bool), np.empty(1, bool), np.empty(nr * nc, np.int64),
                    np.empty(1, np.int64)]
            one = lambda x: np.array([x], dtype=np.int64)  # noqa: E731
            classify_samples(lv, lf, np.array([0, len(lv)]), np.array([0, len(lf)]), one(win[0]), one(win[1]),
                             one(int(round(math.sqrt(weight)))), one(nc), one(nr), one(0),
                             np.ascontiguousarray(w2c[:3, :3]), T[:3, 3].astype(np.float32).astype(float),
                             intr.fx, intr.fy, intr.cx, intr.cy, view.width, view.height, state, *outs)
            if outs[2][0]:
                continue
            assert hit[state == SURE_HIT].all() and not hit[state == SURE_MISS].any()
            assert outs[0][0] == (state == SURE_HIT).sum() and outs[4][0] == (state == UNSURE).sum()
            samples += state.size
            unsure += int((state == UNSURE).sum())
    assert samples > 5000 and unsure < 0.3 * samples


def test_instance_stats_equal_bincount_find_objects():
    from ltrrie.stages.detect.kernels import instance_stats

    rng = np.random.default_rng(3)
    ids = np.zeros((40, 50), np.uint16)
    for k in range(1, 12):
        r, c = rng.integers(0, 40), rng.integers(0, 50)
        ids[r:r + rng.integers(1, 12), c:c + rng.integers(1, 15)] = k
    ids[5, 7] = 300  # beyond the labelled ids: ignored
    labelled = [2, 3, 5, 8, 9, 11, 20]
    dense = np.full(21, -1, np.int64)
    dense[labelled] = np.arange(len(labelled))
    counts = np.zeros(len(labelled), np.int64)
    boxes = np.empty((len(labelled), 4), np.int64)
    instance_stats(ids, dense, counts, boxes)
    want = np.bincount(ids.ravel(), minlength=301)
    slices = ndimage.find_objects(ids.astype(np.int64), max_label=20)
    for k, iid in enumerate(labelled):
        assert counts[k] == want[iid]
        if want[iid]:
            rows, cols = slices[iid - 1]
            assert tuple(boxes[k]) == (rows.start, cols.start, rows.stop - 1, cols.stop - 1)
