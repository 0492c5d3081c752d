"""3D instances of an environment's detections, part of the filter stage (``filter.instances``).

Boxes-only detectors (``owlv2``, ``coco-json``, plug-ins) say nothing about which boxes show the same object. The
filter stage therefore

1. **lifts** every detection that has no ``visible_fraction`` and passes the score, tiny and clipped checks into
   the world with its view's depth and pose (:func:`ltrrie.geometry.lift.lift_box`): ``position`` (world point),
   ``world_box`` (extent of its points) and a depth ``visible_fraction`` (``visible_method: depth``: its samples
   against those in front of it inside the box), which the ``occluded`` filter then checks. A view without depth
   whose environment keeps a structure-from-motion model (``ingest photos``, ``ingest colmap``:
   :mod:`ltrrie.stages.model_points`) is lifted with the model's 3D points it observes instead
   (:func:`ltrrie.geometry.lift.lift_points`, ``visible_method: points``; in model units, scaled to metres by
   ``--scale``; without it the units per metre the tolerances were scaled by are each instance's
   ``units_per_metre`` in ``instances.jsonl``, which the pairing's metric margins are scaled by); the detection
   then also knows which model points it shows, and boxes of different photos showing the same points are strong
   evidence of one object. Without depth and model points the checks that need them are
   listed in ``not_checked`` (never skipped silently);
2. after the filters, gives every kept detection an instance: a detector's own id (the scene's labels) is
   ``instance_source: scene`` (its ``position`` the centre of the scene object's box); the others are **associated**
   across the views of the environment (:func:`ltrrie.geometry.lift.associate`: compatible classes, 3D distance
   within a limit by size, never two boxes of one view in one instance) and numbered after the largest scene id,
   ``instance_source: associated``. A kept detection that could not be lifted keeps ``instance_id: null`` with
   ``instance_note`` saying why. ``instances.jsonl`` lists the associated instances.

Compatible classes: the same class, or (``groups: mpcat40``) classes of one role sharing an mpcat40 category other
than the catch-all ones (objects, misc, furniture, appliances, table): dresser / nightstand / chest of drawers,
chair / armchair, shelf / bookshelf, table / desk / coffee table, ...

The floor under a view is the floor of its ``floor_index`` in scene.json, else (robot logs, photos) the lowest
dense layer of the points of the environment's views at least 0.3 m under the cameras.
"""
from __future__ import annotations

import collections
import functools
import time
from typing import Callable, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core.records import Detection, Instance, Scene
from ltrrie.geometry.lift import (AssociationParams, Item, LiftParams, associate, estimate_floor_z, lift_box,
                                  lift_points)

BROAD_GROUPS = frozenset({"objects", "misc", "furniture", "appliances", "table"})


class InstanceOptions(BaseModel):
    """The ``filter.instances`` section: lifting boxes into 3D and associating them into instances."""

    model_config = ConfigDict(extra="forbid")
    enabled: bool = Field(True, description="lift boxes without instance ids and associate them across views")
    groups: Literal["mpcat40", "class"] = Field(
        "mpcat40", description="compatible classes: mpcat40 = same class or same specific mpcat40 category; class = "
        "the same class only")
    tau_abs: float = Field(0.1, ge=0, description="metres: two detections of an instance are at most tau_abs + "
                           "tau_rel * the larger object size apart")
    tau_rel: float = Field(0.5, ge=0)
    max_samples: int = Field(800, ge=16, description="depth samples per box at most")
    min_span: float = Field(0.5, gt=0, le=1, description="the object's part spans this share of the box at least")
    min_instance_fraction: float = Field(
        0.15, ge=0, le=1, description="drop as occluded a box showing less than this share of its instance's "
        "projected 3D box (0: off; the box of all the instance's views is larger than the object, so this is low)")
    camera_height: float = Field(1.3, gt=0, description="metres: the cameras' height above the floor assumed for a "
                                 "photo model of unknown scale (no --scale), which sets its units per metre for the "
                                 "metric tolerances (a robot's head camera: about 1.0-1.3; a hand-held one: 1.4-1.6)")

    def lift_params(self) -> LiftParams:
        return LiftParams(max_samples=self.max_samples, min_span=self.min_span)

    def association_params(self, unit: float = 1.0) -> AssociationParams:
        """``unit``: the world's units per metre (a photo model of unknown scale)."""
        return AssociationParams(tau_abs=self.tau_abs * unit, tau_rel=self.tau_rel)


