"""Box filters: each drops a detection with a named reason and a detail that says by how much.

In order (the first that fails names the reason):

``score``     score below ``min_score`` (off by default: 0).
``tiny``      narrower, shorter or smaller than the minimums (defaults after MultiRankIt: 20 px, 20 px, 200 px^2 at
              640x480; width scales with the image width, height with the height, area with both), or a smaller
              share of the image than ``min_image_fraction``.
``clipped``   the box reaches within ``margin_px`` of the image border (1 = it holds a border pixel), or the
              instance's projection is cut by the border (``truncated``) when the detector knows it.
``occluded``  visible fraction below the threshold, when the detector measured it (a separate, lower threshold
              for the 3D-box estimate, which underestimates the fraction), or from the depth inside the box for
              boxes-only detectors (:mod:`ltrrie.stages.instances`; a view without depth lists the check in the
              detection's ``not_checked``), and once their boxes are associated into instances, from the
              projection of the instance's 3D box (what the depth inside one box cannot see: a chair mostly
              behind a table shows only its back in its box; ``instances.min_instance_fraction``).
``artifact``  the box and a margin around it (``context`` of its size) hold too many pixels with no depth (no hit:
              a hole in the scan or open sky), or too many "pits": pixels farther than ``(1 + jump_ratio)`` times
              both neighbours ``jump_px`` away on one axis, which is what a hole in a reconstructed surface looks like
              (an object's silhouette edge has a near neighbour on one side only). Views without depth skip it.

``ltrrie filter BUILD`` writes ``scenes/<env>/candidates.jsonl`` (kept) and ``dropped.jsonl`` (with reasons). Kept
detections without an instance id get one by 3D association across views (``filter.instances``,
:mod:`ltrrie.stages.instances`), listed in ``instances.jsonl``.
"""
from __future__ import annotations

import collections
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import read_jsonl, write_jsonl
from ltrrie.core.records import Detection, DroppedDetection, View
from ltrrie.core.frames import DEPTH_SCALE_MM
from ltrrie.core.views import ViewData, read_depth_mm
from ltrrie.stages.instances import InstanceOptions

REASONS = ("score", "tiny", "clipped", "occluded", "artifact")


class _Opts(BaseModel):
    model_config = ConfigDict(extra="forbid")
    enabled: bool = True


class ScoreFilter(_Opts):
    min_score: float = Field(0.0, ge=0, le=1)


class TinyFilter(_Opts):
    min_width: float = Field(20, ge=0, description="pixels at the reference size")
    min_height: float = Field(20, ge=0, description="pixels at the reference size")
    min_area: float = Field(200, ge=0, description="square pixels at the reference size")
    reference_size: tuple[int, int] = Field((640, 480), description="width, height the minimums are given for")
    scale_with_resolution: bool = True
    min_image_fraction: float = Field(0.0005, ge=0, le=1, description="box area / image area at least")


class ClippedFilter(_Opts):
    margin_px: float = Field(1.0, ge=0, description="drop boxes reaching within this many pixels of the border")
    use_truncated: bool = Field(True, description="also drop when the detector says the projection is cut")


class OccludedFilter(_Opts):
    min_visible_fraction: float = Field(0.5, ge=0, le=1)
    min_visible_fraction_aabb: float = Field(0.35, ge=0, le=1, description="threshold for visible_method=aabb")
    min_visible_fraction_depth: float = Field(0.5, ge=0, le=1, description="threshold for visible_method=depth "
                                              "(boxes-only detectors: the object's depth samples in the box against "
                                              "those in front of it; and for visible_method=points, the "
                                              "model points of a photo)")


class ArtifactFilter(_Opts):
    context: float = Field(0.15, ge=0, description="margin around the box, as a fraction of its width/height")
    max_no_hit_fraction: float = Field(0.05, ge=0, le=1)
    jump_ratio: float = Field(0.5, gt=0, description="a pit is farther than (1 + ratio) x both neighbours")
    jump_px: int = Field(3, ge=1, description="distance of the neighbours compared")
    max_jump_fraction: float = Field(0.05, ge=0, le=1)


class FilterOptions(BaseModel):
    """The ``filter`` section of a build config."""

    model_config = ConfigDict(extra="forbid")
    score: ScoreFilter = Field(default_factory=ScoreFilter)
    tiny: TinyFilter = Field(default_factory=TinyFilter)
    clipped: ClippedFilter = Field(default_factory=ClippedFilter)
    occluded: OccludedFilter = Field(default_factory=OccludedFilter)
    artifact: ArtifactFilter = Field(default_factory=ArtifactFilter)
    instances: InstanceOptions = Field(default_factory=InstanceOptions)


