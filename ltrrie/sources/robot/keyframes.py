"""Keyframe selection for image streams: drop blurred frames, frames too close in pose to the last kept one, or keep
only the frames at given stop points. Pure functions over per-frame metadata, so they are cheap to test."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np

from ltrrie.core.errors import InputError
from ltrrie.core.io import json_error
from ltrrie.sources.robot.options import McapIngestOptions


def sharpness(image: np.ndarray, max_side: int = 640) -> float:
    """Variance of the Laplacian of the grey image (higher is sharper), on a copy at most ``max_side`` wide so
    that the threshold means the same for any image size."""
    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if g.dtype != np.uint8:
        g = cv2.normalize(g.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    h, w = g.shape[:2]
    s = max(h, w)
    if s > max_side:
        f = max_side / s
        g = cv2.resize(g, (max(1, round(w * f)), max(1, round(h * f))), interpolation=cv2.INTER_AREA)
    return float(cv2.Laplacian(g, cv2.CV_64F).var())


def heading_deg(camera_to_world) -> float:
    """World heading of the optical axis (from +X towards +Y), degrees."""
    z = np.asarray(camera_to_world, dtype=float)[:3, 2]
    return math.degrees(math.atan2(z[1], z[0]))


def rotation_angle_deg(T_a, T_b) -> float:
    Ra = np.asarray(T_a, dtype=float)[:3, :3]
    Rb = np.asarray(T_b, dtype=float)[:3, :3]
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class FrameInfo:
    """What keyframe selection knows about one frame."""

    index: int
    t_ns: int
    camera_to_world: Optional[np.ndarray]  # None: the frame has no pose (then ``dropped`` says why)
    sharpness: Optional[float] = float("inf")  # None: not measured yet (measured when it matters)
    dropped: Optional[str] = None


@dataclass
class Stop:
    stop_id: str
    x: float
    y: float
    yaws_deg: list = field(default_factory=list)  # headings to keep at this stop (first one = yaw offset 0)
    t_start_s: Optional[float] = None
    t_end_s: Optional[float] = None


@dataclass
class Keyframe:
    index: int
    viewpoint: Optional[str] = None  # the stop id when stops are used
    yaw_offset_deg: float = 0.0


def select(frames: list[FrameInfo], opt: Optional[McapIngestOptions] = None,
           stops: Optional[list[Stop]] = None) -> tuple[list[Keyframe], dict[int, str]]:
    """Returns the kept frames (in time order) and a reason for every other frame (index -> reason). ``opt``: the
    thresholds (``blur_threshold``, ``min_translation``, ``min_rotation``, ``stop_radius``, ``stop_yaw_tolerance``
    of the ingester's options); ``stops``: keep only the frames at these stop points (``read_stops(opt.stops)``).
    The same decisions as a :class:`Selector` fed the frames in time order."""
    sel = Selector(opt, stops)
    kept: list[Keyframe] = []
    for f in sorted(frames, key=lambda f: (f.t_ns, f.index)):
        kept += sel.offer(f)
    kept += sel.finish()
    kept.sort(key=lambda k: k.index)
    return kept, sel.reasons


class Selector:
    """Keyframe selection one frame at a time, in time order, as a streaming reader sees them.

    :meth:`offer` takes a frame with its pose and returns the frames that are kept for good now; with stops that
    list headings, the sharpest frame per heading is known only at the end (:meth:`finish`), and :attr:`pending` says
    which frames may still be kept (their images must be held until then). A frame's sharpness may be unmeasured
    (``FrameInfo.sharpness`` None): it is measured with ``measure()`` only when the frame would otherwise be kept,
    so the images of frames the motion thresholds or the stops drop are never decoded. The kept frames are the same
    either way: a blurred frame never becomes the last kept one."""

    def __init__(self, opt: Optional[McapIngestOptions] = None, stops: Optional[list[Stop]] = None):
        self.opt = opt or McapIngestOptions()
        self.stops = stops or []
        self.reasons: dict[int, str] = {}
        self.pending: set[int] = set()
        self._last: dict = {}  # None (motion) or stop -> last kept FrameInfo
        self._first_heading: dict = {}  # stop -> heading of its first kept frame
        self._chosen: dict = {}  # (stop index, heading index) -> ((sharpness, -error), FrameInfo)

    def _blurred(self, f: FrameInfo, measure) -> bool:
        if f.sharpness is None:
            f.sharpness = float(measure()) if measure is not None else float("inf")
        thr = self.opt.blur_threshold
        if thr > 0 and f.sharpness < thr:
            self.reasons[f.index] = f"blurred (variance of Laplacian {f.sharpness:.1f} < {thr:g})"
            return True
        return False

    def _too_close(self, last: Optional[FrameInfo], f: FrameInfo) -> bool:
        if last is None or _far_enough(last.camera_to_world, f.camera_to_world, self.opt):
            return False
        d = float(np.linalg.norm(f.camera_to_world[:3, 3] - last.camera_to_world[:3, 3]))
        a = rotation_angle_deg(last.camera_to_world, f.camera_to_world)
        self.reasons[f.index] = (f"too close to the last kept frame ({d:.3f} m < {self.opt.min_translation:g} m and "
                                 f"{a:.1f} deg < {self.opt.min_rotation:g} deg)")
        return True

    def offer(self, f: FrameInfo, measure: Optional[Callable[[], float]] = None) -> list[Keyframe]:
        if f.dropped:
            self.reasons[f.index] = f.dropped
            return []
        if f.sharpness is not None and self._blurred(f, None):  # measured already: blur is the first reason
            return []
        if not self.stops:
            if self._too_close(self._last.get(None), f) or self._blurred(f, measure):
                return []
            self._last[None] = f
            return [Keyframe(f.index)]
        s = self._stop_of(f)
        if s is None:
            self.reasons[f.index] = f"not within {self.opt.stop_radius:g} m of a stop point"
            return []
        if not s.yaws_deg:
            if self._too_close(self._last.get(id(s)), f) or self._blurred(f, measure):
                return []
            self._last[id(s)] = f
            h = heading_deg(f.camera_to_world)
            first = self._first_heading.setdefault(id(s), h)
            return [Keyframe(f.index, viewpoint=s.stop_id, yaw_offset_deg=round(_wrap_deg(h - first), 3))]
        h = heading_deg(f.camera_to_world)
        errs = [abs(_wrap_deg(h - y)) for y in s.yaws_deg]
        k = int(np.argmin(errs))
        if errs[k] > self.opt.stop_yaw_tolerance:
            self.reasons[f.index] = (f"heading not near a stop's yaw (stop {s.stop_id}: {h:.1f} deg, not within "
                                     f"{self.opt.stop_yaw_tolerance:g} deg of {s.yaws_deg})")
            return []
        if self._blurred(f, measure):
            return []
        slot = (self.stops.index(s), k)
        key = (f.sharpness, -errs[k])
        old = self._chosen.get(slot)
        if old is not None and not key > old[0]:
            self.reasons[f.index] = _sharper(s, k)
            return []
        if old is not None:
            self.reasons[old[1].index] = _sharper(s, k)
            self.pending.discard(old[1].index)
        self._chosen[slot] = (key, f)
        self.pending.add(f.index)
        return []

    def _stop_of(self, f: FrameInfo) -> Optional[Stop]:
        p = f.camera_to_world[:3, 3]
        t_s = f.t_ns / 1e9
        best = None
        for s in self.stops:
            if s.t_start_s is not None and t_s < s.t_start_s or s.t_end_s is not None and t_s > s.t_end_s:
                continue
            d = math.hypot(p[0] - s.x, p[1] - s.y)
            if d <= self.opt.stop_radius and (best is None or d < best[0]):
                best = (d, s)
        return None if best is None else best[1]

    def finish(self) -> list[Keyframe]:
        """The sharpest frame per stop heading (the frames still :attr:`pending`), in time order."""
        out = []
        for (si, k), (_, f) in self._chosen.items():
            s = self.stops[si]
            out.append((f, Keyframe(f.index, viewpoint=s.stop_id,
                                    yaw_offset_deg=round(_wrap_deg(s.yaws_deg[k] - s.yaws_deg[0]), 3))))
        self.pending.clear()
        return [k for _, k in sorted(out, key=lambda fk: (fk[0].t_ns, fk[0].index))]


def _far_enough(T_last, T, opt: McapIngestOptions) -> bool:
    d = float(np.linalg.norm(np.asarray(T)[:3, 3] - np.asarray(T_last)[:3, 3]))
    return d >= opt.min_translation or rotation_angle_deg(T_last, T) >= opt.min_rotation


def _sharper(stop: Stop, k: int) -> str:
    return f"a sharper frame was kept (stop {stop.stop_id}, heading {stop.yaws_deg[k]:g} deg)"


def read_stops(path) -> list[Stop]:
    """Stop points from a JSON file (a list, or {"stops": [...]}, of {"id"?, "x", "y", "yaw_deg"?: number or
    list, "t_start"?, "t_end"? (seconds)}) or a text file of lines ``x y [yaw_deg ...]`` (commas allowed,
    ``#`` comments). Coordinates are in the world frame of the ingest (``--frame``)."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "stops file not found")
    text = path.read_text(encoding="utf-8")
    stops: list[Stop] = []
    if text.lstrip().startswith(("[", "{")):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as e:
            raise InputError(path, json_error(e), e.lineno) from None
        items = obj.get("stops") if isinstance(obj, dict) else obj
        if not isinstance(items, list):
            raise InputError(path, 'expected a list of stops or {"stops": [...]}')
        for i, it in enumerate(items):
            if not isinstance(it, dict) or "x" not in it or "y" not in it:
                raise InputError(path, f"stop {i}: expected an object with x and y (metres)")
            yaws = it.get("yaw_deg", it.get("yaws_deg", []))
            yaws = [float(y) for y in (yaws if isinstance(yaws, list) else [yaws])]
            stops.append(Stop(str(it.get("id", f"stop{i:03d}")), float(it["x"]), float(it["y"]), yaws,
                              it.get("t_start"), it.get("t_end")))
    else:
        for lineno, line in enumerate(text.splitlines(), 1):
            line = line.split("#", 1)[0].replace(",", " ").strip()
            if not line:
                continue
            try:
                vals = [float(v) for v in line.split()]
            except ValueError:
                raise InputError(path, "expected numbers: x y [yaw_deg ...]", lineno) from None
            if len(vals) < 2:
                raise InputError(path, "expected at least x and y", lineno)
            stops.append(Stop(f"stop{len(stops):03d}", vals[0], vals[1], vals[2:]))
    if not stops:
        raise InputError(path, "no stop points in the file")
    ids = [s.stop_id for s in stops]
    if len(set(ids)) != len(ids):
        raise InputError(path, f"stop ids repeat: {sorted({i for i in ids if ids.count(i) > 1})}")
    return stops
