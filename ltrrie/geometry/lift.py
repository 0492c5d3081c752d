"""3D instances from 2D boxes: lift a detection box into the world with the view's depth and pose, and associate the
lifted detections of one environment across views into instances. For detectors that output boxes only (owlv2,
coco-json, plug-ins), whose detections carry no instance id.

Lifting one box (:func:`lift_box`):

1. a regular grid of at most ``max_samples`` pixel centres inside the box; each with depth is back-projected into
   the world (camera frame and pixel conventions of :mod:`ltrrie.core.frames`);
2. points within ``floor_tolerance`` above the floor are dropped (the floor touches whatever stands on it and
   would join it to the walls behind);
3. the remaining samples are split into *parts*: 4-neighbours on the grid belong to one part unless their depths
   differ by more than ``jump_abs + jump_rel * depth * stride`` (a depth edge);
4. the object is the nearest part among those that span the box (at least ``min_span`` of its width and of its
   height, and within ``span_slack`` of the part that spans it most): a tight box touches its object on all four
   sides; the background behind a thin object (a chair, a table, a shelf) is farther, and an occluder in front
   rarely spans the box as fully. Without such a part: the part with the most samples near the box centre. Parts
   are found on the box plus a ring around it (from ``ring_gap`` outside it): a part that goes on into the ring
   (``max_leak`` of its samples) is not what the box was drawn around, and a farther part that stays inside and
   holds ``behind_share`` of the box is taken instead (a cabinet behind a table: its visible fraction is then low);
5. a target object (a small thing on or in a receptacle) loses its support: a horizontal layer of points at the
   bottom of its part (a table top, a shelf board, a bed) holding at least ``support_fraction`` of the part and
   reaching farther back than the rest, and the object is picked again from what is left;
6. the surface point is the median of its points in the central half of the box (all of its points when too
   few); what is seen is the object's front, so its world point lies behind that, on the same ray: at the depth of
   its nearest points (10th percentile) plus half its smaller visible dimension (its thickness, guessed; at most
   ``max_push``), never nearer than the surface point. Its extent is the ``extent_percentiles`` box of its points
   (and the point), its size the larger of the box's metric width and height at the part's depth;
   ``visible_fraction`` = its samples / (its samples + samples in front of it).

Lifting one box of a photo without depth (:func:`lift_points`): the same steps on the points of a structure-from-
motion model (COLMAP) that the photo observes, instead of a grid of depth samples: the observations in the box and
the ring around it, their depths along the optical axis from their 3D points; parts link the neighbours of a
Delaunay triangulation of the observations' pixels unless their depths differ by more than ``jump_abs + jump_rel *
depth + points_slope * lateral`` (``lateral``: their distance in pixels, at most twice the median neighbour
distance, at that depth in world units: sparse neighbours are farther apart than a grid's, a surface seen at a slant
changes depth with it, and across a region without features nothing is seen), and an object part needs
``min_model_points`` points. The lifted box also lists its part's 3D point ids. A model of unknown scale
is in its own units: the metric parameters are given in metres and scaled by the model's units per metre
(:meth:`LiftParams.in_units`).

Association (:func:`associate`): detections are joined when their classes are compatible (same class, or the
same group), they come from different views, and their points are at most ``tau_abs + tau_rel * size`` apart (the
larger size of the two); or, for two items of one class marked ``overlap`` (furniture: a bed, a desk, a counter seen
from two sides, or one view showing only a part, whose visible fronts lie far apart), when the footprints of their
extents overlap by ``min_overlap`` of the smaller; or when they have one class and lie in the same geometric
segment (one standing thing, where the scene has segments); or when they observe the same 3D points of a model
(``min_shared_points`` of them and ``min_shared_share`` of the smaller item's: the same physical surface seen from two
photos). Candidate joins are taken closest first (relative to their limit); two groups merge only when no view holds
a detection of both (one instance never takes two boxes of one view) and their mean points are within the limit, or
they share a segment or 3D points, or their extents overlap so, too (no chains). Instances are numbered by their first detection in input order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np


@dataclass
class LiftParams:
    max_samples: int = 800  # pixels sampled per box at most (a regular grid)
    floor_tolerance: float = 0.04  # points this close above the floor (or below it) are floor
    jump_abs: float = 0.04  # metres: grid neighbours further apart in depth than jump_abs + jump_rel * depth * stride
    jump_rel: float = 0.025  # are on two sides of a depth edge
    min_span: float = 0.5  # the object's part spans at least this share of the box's width and height
    ring_gap: float = 0.08  # the ring around the box starts this share of the box's size outside it ...
    ring_gap_px: float = 6.0  # ... and at least this many pixels (a detector's box may cut its object a little)
    ring_width: float = 0.1  # its width, a share of the box's size ...
    ring_width_px: float = 4.0  # ... and at least this many pixels
    max_leak: float = 0.15  # a part holding this share of the ring's samples goes on beyond the box: not its object
    behind_share: float = 0.15  # ... if a farther part that stays inside holds this share of the box's samples
    span_slack: float = 0.1  # ... and nearly as much as the part that spans the box most
    support_tolerance: float = 0.02  # metres: half thickness of a support layer
    support_fraction: float = 0.15  # a support layer holds at least this share of the part's points
    min_points: int = 6  # a part with fewer samples is not an object
    front_margin: float = 0.05  # metres (plus 3 % of the depth): samples nearer than the object by more are in front
    extent_percentiles: tuple[float, float] = (5.0, 95.0)
    thickness_share: float = 0.5  # the centre lies this share of the object's smaller visible size behind its front
    max_push: float = 0.3  # ... but at most this far (m): shelves and wardrobes are shallow
    support_reach: float = 0.05  # metres: a support layer reaches at least this much farther back than the object
    min_model_points: int = 3  # lift_points: a part with fewer model points is not an object
    points_slope: float = 2.0  # lift_points: depth change per unit of lateral distance between linked neighbours

    def in_units(self, unit: float) -> "LiftParams":
        """These parameters for a world of ``unit`` model units per metre (1: metric)."""
        import dataclasses

        return dataclasses.replace(self, floor_tolerance=self.floor_tolerance * unit, jump_abs=self.jump_abs * unit,
                                   support_tolerance=self.support_tolerance * unit,
                                   front_margin=self.front_margin * unit, max_push=self.max_push * unit,
                                   support_reach=self.support_reach * unit)


@dataclass
class Lifted:
    """A box lifted into the world, or why it could not be (``reason``; the other fields are then None)."""

    point: Optional[np.ndarray] = None  # (3,) world
    lo: Optional[np.ndarray] = None  # (3,) robust extent of its points
    hi: Optional[np.ndarray] = None
    size: Optional[float] = None  # metres: larger of the box's metric width and height
    depth: Optional[float] = None  # median depth of its points (m)
    visible_fraction: Optional[float] = None  # its samples / (its samples + samples in front of it)
    samples: int = 0
    area_px: Optional[float] = None  # pixels of the box showing the object (its samples times the stride squared)
    point_ids: Optional[np.ndarray] = None  # lift_points: the model's 3D point ids of its part
    reason: Optional[str] = None

    @property
    def ok(self) -> bool:
        return self.reason is None


def _grid(bbox, width: int, height: int, max_samples: int, p: "LiftParams"):
    """Sample rows and cols over the box and a ring around it (clipped to the image), the stride, the index ranges
    of the box's own samples, and the mask of the ring samples (at least ``ring_gap`` outside the box)."""
    x0, y0, x1, y1 = (float(v) for v in bbox)
    c0, r0 = max(0, int(math.floor(x0))), max(0, int(math.floor(y0)))
    c1, r1 = min(width, int(math.ceil(x1))), min(height, int(math.ceil(y1)))
    if c1 <= c0 or r1 <= r0:
        return None
    stride = max(1, int(math.ceil(math.sqrt((c1 - c0) * (r1 - r0) / max(1, max_samples)))))
    gap = int(math.ceil(max(p.ring_gap_px, p.ring_gap * max(c1 - c0, r1 - r0))))
    far = gap + int(math.ceil(max(p.ring_width_px, p.ring_width * max(c1 - c0, r1 - r0))))
    start_c = c0 + (stride - 1) // 2
    start_r = r0 + (stride - 1) // 2
    n_before_c, n_before_r = int(min(far, start_c) // stride), int(min(far, start_r) // stride)
    cols = np.arange(start_c - n_before_c * stride, min(width, c1 + far), stride)
    rows = np.arange(start_r - n_before_r * stride, min(height, r1 + far), stride)
    inc = (cols >= c0) & (cols < c1)
    inr = (rows >= r0) & (rows < r1)
    if not inc.any() or not inr.any():
        return None
    box = (int(np.argmax(inr)), int(len(inr) - np.argmax(inr[::-1])), int(np.argmax(inc)),
           int(len(inc) - np.argmax(inc[::-1])))
    out_c = (cols < c0 - gap) | (cols >= c1 + gap)
    out_r = (rows < r0 - gap) | (rows >= r1 + gap)
    ring = out_r[:, None] | out_c[None, :]
    return rows, cols, stride, box, ring


def _parts(d: np.ndarray, keep: np.ndarray, stride: int, p: LiftParams) -> tuple[np.ndarray, int]:
    """Labels (-1 = none) of the depth-continuous parts of the sample grid ``d`` (rows x cols) where ``keep``.

    Samples sit at the even cells of a (2R-1, 2C-1) image, the links between grid neighbours at the odd cells
    between them, so one 4-connected ``ndimage.label`` pass finds the parts."""
    from scipy import ndimage

    R, C = d.shape
    img = np.zeros((2 * R - 1, 2 * C - 1), bool)
    img[::2, ::2] = keep
    lim_h = p.jump_abs + p.jump_rel * np.maximum(d[:, :-1], d[:, 1:]) * stride
    img[::2, 1::2] = keep[:, :-1] & keep[:, 1:] & (np.abs(d[:, :-1] - d[:, 1:]) <= lim_h)
    lim_v = p.jump_abs + p.jump_rel * np.maximum(d[:-1], d[1:]) * stride
    img[1::2, ::2] = keep[:-1] & keep[1:] & (np.abs(d[:-1] - d[1:]) <= lim_v)
    labels, count = ndimage.label(img)
    return labels[::2, ::2].astype(np.int64) - 1, count


def _pick(labels: np.ndarray, count: int, d: np.ndarray, p: LiftParams) -> int:
    """The object's part: the nearest part spanning the box, else the one with the most central samples; -1: none."""
    if count == 0:
        return -1
    R, C = labels.shape
    flat = labels.ravel()
    ok = flat >= 0
    return _pick_cells(flat[ok], np.repeat(np.arange(R), C)[ok], np.tile(np.arange(C), R)[ok], R, C,
                       d.ravel()[ok], count, p)


def _pick_cells(lab: np.ndarray, rows: np.ndarray, cols: np.ndarray, R: int, C: int, dv: np.ndarray, count: int,
                p: LiftParams) -> int:
    """:func:`_pick` on the labelled samples of the box (``lab`` >= 0), each in its cell (``rows``, ``cols``) of an
    R x C grid over the box, at depth ``dv``."""
    sizes = np.bincount(lab, minlength=count)
    big = sizes >= p.min_points
    if not big.any():
        return -1
    rmin = np.full(count, R)
    rmax = np.full(count, -1)
    cmin = np.full(count, C)
    cmax = np.full(count, -1)
    np.minimum.at(rmin, lab, rows)
    np.maximum.at(rmax, lab, rows)
    np.minimum.at(cmin, lab, cols)
    np.maximum.at(cmax, lab, cols)
    span = np.minimum((rmax - rmin + 1) / R, (cmax - cmin + 1) / C)
    depth = np.full(count, np.inf)
    for k in np.nonzero(big)[0]:
        depth[k] = np.median(dv[lab == k])
    spanning = big & (span >= max(p.min_span, float(span[big].max()) - p.span_slack))
    if spanning.any():
        cand = np.nonzero(spanning)[0]
        return int(cand[np.lexsort((cand, depth[cand]))[0]])
    wr = 1.0 - np.abs((rows + 0.5) / R * 2.0 - 1.0)
    wc = 1.0 - np.abs((cols + 0.5) / C * 2.0 - 1.0)
    central = np.bincount(lab, weights=wr * wc, minlength=count)
    central[~big] = -1.0
    return int(np.argmax(central))


def _behind(labels: np.ndarray, count: int, d: np.ndarray, leak: np.ndarray, k: int, p: LiftParams,
            default: int) -> int:
    """The nearest part farther than part ``k`` that stays inside the box (leak below max_leak) and holds at least
    behind_share of the box's samples: the object, seen past the occluder ``k``; ``default`` when there is none."""
    lab = labels[labels >= 0]
    sizes = np.bincount(lab, minlength=count)
    n = max(1, int((d > 0).sum()))
    dk = float(np.median(d[labels == k]))
    best, best_d = default, np.inf
    for j in np.nonzero((sizes >= max(p.min_points, p.behind_share * n)) & (leak < p.max_leak))[0]:
        dj = float(np.median(d[labels == j]))
        if dk < dj < best_d:
            best, best_d = int(j), dj
    return best


def _support_layer(z: np.ndarray, depth: np.ndarray, p: LiftParams) -> Optional[float]:
    """Height of the support a target stands on, from its part's points (world heights ``z``, depths ``depth``):
    the lowest horizontal layer (+- support_tolerance) in the lower half of their height range holding at least
    support_fraction of them, with at least a fifth of them above it, and reaching farther back than the rest (a
    table top seen past the object; the bottom band of the object's own front face is no deeper than the face).
    None when there is none."""
    if len(z) < 2 * p.min_points:
        return None
    step = p.support_tolerance
    lo = float(z.min())
    bins = np.floor((z - lo) / step).astype(np.int64)
    counts = np.bincount(bins)
    window = counts + np.append(counts[1:], 0)  # two neighbouring bins: a layer +- tolerance
    need = p.support_fraction * len(z)
    for b in range(min(len(window), 1 + int(0.5 * (float(z.max()) - lo) / step))):
        if window[b] >= need:
            h = lo + (b + 2) * step
            layer, above = z <= h, z > h + step
            if above.mean() < 0.2:
                return None
            spread = lambda x: float(np.percentile(x, 90) - np.percentile(x, 10))  # noqa: E731
            return h if spread(depth[layer]) >= max(p.support_reach, 2.0 * spread(depth[above])) else None
    return None


def lift_box(depth: np.ndarray, intrinsics, camera_to_world, bbox: Sequence[float], floor_z: Optional[float] = None,
             target: bool = False, params: Optional[LiftParams] = None) -> Lifted:
    """Lift one box (see the module doc). ``depth``: (H, W) metres along the optical axis, 0 = none; ``intrinsics``:
    an object or dict with fx, fy, cx, cy; ``camera_to_world``: 4x4; ``floor_z``: world height of the floor under
    the camera (None: unknown); ``target``: the box shows a small object (drop its support layer)."""
    p = params or LiftParams()
    get = (lambda k: intrinsics[k]) if isinstance(intrinsics, dict) else (lambda k: getattr(intrinsics, k))
    fx, fy, cx, cy = (float(get(k)) for k in ("fx", "fy", "cx", "cy"))
    H, W = depth.shape[:2]
    g = _grid(bbox, W, H, p.max_samples, p)
    if g is None:
        return Lifted(reason="box outside the image")
    rows, cols, stride, (ra, rb, ca, cb), ring = g
    D = depth[np.ix_(rows, cols)].astype(np.float64)
    d = D[ra:rb, ca:cb]
    valid = d > 0
    if valid.sum() < p.min_points:
        return Lifted(reason="no depth inside the box")
    u = (cols + 0.5)[None, :]
    v = (rows + 0.5)[:, None]
    cam = np.stack([(u - cx) / fx * D, (v - cy) / fy * D, D], axis=-1)
    T = np.asarray(camera_to_world, dtype=np.float64)
    WORLD = cam @ T[:3, :3].T + T[:3, 3]
    world = WORLD[ra:rb, ca:cb]
    KEEP = D > 0
    if floor_z is not None:
        KEEP &= WORLD[..., 2] > floor_z + p.floor_tolerance
    ring_valid = ring & (D > 0)

    def choose(keep_all):
        labels_all, count = _parts(D, keep_all, stride, p)
        labels = labels_all[ra:rb, ca:cb]
        k = _pick(labels, count, d, p)
        if k >= 0 and ring_valid.any():
            leak = np.bincount(labels_all[ring_valid & (labels_all >= 0)], minlength=count) / ring_valid.sum()
            if leak[k] >= p.max_leak:  # it goes on beyond the box: an occluder in front of the object?
                k = _behind(labels, count, d, leak, k, p, k)
        return labels, k

    labels, k = choose(KEEP)
    if k < 0:
        return Lifted(reason="no object-sized part inside the box (all floor or too few samples)")
    part = labels == k
    if target:
        h = _support_layer(world[..., 2][part], d[part], p)
        if h is not None:
            KEEP2 = KEEP.copy()
            KEEP2[ra:rb, ca:cb] &= ~(part & (world[..., 2] <= h))
            labels2, k2 = choose(KEEP2)
            if k2 >= 0:
                part = labels2 == k2
    R, C = d.shape
    rr, cc = np.nonzero(part)
    return _place(world[part], d[part], (rr + 0.5) / R, (cc + 0.5) / C, d[valid & ~part], bbox, fx, fy, T, p,
                  float(part.sum() * stride * stride))


def _place(pts: np.ndarray, dp: np.ndarray, rel_r: np.ndarray, rel_c: np.ndarray, d_rest: np.ndarray, bbox,
           fx: float, fy: float, T: np.ndarray, p: LiftParams, area_px: float) -> Lifted:
    """Step 6 of the module doc: the part's world points ``pts`` at depths ``dp``, at relative positions
    ``rel_r``, ``rel_c`` in the box (0..1), ``d_rest`` the depths of the box's other samples."""
    central = (np.abs(rel_r - 0.5) <= 0.25) & (np.abs(rel_c - 0.5) <= 0.25)
    sel = central if central.sum() >= p.min_points else np.ones(len(rel_r), bool)
    surface = np.median(pts[sel], axis=0)
    dm = float(np.median(dp))
    x0, y0, x1, y1 = (float(b) for b in bbox)
    w_m, h_m = (x1 - x0) * dm / fx, (y1 - y0) * dm / fy
    size = max(w_m, h_m)
    # the visible surface is the front of the object: its centre lies about half its thickness (guessed as its
    # smaller visible dimension) behind the nearest part of it, and never in front of the surface's median
    ds = float(np.median(dp[sel]))
    front = float(np.percentile(dp, 10))
    push = max(0.0, front + min(p.max_push, p.thickness_share * min(w_m, h_m)) - ds)
    ray = surface - T[:3, 3]
    point = surface + ray * (push / max(ds, 1e-6))  # moves the depth by `push` along the ray
    lo, hi = np.percentile(pts, p.extent_percentiles, axis=0)
    lo, hi = np.minimum(lo, point), np.maximum(hi, point)
    n_part, n_front = len(dp), int((d_rest < dm - (p.front_margin + 0.03 * dm)).sum())
    return Lifted(point=point, lo=lo, hi=hi, size=size, depth=dm, visible_fraction=n_part / (n_part + n_front),
                  samples=n_part, area_px=area_px)


def _point_parts(uv: np.ndarray, d: np.ndarray, keep: np.ndarray, f: float, p: LiftParams) -> tuple[np.ndarray, int]:
    """Labels (-1 = none) of the depth-continuous parts of scattered samples (pixels ``uv``, depths ``d``) where
    ``keep``: neighbours of a Delaunay triangulation of their pixels, linked unless a depth edge lies between them."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    labels = np.full(len(d), -1, np.int64)
    idx = np.nonzero(keep)[0]
    if len(idx) == 0:
        return labels, 0
    edges = np.zeros((0, 2), np.int64)
    if len(idx) >= 3:
        from scipy.spatial import Delaunay, QhullError

        try:
            tri = Delaunay(uv[idx]).simplices
            edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1), axis=0)
        except (QhullError, ValueError):  # all on a line: link consecutive ones along it
            order = np.lexsort((uv[idx, 1], uv[idx, 0]))
            edges = np.stack([order[:-1], order[1:]], axis=1)
    elif len(idx) == 2:
        edges = np.array([[0, 1]])
    a, b = idx[edges[:, 0]], idx[edges[:, 1]]
    dmax = np.maximum(d[a], d[b])
    r = np.linalg.norm(uv[a] - uv[b], axis=1)
    # a long edge spans a region without features (no texture, or nothing: open sky); what lies between is not
    # seen, so its slant allowance is that of two neighbours the usual distance apart
    lateral = np.minimum(r, 2.0 * float(np.median(r)) if len(r) else 0.0) * dmax / f
    linked = np.abs(d[a] - d[b]) <= p.jump_abs + p.jump_rel * dmax + p.points_slope * lateral
    n = len(idx)
    graph = coo_matrix((np.ones(int(linked.sum())), (edges[linked, 0], edges[linked, 1])), shape=(n, n))
    count, lab = connected_components(graph, directed=False)
    labels[idx] = lab
    return labels, int(count)


def lift_points(uv: np.ndarray, xyz: np.ndarray, point_ids: np.ndarray, intrinsics, camera_to_world,
                bbox: Sequence[float], floor_z: Optional[float] = None, target: bool = False,
                params: Optional[LiftParams] = None) -> Lifted:
    """Lift one box with the model points its view observes (see the module doc). ``uv``: (N, 2) pixels of the
    view's observations; ``xyz``: (N, 3) their 3D points (world); ``point_ids``: (N,) those points' ids;
    ``params``: in the model's units (:meth:`LiftParams.in_units`)."""
    p = params or LiftParams()
    p_pick = LiftParams(**{**p.__dict__, "min_points": p.min_model_points})
    get = (lambda k: intrinsics[k]) if isinstance(intrinsics, dict) else (lambda k: getattr(intrinsics, k))
    fx, fy = float(get("fx")), float(get("fy"))
    T = np.asarray(camera_to_world, dtype=np.float64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    d_all = (xyz - T[:3, 3]) @ T[:3, 2]  # along the optical axis
    x0, y0, x1, y1 = (float(v) for v in bbox)
    size_px = max(x1 - x0, y1 - y0)
    gap = max(p.ring_gap_px, p.ring_gap * size_px)
    far = gap + max(p.ring_width_px, p.ring_width * size_px)
    u, v = uv[:, 0], uv[:, 1]
    near = (d_all > 0) & (u >= x0 - far) & (u < x1 + far) & (v >= y0 - far) & (v < y1 + far)
    u, v, d, world, ids = u[near], v[near], d_all[near], xyz[near], np.asarray(point_ids)[near]
    inbox = (u >= x0) & (u < x1) & (v >= y0) & (v < y1)
    ring = (u < x0 - gap) | (u >= x1 + gap) | (v < y0 - gap) | (v >= y1 + gap)
    if inbox.sum() < p.min_model_points:
        return Lifted(reason=f"too few model points in the box ({int(inbox.sum())} < {p.min_model_points})")
    keep = np.ones(len(d), bool)
    if floor_z is not None:
        keep &= world[:, 2] > floor_z + p.floor_tolerance
    w, h = max(x1 - x0, 1e-6), max(y1 - y0, 1e-6)
    cell = math.sqrt(w * h / int(inbox.sum()))
    R, C = max(1, math.ceil(h / cell)), max(1, math.ceil(w / cell))
    rel_r, rel_c = (v - y0) / h, (u - x0) / w
    rows = np.clip((rel_r * R).astype(np.int64), 0, R - 1)
    cols = np.clip((rel_c * C).astype(np.int64), 0, C - 1)
    f = math.sqrt(fx * fy)

    def choose(keep_all):
        labels, count = _point_parts(np.stack([u, v], axis=1), d, keep_all, f, p)
        lb = labels[inbox]
        ok = lb >= 0
        k = _pick_cells(lb[ok], rows[inbox][ok], cols[inbox][ok], R, C, d[inbox][ok], count, p_pick) if count else -1
        ring_valid = ring & (labels >= 0)
        if k >= 0 and ring_valid.any():
            leak = np.bincount(labels[ring_valid], minlength=count) / ring.sum()
            if leak[k] >= p.max_leak:
                k = _behind(labels[inbox], count, d[inbox], leak, k, p_pick, k)
        return labels, k

    labels, k = choose(keep)
    if k < 0:
        return Lifted(reason="no object-sized part among the model points in the box (all floor or too few)")
    part = inbox & (labels == k)
    if target:
        hgt = _support_layer(world[part, 2], d[part], p_pick)
        if hgt is not None:
            labels2, k2 = choose(keep & ~(part & (world[:, 2] <= hgt)))
            if k2 >= 0:
                part = inbox & (labels2 == k2)
    out = _place(world[part], d[part], rel_r[part], rel_c[part], d[inbox & ~part], bbox, fx, fy, T, p_pick,
                 float(part.sum()) / int(inbox.sum()) * w * h)
    out.point_ids = ids[part]
    return out


def estimate_floor_z(points_z: np.ndarray, camera_z: float, bin_size: float = 0.02,
                     dense: float = 0.3, below: float = 0.3) -> Optional[float]:
    """World height of the floor from the heights of points seen by cameras at about ``camera_z`` (one view's, or
    an environment's): the lowest layer at least ``below`` (0.3 m) under the camera holding ``dense`` of the densest layer's
    points (a table top seen up close may hold more points than the floor, but it is higher); None when no point is
    that low."""
    z = np.asarray(points_z, dtype=np.float64)
    z = z[np.isfinite(z) & (z < camera_z - below)]
    if len(z) < 10:
        return None
    lo = float(z.min())
    counts = np.bincount(np.floor((z - lo) / bin_size).astype(np.int64))
    b = int(np.argmax(counts >= dense * counts.max()))
    return lo + (b + 0.5) * bin_size


@dataclass
class AssociationParams:
    tau_abs: float = 0.1  # metres
    tau_rel: float = 0.5  # times the larger object size
    min_overlap: float = 0.5  # items that may overlap also join when their extents' footprints overlap this much
    segment_rel: float = 0.5  # the rank of a join between two items of one segment (among the distance ones)
    min_shared_points: int = 2  # items observing this many of the same model points ...
    min_shared_share: float = 0.2  # ... and this share of the smaller one's points show one surface


@dataclass
class Item:
    """One lifted detection as association sees it."""

    view: str
    cls: str
    point: np.ndarray
    size: float
    group: Optional[str] = None  # classes of one group are compatible (None: only the same class)
    lo: Optional[np.ndarray] = None  # extent of its lifted points (for the overlap test)
    hi: Optional[np.ndarray] = None
    overlap: bool = False  # may join by footprint overlap (furniture: large, seen from different sides)
    segment: Optional[str] = None  # the standing thing (geometric segment) it lies in: items of one segment join
    points: Optional[frozenset] = None  # ids of the model's 3D points it observes (lift_points)


@dataclass
class _Cluster:
    members: list = field(default_factory=list)
    views: set = field(default_factory=set)
    total: np.ndarray = field(default_factory=lambda: np.zeros(3))
    size: float = 0.0
    lo: Optional[np.ndarray] = None
    hi: Optional[np.ndarray] = None
    segments: set = field(default_factory=set)  # (segment, class) of its members
    points: set = field(default_factory=set)  # model point ids of its members

    @property
    def mean(self) -> np.ndarray:
        return self.total / len(self.members)


def compatible(a: Item, b: Item) -> bool:
    return a.cls == b.cls or (a.group is not None and a.group == b.group)


def footprint_overlap(lo_a, hi_a, lo_b, hi_b) -> np.ndarray:
    """Intersection of the x/y footprints over the smaller footprint (0 where the z ranges do not meet);
    broadcasts over leading axes."""
    inter = np.clip(np.minimum(hi_a[..., :2], hi_b[..., :2]) - np.maximum(lo_a[..., :2], lo_b[..., :2]), 0, None)
    area = lambda lo, hi: np.prod(np.clip(hi[..., :2] - lo[..., :2], 1e-4, None), axis=-1)  # noqa: E731
    zmeet = np.minimum(hi_a[..., 2], hi_b[..., 2]) >= np.maximum(lo_a[..., 2], lo_b[..., 2])
    return np.where(zmeet, np.prod(inter, axis=-1) / np.minimum(area(lo_a, hi_a), area(lo_b, hi_b)), 0.0)


def shared_share(a, b, p: AssociationParams) -> float:
    """The share of the smaller of two sets of model point ids that both hold, 0 below ``min_shared_points``."""
    if not a or not b:
        return 0.0
    n = len(a & b)
    return n / min(len(a), len(b)) if n >= p.min_shared_points else 0.0


def _shared_points(items: Sequence[Item], p: AssociationParams) -> dict:
    """(i, j) -> shared share (:func:`shared_share`, at least ``min_shared_share``) of the items observing the same
    model points, from an index of point id -> items."""
    by_point: dict = {}
    for i, it in enumerate(items):
        for pid in it.points or ():
            by_point.setdefault(pid, []).append(i)
    counts: dict = {}
    for members in by_point.values():
        for a in range(len(members)):
            for b in range(a + 1, len(members)):
                key = (members[a], members[b])
                counts[key] = counts.get(key, 0) + 1
    out = {}
    for (i, j), n in counts.items():
        share = n / min(len(items[i].points), len(items[j].points))
        if n >= p.min_shared_points and share >= p.min_shared_share:
            out[(i, j)] = share
    return out


def associate(items: Sequence[Item], params: Optional[AssociationParams] = None) -> np.ndarray:
    """Instance index (0, 1, ...) of every item (see the module doc); deterministic for the same input order."""
    p = params or AssociationParams()
    n = len(items)
    if n == 0:
        return np.zeros(0, np.int64)
    P = np.array([it.point for it in items], dtype=np.float64)
    S = np.array([it.size for it in items], dtype=np.float64)
    keys: dict = {}
    cls = np.array([keys.setdefault(it.cls, len(keys)) for it in items])
    gkeys: dict = {}
    grp = np.array([-1 - i if it.group is None else gkeys.setdefault(it.group, len(gkeys))
                    for i, it in enumerate(items)])
    vkeys: dict = {}
    view = np.array([vkeys.setdefault(it.view, len(vkeys)) for it in items])
    has_box = np.array([it.lo is not None and it.hi is not None for it in items])
    LO = np.array([it.lo if h else it.point for it, h in zip(items, has_box)], dtype=np.float64)
    HI = np.array([it.hi if h else it.point for it, h in zip(items, has_box)], dtype=np.float64)
    large = has_box & np.array([it.overlap for it in items], bool)
    skeys: dict = {}
    seg = np.array([-1 - i if it.segment is None else skeys.setdefault(it.segment, len(skeys))
                    for i, it in enumerate(items)])
    shared = _shared_points(items, p)
    edges = []
    for i in range(n - 1):  # one row at a time: memory stays O(n)
        j = np.arange(i + 1, n)
        ok = ((cls[j] == cls[i]) | (grp[j] == grp[i])) & (view[j] != view[i])
        j = j[ok]
        if len(j) == 0:
            continue
        dist = np.linalg.norm(P[j] - P[i], axis=1)
        lim = p.tau_abs + p.tau_rel * np.maximum(S[j], S[i])
        rel = dist / lim
        if large[i]:
            both = large[j] & (cls[j] == cls[i])
            ov = np.zeros(len(j))
            ov[both] = footprint_overlap(LO[i], HI[i], LO[j[both]], HI[j[both]])
            rel = np.minimum(rel, np.where(ov >= p.min_overlap, 2.0 * (1.0 - ov), np.inf))
        rel = np.where((seg[j] == seg[i]) & (cls[j] == cls[i]), np.minimum(rel, p.segment_rel), rel)
        if shared:  # one surface seen from both: ranked by how much of it they share
            rel = np.minimum(rel, [p.segment_rel * (1.0 - shared.get((i, int(jj)), -1.0)) for jj in j])
        near = rel <= 1.0
        for jj, r in zip(j[near], rel[near]):
            edges.append((float(r), i, int(jj)))
    edges.sort()
    parent = list(range(n))
    clusters = {i: _Cluster([i], {int(view[i])}, P[i].copy(), float(S[i]), LO[i].copy(), HI[i].copy(),
                            {(int(seg[i]), int(cls[i]))} if seg[i] >= 0 else set(), set(items[i].points or ()))
                for i in range(n)}

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for _, i, j in edges:
        a, b = find(i), find(j)
        if a == b:
            continue
        ca, cb = clusters[a], clusters[b]
        if ca.views & cb.views:
            continue
        lim = p.tau_abs + p.tau_rel * max(ca.size, cb.size)
        if np.linalg.norm(ca.mean - cb.mean) > lim and not (ca.segments & cb.segments) and not (
                large[i] and large[j] and cls[i] == cls[j]
                and footprint_overlap(ca.lo, ca.hi, cb.lo, cb.hi) >= p.min_overlap) and not (
                shared_share(ca.points, cb.points, p) >= p.min_shared_share):
            continue
        if b < a:
            a, b, ca, cb = b, a, cb, ca
        parent[b] = a
        ca.members += cb.members
        ca.views |= cb.views
        ca.total += cb.total
        ca.size = max(ca.size, cb.size)
        ca.lo, ca.hi = np.minimum(ca.lo, cb.lo), np.maximum(ca.hi, cb.hi)
        ca.segments |= cb.segments
        ca.points |= cb.points
        del clusters[b]
    roots = np.array([find(i) for i in range(n)])
    _, first = np.unique(roots, return_index=True)
    order = np.argsort(first)
    number = {int(roots[first[k]]): rank for rank, k in enumerate(order)}
    return np.array([number[int(r)] for r in roots], dtype=np.int64)