def check_score(d: Detection, o: ScoreFilter, view: ViewData) -> Optional[str]:
    if d.score < o.min_score:
        return f"score {d.score:.3f} < {o.min_score}"
    return None


def check_tiny(d: Detection, o: TinyFilter, view: ViewData) -> Optional[str]:
    W, H = view.size
    sx, sy = (W / o.reference_size[0], H / o.reference_size[1]) if o.scale_with_resolution else (1.0, 1.0)
    x0, y0, x1, y1 = d.bbox
    w, h = x1 - x0, y1 - y0
    if w < o.min_width * sx:
        return f"width {w:g} < {o.min_width * sx:g} px"
    if h < o.min_height * sy:
        return f"height {h:g} < {o.min_height * sy:g} px"
    if w * h < o.min_area * sx * sy:
        return f"area {w * h:g} < {o.min_area * sx * sy:g} px^2"
    if w * h < o.min_image_fraction * W * H:
        return f"area {w * h / (W * H):.5f} of the image < {o.min_image_fraction}"
    return None


def check_clipped(d: Detection, o: ClippedFilter, view: ViewData) -> Optional[str]:
    W, H = view.size
    x0, y0, x1, y1 = d.bbox
    m = o.margin_px
    sides = [name for name, bad in (("left", x0 < m), ("top", y0 < m), ("right", x1 > W - m), ("bottom", y1 > H - m))
             if bad]
    if sides:
        return f"box within {m:g} px of the {'/'.join(sides)} border"
    if o.use_truncated and d.truncated:
        return "projection cut by the image border (truncated)"
    return None


def check_occluded(d: Detection, o: OccludedFilter, view: ViewData) -> Optional[str]:
    if d.visible_fraction is None:
        return None
    limit = {"aabb": o.min_visible_fraction_aabb, "depth": o.min_visible_fraction_depth,
             "points": o.min_visible_fraction_depth}.get(
        d.visible_method, o.min_visible_fraction)
    if d.visible_fraction < limit:
        return f"visible fraction {d.visible_fraction:.3f} < {limit} ({d.visible_method or 'detector'})"
    return None


class DepthWindows:
    """A view's depth, read once; each box counts its no-hit pixels and pits in its own window (the boxes that
    reach this check cover a small part of the image: a whole-frame pit image and integral images cost more)."""

    def __init__(self, depth: np.ndarray, o: ArtifactFilter, millimetres: bool = False):
        self.depth = depth  # (H, W): uint16 millimetres as stored when ``millimetres``, else metres
        self.mm = millimetres
        self.k = o.jump_px
        self.far = 1.0 + o.jump_ratio

    def _metres(self, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        a = self.depth[y0:y1, x0:x1]
        # what read_depth makes of the same pixels (elementwise, so a window of it is the window of the frame's)
        return a.astype(np.float32) / DEPTH_SCALE_MM if self.mm else a

    def _pits(self, a: np.ndarray, axis: int) -> np.ndarray:
        """Pits along ``axis`` of the middle of ``a`` (``a`` less ``k`` on each side of that axis)."""
        k, n = self.k, a.shape[axis]
        sl = (lambda i, j: (slice(i, j), slice(None))) if axis == 0 else (lambda i, j: (slice(None), slice(i, j)))
        mid, lo, hi = a[sl(k, n - k)], a[sl(0, n - 2 * k)], a[sl(2 * k, n)]
        return (lo > 0) & (hi > 0) & (mid > self.far * np.maximum(lo, hi))

    def no_hit(self, x0: int, y0: int, x1: int, y1: int) -> int:
        """Pixels without depth in the region (as the sum of an integral image: negative for an inverted one)."""
        sign, (x0, y0, x1, y1) = _signed(x0, y0, x1, y1)
        a = self.depth[y0:y1, x0:x1]
        return sign * (a.size - int(np.count_nonzero(a if self.mm else a > 0)))

    def pits(self, x0: int, y0: int, x1: int, y1: int) -> int:
        """Pits in the region, each as in the whole frame (its neighbours may lie outside the region)."""
        sign, (x0, y0, x1, y1) = _signed(x0, y0, x1, y1)
        if x1 == x0 or y1 == y0:
            return 0
        H, W = self.depth.shape
        if 0 <= x0 and 0 <= y0 and x1 <= W and y1 <= H and self.depth.dtype == (np.uint16 if self.mm else np.float32):
            from ltrrie.stages.detect.kernels import region_pits

            # one compiled pass with numpy's float32 arithmetic (millimetres through their float32 metres)
            n = region_pits(self.depth, _MM_METRES if self.mm else None, x0, y0, x1, y1, self.k,
                            np.float32(self.far))
            return sign * int(n)
        k = self.k
        pits = np.zeros((y1 - y0, x1 - x0), dtype=bool)
        if H > 2 * k:  # along the columns: rows y with k <= y < H - k can be pits
            r0, r1 = max(k, y0), min(H - k, y1)
            if r1 > r0:
                pits[r0 - y0:r1 - y0] = self._pits(self._metres(r0 - k, r1 + k, x0, x1), 0)
        if W > 2 * k:  # along the rows
            c0, c1 = max(k, x0), min(W - k, x1)
            if c1 > c0:
                pits[:, c0 - x0:c1 - x0] |= self._pits(self._metres(y0, y1, c0 - k, c1 + k), 1)
        return sign * int(np.count_nonzero(pits))


# every uint16 millimetre's float32 metres, converted as _metres converts a window (so the same values)
_MM_METRES = np.arange(65536, dtype=np.uint32).astype(np.uint16).astype(np.float32) / DEPTH_SCALE_MM


def _signed(x0: int, y0: int, x1: int, y1: int) -> tuple[int, tuple[int, int, int, int]]:
    """An inverted region (x1 < x0 or y1 < y0, as a box off the image gives when its filters are off) counts as the
    integral images this replaces summed it: the sign of the area, over the region with its corners sorted."""
    sign = (-1 if x1 < x0 else 1) * (-1 if y1 < y0 else 1)
    return sign, (min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1))


