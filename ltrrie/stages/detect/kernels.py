"""Compiled per-view kernels of the ``semantic`` detector and of the filter stage's artifact check (numba, serial,
cached on disk next to this file).

``instance_stats``: one pass over a view's id image gives every labelled instance's pixel count and tight box (what
``np.bincount`` plus ``ndimage.find_objects`` gave, without a pass per label).

``faces_by_instance`` and ``local_faces``: what ``InstanceMeshes`` made with numpy sorts (a stable argsort of the
scene's per-face instance ids, ``np.unique`` with its inverse per instance), by counting and marking: the same
arrays.

``region_pits``: the filter stage's count of depth pits in a box's region (metres, or millimetres through a
float32 table), one pass.

``classify_samples``: the mesh visible-fraction method casts one ray per sample of a regular pixel grid against an
instance's own triangles and counts the hits. Most samples are decided without a ray: the kernel projects each
triangle of the instance (all its vertices in front of the camera) into the image and marks a sample *sure hit*
when its pixel centre lies inside the projected triangle by more than a margin, *sure miss* when it is outside
every triangle by more than that margin; only the samples within the margin of some edge are left for the ray
caster. The margin covers the float32 rounding of the rays and of Embree's intersection test many times over (it
grows with the triangle's distance-to-depth ratio, i.e. for obliquely seen and off-axis triangles), so the counts
are those of casting every ray. A triangle that reaches the camera plane (its projection unbounded) leaves no sample
a sure miss: every sample but the other triangles' sure hits goes to the ray caster (``classify_samples`` gives up
on such an instance instead, ``fallback``: its caller casts every ray).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

SURE_MISS, UNSURE, SURE_HIT = 0, 1, 2
REL_ERR = 4e-6  # ~64 float32 epsilons: relative error allowed to the ray caster's vertex - origin differences
PIX_ERR = 1e-3  # pixels allowed to the ray directions' rounding


@njit(cache=True, nogil=True)
def instance_stats(ids, dense, counts, boxes):  # pragma: no cover - compiled
    """For every pixel whose id ``v`` has ``dense[v] >= 0`` (``v < len(dense)``): ``counts[dense[v]] += 1`` and
    its box ``boxes[k] = (row0, col0, row1, col1)`` (inclusive) grows to cover it. ``counts`` must start at 0."""
    H, W = ids.shape
    n = dense.shape[0]
    for r in range(H):
        for c in range(W):
            v = ids[r, c]
            if v < 0 or v >= n:
                continue
            k = dense[v]
            if k < 0:
                continue
            if counts[k] == 0:
                boxes[k, 0] = r
                boxes[k, 1] = c
                boxes[k, 2] = r
                boxes[k, 3] = c
            else:
                if c < boxes[k, 1]:
                    boxes[k, 1] = c
                if c > boxes[k, 3]:
                    boxes[k, 3] = c
                boxes[k, 2] = r  # rows come in order
            counts[k] += 1


@njit(cache=True, nogil=True)
def classify_samples(V, F, vstart, fstart, x0, y0, stride, ncols, nrows, off, Rinv, org, fx, fy, cx, cy, W, H,
                     state, n_sure, sure_outside, fallback, unsure, n_unsure):  # pragma: no cover - compiled
    """Instance i: vertices ``V[vstart[i]:vstart[i + 1]]`` (float64 world), faces ``F[fstart[i]:fstart[i + 1]]``
    (indices into the instance's vertices), sample grid columns ``x0 + j * stride`` (j < ncols), rows ``y0 + k *
    stride`` (k < nrows), pixel centres at +0.5, states at ``state[off[i] + k * ncols + j]`` (zeroed by the
    caller). Camera: world-to-camera rotation ``Rinv``, centre ``org`` (the rays' float32 origin), pinhole fx, fy,
    cx, cy. Out: the sure hits' count, whether one lies outside the W x H image, the fallback flag, and the unsure
    samples' local indices (``unsure[off[i]:off[i] + n_unsure[i]]``)."""
    classify_spans(V, F, vstart[:-1], vstart[1:], fstart[:-1], fstart[1:], x0, y0, stride, ncols, nrows, off, Rinv,
                   org, fx, fy, cx, cy, W, H, state, n_sure, sure_outside, fallback, unsure, n_unsure, True)


@njit(cache=True, nogil=True)
def classify_spans(V, F, vstart, vend, fstart, fend, x0, y0, stride, ncols, nrows, off, Rinv, org, fx, fy, cx, cy,
                   W, H, state, n_sure, sure_outside, fallback, unsure, n_unsure,
                   give_up):  # pragma: no cover - compiled
    """:func:`classify_samples` with instance i's vertices ``V[vstart[i]:vend[i]]`` and faces
    ``F[fstart[i]:fend[i]]`` given by both ends, so that the instances can be read where
    :class:`~ltrrie.stages.detect.visibility.InstanceMeshes` keeps them (no copy of a view's instances into one
    array). A triangle whose samples (those within its margin) are all sure hits already is passed over: a sample's
    state only ever rises (sure miss, unsure, sure hit), so such a triangle would change none. ``give_up`` False:
    a triangle reaching the camera plane does not make the instance a fallback; as its projection may cover any
    sample, none is a sure miss then (every sample but the other triangles' sure hits is unsure, for the rays)."""
    f = max(fx, fy)
    nv_max = 0
    for i in range(x0.shape[0]):
        nv_max = max(nv_max, vend[i] - vstart[i])
    pu_all = np.empty(nv_max)
    pv_all = np.empty(nv_max)
    z_all = np.empty(nv_max)
    r_all = np.empty(nv_max)
    pu = np.empty(3)
    pv = np.empty(3)
    ea = np.empty(3)
    eb_ = np.empty(3)
    ec = np.empty(3)
    for i in range(x0.shape[0]):
        o = off[i]
        nc = ncols[i]
        nr = nrows[i]
        st = stride[i]
        gx0 = x0[i]
        gy0 = y0[i]
        vs = vstart[i]
        for a in range(vend[i] - vs):
            px = V[vs + a, 0] - org[0]
            py = V[vs + a, 1] - org[1]
            pz = V[vs + a, 2] - org[2]
            xc = Rinv[0, 0] * px + Rinv[0, 1] * py + Rinv[0, 2] * pz
            yc = Rinv[1, 0] * px + Rinv[1, 1] * py + Rinv[1, 2] * pz
            zc = Rinv[2, 0] * px + Rinv[2, 1] * py + Rinv[2, 2] * pz
            r_all[a] = math.sqrt(px * px + py * py + pz * pz)
            z_all[a] = zc
            if zc > 0:
                pu_all[a] = fx * xc / zc + cx
                pv_all[a] = fy * yc / zc + cy
            else:
                pu_all[a] = 0.0
                pv_all[a] = 0.0
        bad = False
        unbounded = False
        for fi in range(fstart[i], fend[i]):
            zmin = np.inf
            zmax = -np.inf
            rmax = 0.0
            for k in range(3):
                a = F[fi, k]
                rmax = max(rmax, r_all[a])
                zmin = min(zmin, z_all[a])
                zmax = max(zmax, z_all[a])
                pu[k] = pu_all[a]
                pv[k] = pv_all[a]
            zeps = 1e-3 + 1e-4 * rmax
            if zmax < -zeps:
                continue  # behind the camera: no ray (t >= 0) reaches it
            if zmin <= zeps:  # reaches the camera plane: its projection is unbounded
                if give_up:
                    bad = True
                    break
                unbounded = True
                continue
            q = rmax / zmin
            delta = f * REL_ERR * q * (1.0 + 2.0 * q) + PIX_ERR  # pixels a vertex may be off by
            eb = 2.0 * delta + 0.01
            umin = min(pu[0], min(pu[1], pu[2]))
            umax = max(pu[0], max(pu[1], pu[2]))
            vmin = min(pv[0], min(pv[1], pv[2]))
            vmax = max(pv[0], max(pv[1], pv[2]))
            j0 = max(0, int(math.ceil((umin - eb - 0.5 - gx0) / st)))
            j1 = min(nc - 1, int(math.floor((umax + eb - 0.5 - gx0) / st)))
            if j1 < j0:
                continue
            k0 = max(0, int(math.ceil((vmin - eb - 0.5 - gy0) / st)))
            k1_ = min(nr - 1, int(math.floor((vmax + eb - 0.5 - gy0) / st)))
            if k1_ < k0:
                continue
            covered = True
            for kr in range(k0, k1_ + 1):
                for s in range(o + kr * nc + j0, o + kr * nc + j1 + 1):
                    if state[s] != SURE_HIT:
                        covered = False
                        break
                if not covered:
                    break
            if covered:
                continue  # every sample it could change is a sure hit already
            lmax = 0.0
            for k in range(3):
                k1 = (k + 1) % 3
                lmax = max(lmax, math.hypot(pu[k1] - pu[k], pv[k1] - pv[k]))
            area2 = (pu[1] - pu[0]) * (pv[2] - pv[0]) - (pu[2] - pu[0]) * (pv[1] - pv[0])
            tol = 4.0 * delta * (lmax + 1.0)  # error of an edge function (px^2) for a sample near the triangle
            if abs(area2) <= 2.0 * tol:  # (nearly) edge-on: every sample near it is unsure
                for kr in range(k0, k1_ + 1):
                    for s in range(o + kr * nc + j0, o + kr * nc + j1 + 1):
                        if state[s] == SURE_MISS:
                            state[s] = UNSURE
                continue
            sgn = 1.0 if area2 > 0 else -1.0
            # edge k's function at sample (j, row kr): ea[k] * j + eb_[k] * kr + ec[k] (> 0 inside, in px^2)
            for k in range(3):
                k1 = (k + 1) % 3
                du = sgn * (pu[k1] - pu[k])
                dv = sgn * (pv[k1] - pv[k])
                # du * (sv - pv[k]) - dv * (su - pu[k]), su = gx0 + 0.5 + j * st, sv = gy0 + 0.5 + kr * st
                ea[k] = -dv * st
                eb_[k] = du * st
                ec[k] = du * (gy0 + 0.5 - pv[k]) - dv * (gx0 + 0.5 - pu[k])
            a0, a1, a2 = ea[0], ea[1], ea[2]
            for kr in range(k0, k1_ + 1):
                base = o + kr * nc
                e0 = a0 * j0 + eb_[0] * kr + ec[0]
                e1 = a1 * j0 + eb_[1] * kr + ec[1]
                e2 = a2 * j0 + eb_[2] * kr + ec[2]
                for jc in range(j0, j1 + 1):
                    s = base + jc
                    if state[s] != SURE_HIT:
                        m = min(e0, min(e1, e2))
                        if m > tol:
                            state[s] = SURE_HIT
                        elif m >= -tol:
                            state[s] = UNSURE
                    e0 += a0
                    e1 += a1
                    e2 += a2
        fallback[i] = bad
        cnt = 0
        nu = 0
        out = False
        if not bad:
            for kr in range(nr):
                rr = gy0 + kr * st
                for jc in range(nc):
                    s = o + kr * nc + jc
                    if state[s] == SURE_HIT:
                        cnt += 1
                        cc = gx0 + jc * st
                        if cc < 0 or cc >= W or rr < 0 or rr >= H:
                            out = True
                    elif state[s] == UNSURE or unbounded:
                        unsure[o + nu] = kr * nc + jc
                        nu += 1
        n_sure[i] = cnt
        sure_outside[i] = out
        n_unsure[i] = nu


@njit(cache=True, nogil=True)
def faces_by_instance(face_instance, max_id):  # pragma: no cover - compiled
    """The faces of each instance id 1..``max_id`` in face order: ``order[starts[i]:starts[i + 1]]`` are the faces
    of id i (what ``np.argsort(face_instance, kind="stable")`` lists for that id); ids <= 0 are left out."""
    starts = np.zeros(max_id + 2, dtype=np.int64)
    for f in range(face_instance.shape[0]):
        v = face_instance[f]
        if v > 0:
            starts[v + 1] += 1
    for i in range(1, max_id + 2):
        starts[i] += starts[i - 1]
    order = np.empty(starts[max_id + 1], dtype=np.int64)
    pos = starts[:-1].copy()
    for f in range(face_instance.shape[0]):
        v = face_instance[f]
        if v > 0:
            order[pos[v]] = f
            pos[v] += 1
    return order, starts


@njit(cache=True, nogil=True)
def local_faces(faces, order, mark):  # pragma: no cover - compiled
    """The vertices used by the faces ``faces[order]`` (sorted) and those faces as indices into them: what
    ``np.unique(faces[order].ravel(), return_inverse=True)`` gives, reshaped to (-1, 3). ``mark``: -1 for every
    vertex of ``faces`` (scratch, left so)."""
    m = order.shape[0]
    used = np.empty(3 * m, dtype=np.int64)
    n = 0
    for i in range(m):
        for k in range(3):
            v = faces[order[i], k]
            if mark[v] < 0:
                mark[v] = 0
                used[n] = v
                n += 1
    used = np.sort(used[:n])
    for r in range(n):
        mark[used[r]] = r
    local = np.empty((m, 3), dtype=np.int64)
    for i in range(m):
        for k in range(3):
            local[i, k] = mark[faces[order[i], k]]
    for r in range(n):
        mark[used[r]] = -1
    return used, local


@njit(cache=True, nogil=True)
def region_pits(depth, lut, x0, y0, x1, y1, k, far):  # pragma: no cover - compiled
    """The filter stage's artifact check (:class:`ltrrie.stages.filters.DepthWindows`): how many pixels of the
    region [x0, x1) x [y0, y1) of ``depth`` are pits, i.e. farther than ``far`` (float32) times both neighbours
    ``k`` pixels away on one axis, both with depth. ``depth``: float32 metres with ``lut`` None, or uint16
    millimetres read as their float32 metres ``lut[mm]``. Pixel for pixel numpy's float32 comparisons, without its
    temporaries."""
    H, W = depth.shape
    vert = H > 2 * k
    horz = W > 2 * k
    n = 0
    for y in range(y0, y1):
        rows = vert and k <= y < H - k
        for x in range(x0, x1):
            mid = _metres(depth, lut, y, x)
            if rows and _pit(_metres(depth, lut, y - k, x), mid, _metres(depth, lut, y + k, x), far):
                n += 1
            elif horz and k <= x < W - k and _pit(_metres(depth, lut, y, x - k), mid,
                                                   _metres(depth, lut, y, x + k), far):
                n += 1
    return n


@njit(cache=True, nogil=True, inline="always")
def _metres(depth, lut, y, x):  # pragma: no cover - compiled
    """``depth[y, x]`` in metres: itself, or through ``lut`` (the branch is chosen when compiled: ``lut`` None)."""
    if lut is None:
        return depth[y, x]
    return lut[depth[y, x]]


@njit(cache=True, nogil=True, inline="always")
def _pit(lo, mid, hi, far):  # pragma: no cover - compiled
    """numpy's ``(lo > 0) & (hi > 0) & (mid > far * np.maximum(lo, hi))`` for one pixel (float32 throughout)."""
    return lo > 0 and hi > 0 and mid > far * max(lo, hi)
