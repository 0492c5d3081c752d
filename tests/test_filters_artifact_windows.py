"""The artifact check's per-box windows count what whole-frame integral images of no-hit pixels and pits count."""
import numpy as np
import pytest

from ltrrie.core.frames import DEPTH_SCALE_MM
from ltrrie.core.records import Detection, View
from ltrrie.core.views import ViewData, write_view_files
from ltrrie.stages.filters import ArtifactFilter, DepthWindows, FilterOptions, apply_filters


def whole_frame(depth_m, o):
    """The former whole-frame computation: integral images of no-hit pixels and pits."""
    k, far = o.jump_px, 1.0 + o.jump_ratio
    pits = np.zeros(depth_m.shape, dtype=bool)
    for axis in (0, 1):
        a, p = np.moveaxis(depth_m, axis, 0), np.moveaxis(pits, axis, 0)
        if a.shape[0] > 2 * k:
            mid, lo, hi = a[k:-k], a[:-2 * k], a[2 * k:]
            p[k:-k] |= (lo > 0) & (hi > 0) & (mid > far * np.maximum(lo, hi))

    def integral(m):
        ii = np.zeros((m.shape[0] + 1, m.shape[1] + 1), dtype=np.int64)
        ii[1:, 1:] = m.astype(np.int64).cumsum(0).cumsum(1)
        return lambda x0, y0, x1, y1: int(ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0])

    return integral(~(depth_m > 0)), integral(pits)


def random_mm(rng, h, w):
    """Smooth depth with holes, single-pixel and small pits, and exact ratio ties (1.5 x a neighbour)."""
    mm = (1500 + 400 * np.sin(np.arange(w) / 9.0)[None, :] + 3 * np.arange(h)[:, None]).astype(np.uint16)
    mm[rng.random((h, w)) < 0.03] = 0
    pit = rng.random((h, w)) < 0.02
    mm[pit] = np.minimum(65535, mm[pit].astype(np.int64) * rng.choice([2, 3], pit.sum())).astype(np.uint16)
    ys, xs = rng.integers(3, h - 3, 40), rng.integers(3, w - 3, 40)
    mm[ys, xs - 3] = mm[ys, xs + 3] = 1000
    mm[ys, xs] = rng.choice([1499, 1500, 1501], 40)
    return mm


@pytest.mark.parametrize("k, ratio, h, w", [(3, 0.5, 48, 64), (1, 0.3, 40, 50), (5, 0.7, 9, 30), (3, 0.5, 6, 7),
                                            (4, 0.5, 7, 8)])  # the last two: one axis, then no axis, has pits
def test_windows_match_whole_frame(k, ratio, h, w):
    rng = np.random.default_rng(k)
    o = ArtifactFilter(jump_px=k, jump_ratio=ratio)
    mm = random_mm(rng, h, w) if min(h, w) > 6 else rng.integers(0, 3000, (h, w)).astype(np.uint16)
    mm[rng.random((h, w)) < 0.1] = 0
    metres = mm.astype(np.float32) / DEPTH_SCALE_MM
    no_hit, pits = whole_frame(metres, o)
    boxes = [(0, 0, w, h), (0, 0, 1, 1), (w - 1, h - 1, w, h), (3, 2, 3, h), (5, 4, 2, 1), (w - 2, 1, 1, h - 1)]
    boxes += [tuple(int(v) for v in (rng.integers(0, w + 1), rng.integers(0, h + 1), rng.integers(0, w + 1),
                                     rng.integers(0, h + 1))) for _ in range(150)]
    assert no_hit(0, 0, w, h) > 0 and (pits(0, 0, w, h) > 0 or max(h, w) <= 2 * k)  # the data has both
    for win in (DepthWindows(mm, o, millimetres=True), DepthWindows(metres, o)):
        for b in boxes:
            assert (win.no_hit(*b), win.pits(*b)) == (no_hit(*b), pits(*b)), b


def test_apply_filters_same_from_millimetres_and_metres(tmp_path):
    """A view read for the check (millimetres) and one holding its metres already drop the same boxes, in order."""
    rng = np.random.default_rng(7)
    h, w = 120, 160
    mm = random_mm(rng, h, w)
    mm[40:70, 20:60] = 0  # a hole: no-hit
    mm[80:110:2, 100:140:2] = 5000  # a grid of pits
    rec = write_view_files(tmp_path, "v", rgb=np.zeros((h, w, 3), np.uint8), depth=mm / DEPTH_SCALE_MM)
    v = View(view_id="v", env_id="e", viewpoint_id="p", yaw_offset_deg=0, width=w, height=h, image=rec["image"],
             depth=rec["depth"], intrinsics=dict(width=w, height=h, fx=w / 2, fy=w / 2, cx=w / 2, cy=h / 2),
             camera_to_world=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    dets = [Detection(view_id="v", class_="cup", role="target", bbox=[x, y, x + 30, y + 25], score=1.0)
            for x in range(5, 125, 20) for y in range(5, 90, 20)]
    out = []
    for preload in (False, True):
        view = ViewData(v, tmp_path)
        if preload:
            view.depth_m()
        kept, dropped = apply_filters(dets, {"v": view}, FilterOptions())
        out.append(([id(d) for d in kept], [(d.bbox, d.reason, d.detail) for d in dropped]))
        assert preload or "depth" not in view._cache  # the millimetres are not kept on the view
    assert out[0] == out[1]
    reasons = {r for _, r, _ in out[0][1]}
    assert reasons == {"artifact"} and {d.split()[0] for _, _, d in out[0][1]} == {"no-hit", "depth-jump"}
    assert out[0][0]