def _region(d: Detection, o: ArtifactFilter, W: int, H: int) -> tuple[int, int, int, int]:
    """The box and its ``context`` margin (at least 2 px), in whole pixels, clamped to the image."""
    x0, y0, x1, y1 = d.bbox
    mx, my = max(2.0, o.context * (x1 - x0)), max(2.0, o.context * (y1 - y0))
    rx0, ry0 = max(0, int(np.floor(x0 - mx))), max(0, int(np.floor(y0 - my)))
    rx1, ry1 = min(W, int(np.ceil(x1 + mx))), min(H, int(np.ceil(y1 + my)))
    return rx0, ry0, rx1, ry1


def _view_depth(view: ViewData, o: ArtifactFilter) -> Optional[DepthWindows]:
    """The view's depth for :class:`DepthWindows`: the stored millimetres (no frame-sized conversion to metres, and
    the view keeps no copy) unless the view already holds its metres or is no :class:`ViewData`."""
    if isinstance(view, ViewData) and not view.holds("depth"):
        if view.record.depth is None:
            return None
        return DepthWindows(read_depth_mm(view.path(view.record.depth)), o, millimetres=True)
    depth = view.depth_m()
    return None if depth is None else DepthWindows(depth, o)


def artifact_detail(d: Detection, o: ArtifactFilter, view: ViewData, depth: Optional[DepthWindows]
                    ) -> Optional[str]:
    """Why ``d`` is an artifact (the module doc), or None; ``depth``: the view's (None: no depth, not checked)."""
    if depth is None:
        return None
    W, H = view.size
    rx0, ry0, rx1, ry1 = _region(d, o, W, H)
    n = max(1, (rx1 - rx0) * (ry1 - ry0))
    no_hit = depth.no_hit(rx0, ry0, rx1, ry1) / n
    if no_hit > o.max_no_hit_fraction:
        return f"no-hit pixels {no_hit:.3f} of the region > {o.max_no_hit_fraction}"
    pits = depth.pits(rx0, ry0, rx1, ry1) / n  # only when the no-hit pixels pass
    if pits > o.max_jump_fraction:
        return f"depth-jump pixels {pits:.3f} of the region > {o.max_jump_fraction}"
    return None


FIRST_CHECKS = (("score", check_score), ("tiny", check_tiny), ("clipped", check_clipped))


def first_checks(d: Detection, view: ViewData, opts: FilterOptions) -> Optional[tuple[str, str]]:
    """The first of the score, tiny and clipped checks that drops ``d``, as (reason, detail); None when they keep
    it."""
    for name, fn in FIRST_CHECKS:
        o = getattr(opts, name)
        if o.enabled and (detail := fn(d, o, view)) is not None:
            return name, detail
    return None