@functools.cache
def class_groups() -> dict[str, Optional[str]]:
    """Vocabulary class -> its compatibility group (role:mpcat40), None for the catch-all categories."""
    from ltrrie import vocab

    return {c["name"]: (None if (c["mpcat40"] or "") in BROAD_GROUPS or not c["mpcat40"]
                        else f"{c['role']}:{c['mpcat40']}") for c in vocab.classes()}


def _floor_heights(scene: Scene) -> dict[int, float]:
    return {f.index: float(f.height) for f in scene.floors}


def _point_heights(view, depth: np.ndarray, step: int = 8) -> np.ndarray:
    rec = view.record
    T = np.asarray(rec.camera_to_world, dtype=np.float64)
    intr = rec.intrinsics
    H, W = depth.shape
    rows, cols = np.mgrid[0:H:step, 0:W:step]
    d = depth[rows, cols].astype(np.float64)
    ok = d > 0
    cam = np.stack([(cols[ok] + 0.5 - intr.cx) / intr.fx * d[ok], (rows[ok] + 0.5 - intr.cy) / intr.fy * d[ok], d[ok]],
                   axis=-1)
    return cam @ T[2, :3] + T[2, 3]


def environment_floor(views: dict, sample: int = 40) -> Optional[float]:
    """The floor under a robot's or a camera's views (no floors in scene.json): the lowest dense layer of the points
    of up to ``sample`` views spread over the run, relative to the cameras' median height."""
    with_depth = [v for _, v in sorted(views.items()) if v.record.depth is not None]
    if not with_depth:
        return None
    picked = with_depth[:: max(1, len(with_depth) // sample)][:sample]
    zs, cams = [], []
    for v in picked:
        depth = v.depth_m()
        if depth is None:
            continue
        zs.append(_point_heights(v, depth, 16))
        cams.append(float(np.asarray(v.record.camera_to_world)[2][3]))
        v.drop_pixels()
    return estimate_floor_z(np.concatenate(zs), float(np.median(cams))) if zs else None


def _view_floor(view, floors: dict[int, float], env_floor: Optional[float]) -> Optional[float]:
    rec = view.record
    if rec.floor_index is not None and rec.floor_index in floors:
        return floors[rec.floor_index]
    return env_floor


def prepare(detections: list[Detection], views: dict, scene: Scene, opts: InstanceOptions,
            worth: Callable[[Detection, object], bool]) -> tuple[dict, dict]:
    """Step 1 of the module doc, in place; ``worth(d, view)``: whether the filters before ``occluded`` keep it.
    Returns (timing and counts, ``{"sizes", "areas", "points", "units_per_metre"}``: the lifted objects' sizes, pixel
    areas and model point ids by ``id()`` of the detection, and the world's units per metre where its scale is
    unknown (None: metres), for :func:`assign` and :func:`occluded_by_instance`)."""
    from ltrrie.stages.model_points import read_model_points

    t0 = time.perf_counter()
    sizes: dict[int, float] = {}
    areas: dict[int, float] = {}
    point_ids: dict[int, frozenset] = {}
    floors = _floor_heights(scene)
    env_floor = None if floors else environment_floor(views)
    params = opts.lift_params()
    env_dirs = {v.env_dir for v in views.values() if v.record.depth is None}
    model = read_model_points(next(iter(env_dirs)), {k: v.record for k, v in views.items()}, opts.camera_height) \
        if len(env_dirs) == 1 and opts.enabled else None
    point_params = params.in_units(model.unit) if model is not None else None
    by_view: dict[str, list[Detection]] = collections.defaultdict(list)
    for d in detections:
        if d.view_id in views:
            by_view[d.view_id].append(d)
    lifted = no_depth = by_points = 0
    for vid in sorted(by_view):
        view = views[vid]
        dets = [d for d in by_view[vid] if worth(d, view)]
        obs = model.of_view(vid) if model is not None and view.record.depth is None else None
        if obs is not None:  # a photo: the model's points it observes
            for d in dets:
                r = None
                if d.instance_id is None or d.visible_fraction is None:
                    r = lift_points(*obs, view.record.intrinsics, view.record.camera_to_world, d.bbox,
                                    model.floor_z, target=d.role == "target", params=point_params)
                    if r.ok:
                        lifted += 1
                        by_points += 1
                        _record(d, r, "points", sizes, areas)
                        point_ids[id(d)] = frozenset(int(i) for i in r.point_ids)
                    elif d.instance_id is None:
                        d.instance_note = r.reason
                notes = list(d.not_checked or [])
                if d.visible_fraction is None:
                    notes.append(f"occluded: no visible fraction (the view has no depth, and {r.reason})")
                notes.append("artifact: the view has no depth")
                d.not_checked = notes
            continue
        if view.record.depth is None:
            for d in dets:
                notes = list(d.not_checked or [])
                if d.visible_fraction is None:
                    notes.append("occluded: no visible fraction (the detector measures none and the view has no depth)")
                notes.append("artifact: the view has no depth")
                d.not_checked = notes
                if d.instance_id is None:
                    d.instance_note = "no depth: the box cannot be placed in 3D"
            no_depth += len(dets)
            continue
        todo = [d for d in dets if (opts.enabled and d.instance_id is None) or d.visible_fraction is None]
        if not todo:
            continue
        depth = view.depth_m()
        floor_z = _view_floor(view, floors, env_floor)
        for d in todo:
            r = lift_box(depth, view.record.intrinsics, view.record.camera_to_world, d.bbox, floor_z,
                         target=d.role == "target", params=params)
            if not r.ok:
                if d.instance_id is None:
                    d.instance_note = r.reason
                continue
            lifted += 1
            _record(d, r, "depth", sizes, areas)
        view.drop_pixels()
    summary = {"lifted": lifted, "no_depth": no_depth, "lift_s": round(time.perf_counter() - t0, 4)}
    if model is not None:
        summary["model_points"] = {"points": model.points, "views": len(model.observations), "lifted": by_points,
                                   "units_per_metre": round(model.unit, 4), "units_estimated": model.unit_estimated,
                                   "floor_z": None if model.floor_z is None else round(model.floor_z, 4)}
    unit = model.unit if model is not None and model.unit_estimated else None
    return summary, {"sizes": sizes, "areas": areas, "points": point_ids, "units_per_metre": unit}


def _record(d: Detection, r, method: str, sizes: dict, areas: dict) -> None:
    """A lifted box's point, extent and visible fraction on its detection."""
    d.position = [round(float(v), 4) for v in r.point]
    d.world_box = [[round(float(v), 4) for v in r.lo], [round(float(v), 4) for v in r.hi]]
    if d.visible_fraction is None:
        d.visible_fraction = round(float(r.visible_fraction), 4)
        d.visible_method = method
    sizes[id(d)] = float(r.size)
    areas[id(d)] = float(r.area_px)


def _size(d: Detection, sizes: dict) -> float:
    if id(d) in sizes:
        return sizes[id(d)]
    lo, hi = np.asarray(d.world_box, dtype=float)
    return float(np.max(hi - lo))


def segment_of(point, segments: list, margin: float = 0.05) -> Optional[object]:
    """The segment whose box holds ``point`` (x/y within ``margin``, z up to 0.1 m above its top), the smallest
    when several do; None when none does."""
    p = np.asarray(point, float)
    best = None
    for s in segments:
        lo, hi = np.asarray(s.aabb, float)
        if np.all(p[:2] >= lo[:2] - margin) and np.all(p[:2] <= hi[:2] + margin) and lo[2] - 0.1 <= p[2] <= hi[2] + 0.1:
            if best is None or s.area_m2 < best.area_m2:
                best = s
    return best


def read_segments(env_dir) -> list:
    from ltrrie.core import layout
    from ltrrie.core.io import read_jsonl
    from ltrrie.core.records import Segment

    path = env_dir / layout.SEGMENTS
    return read_jsonl(path, Segment) if path.exists() else []


def assign(kept: list[Detection], scene: Scene, opts: InstanceOptions, lifted: Optional[dict] = None,
           segments: Optional[list] = None) -> tuple[list[Instance], dict]:
    """Step 2 of the module doc, in place on ``kept`` (``lifted``: from :func:`prepare`; ``segments``: the
    environment's geometric segments, where it has them: a receptacle lying in one joins the other receptacles of
    its class in it, and the instance's box takes the segment's); returns the associated instances and a summary."""
    sizes = (lifted or {}).get("sizes", {})
    points = (lifted or {}).get("points", {})
    segments = segments or []
    t0 = time.perf_counter()
    objects = {o.instance_id: o for o in scene.objects}
    base = max([0, *objects, *(d.instance_id for d in kept if d.instance_id is not None)]) + 1
    todo: list[Detection] = []
    for d in kept:
        if d.instance_id is not None:
            d.instance_source = "scene"
            o = objects.get(d.instance_id)
            if o is not None and d.position is None:
                d.position = [round(float(v), 4) for v in 0.5 * (np.asarray(o.aabb[0]) + np.asarray(o.aabb[1]))]
        elif opts.enabled and d.position is not None:
            todo.append(d)
        elif d.instance_note is None:
            d.instance_note = "instances disabled (filter.instances.enabled: false)" if not opts.enabled else \
                "not placed in 3D"
    groups = class_groups() if opts.groups == "mpcat40" else {}
    seg_of = {id(d): (segment_of(d.position, segments) if d.role == "receptacle" else None) for d in todo}
    items = [Item(d.view_id, d.class_, np.asarray(d.position, float), _size(d, sizes), groups.get(d.class_),
                  np.asarray(d.world_box[0], float), np.asarray(d.world_box[1], float), d.role == "receptacle",
                  None if seg_of[id(d)] is None else seg_of[id(d)].segment_id, points.get(id(d))) for d in todo]
    unit = (lifted or {}).get("units_per_metre")
    labels = associate(items, opts.association_params(unit or 1.0))
    members: dict[int, list[Detection]] = collections.defaultdict(list)
    for d, k in zip(todo, labels):
        d.instance_id = base + int(k)
        d.instance_source = "associated"
        d.instance_note = None
        members[d.instance_id].append(d)
    instances = [_instance(iid, ds, scene.env_id, [seg_of[id(d)] for d in ds], unit)
                 for iid, ds in sorted(members.items())]
    source = collections.Counter(d.instance_source or "none" for d in kept)
    return instances, {"associated_instances": len(instances), "instance_source": dict(sorted(source.items())),
                       "associate_s": round(time.perf_counter() - t0, 4)}


def _instance(iid: int, ds: list[Detection], env_id: str, segs: list, unit: Optional[float] = None) -> Instance:
    weight: collections.Counter = collections.Counter()
    for d in ds:
        weight[d.class_] += d.score
    cls = min(weight, key=lambda c: (-weight[c], c))
    role = next(d.role for d in ds if d.class_ == cls)
    pts = np.array([d.position for d in ds], float)
    lo = np.min([d.world_box[0] for d in ds], axis=0)
    hi = np.max([d.world_box[1] for d in ds], axis=0)
    counted = collections.Counter(s.segment_id for s in segs if s is not None)
    segment = None
    if counted:
        sid = min(counted, key=lambda k: (-counted[k], k))
        segment = next(s for s in segs if s is not None and s.segment_id == sid)
        lo, hi = np.minimum(lo, segment.aabb[0]), np.maximum(hi, segment.aabb[1])
    return Instance(instance_id=iid, env_id=env_id, class_=cls, role=role,
                    position=[round(float(v), 4) for v in np.median(pts, axis=0)],
                    world_box=[[round(float(v), 4) for v in lo], [round(float(v), 4) for v in hi]],
                    segment_id=None if segment is None else segment.segment_id,
                    views=sorted({d.view_id for d in ds}), detections=len(ds), units_per_metre=unit)


def occluded_by_instance(kept: list[Detection], instances: list[Instance], views: dict, lifted: dict,
                         min_fraction: float, summary: Optional[dict] = None
                         ) -> tuple[list[Detection], list[tuple[Detection, str]], list[Instance]]:
    """Step 3: an associated instance's box (all its views' points, and its segment's box) shows how large the
    object is; a detection whose box shows less than ``min_fraction`` of that box's projection (the projected 3D
    box is larger than the object: a lower bound, as the semantic detector's ``aabb`` method) is occluded by
    something outside its box, which the depth inside the box cannot see. Returns (kept, dropped with the detail,
    the instances that still have detections); ``summary`` gets ``occlusion_s`` and ``occluded_by_instance``."""
    from ltrrie.stages.detect.visibility import aabb_visibility

    t0 = time.perf_counter()
    boxes = {i.instance_id: i.world_box for i in instances}
    areas = lifted.get("areas", {})
    keep, drop = [], []
    for d in kept:
        box = boxes.get(d.instance_id) if d.instance_source == "associated" else None
        view = views.get(d.view_id)
        if box is None or view is None or id(d) not in areas:
            keep.append(d)
            continue
        vis = aabb_visibility(box, view.record, int(round(areas[id(d)])), max_samples=2000)
        if vis.fraction is not None and vis.fraction < min_fraction:
            drop.append((d, f"visible fraction {vis.fraction:.3f} < {min_fraction} of its instance's 3D box "
                            f"(seen from {len(next(i.views for i in instances if i.instance_id == d.instance_id))}"
                            " views)"))
        else:
            keep.append(d)
    left = {d.instance_id for d in keep}
    gone = {d.instance_id for d, _ in drop} - left
    out = []
    for inst in instances:
        if inst.instance_id in gone:
            continue
        members = [d for d in keep if d.instance_id == inst.instance_id]
        if len(members) != inst.detections:
            inst = inst.model_copy(update={"views": sorted({d.view_id for d in members}), "detections": len(members)})
        out.append(inst)
    if summary is not None:
        summary["occlusion_s"] = round(time.perf_counter() - t0, 4)
        summary["occluded_by_instance"] = len(drop)
    return keep, drop, out


def instance_boxes(instances: list[Instance]) -> dict[int, list]:
    """instance id -> world box, for the pairing's 'already on or in' test."""
    return {i.instance_id: i.world_box for i in instances}


def instances_unit(instances: list[Instance], path) -> float:
    """The world units per metre the instances of ``path`` (instances.jsonl) are in (1: metres), for the pairing's
    metric margins; instances in different units are an InputError."""
    units = {i.units_per_metre for i in instances}
    if len(units) > 1:
        from ltrrie.core.errors import InputError

        said = ", ".join("metres" if u is None else f"{u:g}" for u in sorted(units, key=lambda u: u or 0.0))
        raise InputError(path, f"instances in different units per metre ({said}): run `ltrrie filter` again")
    return next(iter(units), None) or 1.0
