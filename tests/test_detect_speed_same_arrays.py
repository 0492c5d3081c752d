"""The counting and marking that replaced numpy sorts in the detect and pair stages give numpy's arrays and picks:
``InstanceMeshes``' faces per instance (a stable argsort) and local meshes (``np.unique`` with its inverse), and the
pairing's greedy pick (the first of ``np.lexsort``)."""
from __future__ import annotations

import numpy as np
import pytest

from ltrrie.stages.detect.visibility import InstanceMeshes
from ltrrie.stages.pairing import _first_by


@pytest.mark.parametrize("big", [False, True])  # True: ids too large to count into place (the sorted path)
def test_instance_faces_and_local_meshes_as_numpy(big):
    rng = np.random.default_rng(5)
    n_v, n_f = 400, 900
    verts = rng.random((n_v, 3))
    faces = rng.integers(0, n_v, (n_f, 3)).astype(np.int32)
    fi = rng.choice([-1, 0, 1, 2, 5, 9, 40], n_f)  # gaps, and ids <= 0 that are no instance
    if big:
        fi = np.where(fi > 0, fi + 10**9, fi)
    m = InstanceMeshes(verts, faces, fi)
    order = np.argsort(fi, kind="stable")
    ids = sorted({int(i) for i in fi if i > 0})
    assert sorted(m._faces_of) == ids
    for iid in ids:
        want = order[fi[order] == iid]
        assert np.array_equal(m._faces_of[iid], want)
        used, inverse = np.unique(faces[want].ravel(), return_inverse=True)
        lv, lf = m.local_mesh(iid)
        assert lv.dtype == np.float64 and lf.dtype == np.int64
        assert np.array_equal(lv, m.vertices[used].astype(np.float64))
        assert np.array_equal(lf, inverse.reshape(-1, 3))
    assert not m.has(3) and not m.has(0) and not m.has(-1)


def test_first_by_is_lexsorts_first():
    """Ties, NaN (last in numpy's sort), -0.0 == 0.0, and indices in any order."""
    rng = np.random.default_rng(0)
    for _ in range(2000):
        n = int(rng.integers(1, 40))
        cols = []
        for _k in range(4):
            kind = rng.integers(0, 3)
            cols.append(rng.integers(0, 3, 100) if kind == 0 else
                        rng.choice([0.0, -0.0, 0.5, np.nan, 1.0], 100) if kind == 1 else rng.random(100))
        idx = rng.choice(100, n, replace=False)
        if rng.random() < 0.5:
            idx = np.sort(idx)
        want = int(idx[np.lexsort(tuple(c[idx] for c in reversed(cols)))[0]])
        assert _first_by(idx, tuple((lambda c: (lambda i: c[i]))(c) for c in cols)) == want