def passes_before_occluded(d: Detection, view: ViewData, opts: FilterOptions) -> bool:
    """Whether the score, tiny and clipped checks keep ``d`` (the boxes worth lifting into 3D)."""
    return first_checks(d, view, opts) is None


def apply_filters(detections: list[Detection], views: dict[str, ViewData], opts: FilterOptions
                  ) -> tuple[list[Detection], list[DroppedDetection]]:
    """Split detections into kept and dropped (each dropped one with its reason and detail), in input order."""
    verdicts: list[Optional[tuple[str, str]]] = [None] * len(detections)  # (reason, detail) of the dropped
    artifact: dict[str, list[int]] = {}  # view id -> the detections left for the artifact check
    for i, d in enumerate(detections):
        view = views.get(d.view_id)
        if view is None:
            verdicts[i] = ("unknown-view", f"view {d.view_id} is not in views.jsonl")
            continue
        verdict = first_checks(d, view, opts)
        if verdict is None and opts.occluded.enabled:
            detail = check_occluded(d, opts.occluded, view)
            verdict = None if detail is None else ("occluded", detail)
        if verdict is not None:
            verdicts[i] = verdict
        elif opts.artifact.enabled:
            artifact.setdefault(d.view_id, []).append(i)
    for vid, todo in artifact.items():  # a view's depth read once, for all its boxes, and let go
        view = views[vid]
        depth = _view_depth(view, opts.artifact)
        for i in todo:
            if detail := artifact_detail(detections[i], opts.artifact, view, depth):
                verdicts[i] = ("artifact", detail)
    kept: list[Detection] = []
    dropped: list[DroppedDetection] = []
    for d, verdict in zip(detections, verdicts):
        if verdict is None:
            kept.append(d)
        else:
            dropped.append(DroppedDetection(**d.model_dump(by_alias=True), reason=verdict[0], detail=verdict[1]))
    return kept, dropped


def filter_env(build, env_id: str, opts: Optional[FilterOptions] = None, seed: int = 0) -> dict:
    """Filter ``detections.jsonl`` of one environment into ``candidates.jsonl`` and ``dropped.jsonl``."""
    opts = opts or FilterOptions()
    env = layout.env_dir(build, env_id)
    if not (env / layout.DETECTIONS).exists():
        raise InputError(env / layout.DETECTIONS, "no detections: run `ltrrie detect` first")
    detections = read_jsonl(env / layout.DETECTIONS, Detection)
    views = {v.view_id: ViewData(v, env) for v in read_jsonl(env / layout.VIEWS, View)}
    from ltrrie.core.io import read_json
    from ltrrie.core.records import Scene
    from ltrrie.stages import instances

    scene = read_json(env / layout.SCENE_JSON, Scene)
    summary, lifted = instances.prepare(detections, views, scene, opts.instances,
                                        lambda d, v: passes_before_occluded(d, v, opts))
    kept, dropped = apply_filters(detections, views, opts)
    found, assigned = instances.assign(kept, scene, opts.instances, lifted, instances.read_segments(env))
    if opts.occluded.enabled and opts.instances.min_instance_fraction > 0 and found:
        kept, hidden, found = instances.occluded_by_instance(kept, found, views, lifted,
                                                             opts.instances.min_instance_fraction, assigned)
        dropped += [DroppedDetection(**d.model_dump(by_alias=True), reason="occluded", detail=why)
                    for d, why in hidden]
    write_jsonl(env / layout.CANDIDATES, kept)
    write_jsonl(env / layout.DROPPED, dropped)
    if found:
        write_jsonl(env / layout.INSTANCES, found)
    elif (env / layout.INSTANCES).exists():
        (env / layout.INSTANCES).unlink()
    reasons = collections.Counter(d.reason for d in dropped)
    return {"env_id": env_id, "detections": len(detections), "kept": len(kept), "dropped": len(dropped),
            "reasons": {r: reasons[r] for r in sorted(reasons)}, "instances": {**summary, **assigned}}


def summary_lines(results: list[dict]) -> list[str]:
    total = collections.Counter()
    kept = dets = 0
    for r in results:
        total.update(r["reasons"])
        kept += r["kept"]
        dets += r["detections"]
    lines = [f"detections: {dets}  kept: {kept}  dropped: {dets - kept}"]
    for reason in list(REASONS) + sorted(set(total) - set(REASONS)):
        if total.get(reason):
            lines.append(f"  {reason:<10} {total[reason]:>7}  ({100.0 * total[reason] / max(1, dets):.1f}%)")
    return lines
