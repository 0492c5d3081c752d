"""Viewpoints: seeded samples of each floor's navigable grid, each aimed at the nearest visible target object or
receptacle (objects whose ``role`` is not null), as in the paper; the renderer adds the views turned 60 degrees
left and right of each.

Aiming: the camera (:class:`ltrrie.core.camera.Camera`, the build's ``camera:`` section, written to ``camera.json``
for the renderer) sits ``above_floor`` over the floor point, tilted by its ``pitch_deg``. Candidates are the objects
of that floor (their box centre in the floor's band) between ``min_distance`` and ``max_distance`` (3D distance from
the camera to the object's axis-aligned box), whose centre is within ``max_elevation_deg`` of the horizon (so it is
in the picture without pitching) and which are visible: a ray from the camera to the box centre, or to one of eight
points half way to its corners, first hits something inside the box. The nearest candidate wins (``aim: nearest``,
the paper's rule); with ``aim: nearest_framed`` the nearest candidate whose whole box is in the picture of the aimed
view (its eight corners inside the image of the camera's ``hfov_deg`` and ``width`` / ``height``) wins, and the
nearest visible one only where none is framed, so that fewer aimed objects come out clipped at the image edge (up
close, a chair seen from 1 m height without pitch rarely fits). The heading points at the winner's centre. A grid
point with no visible object is dropped and counted (``no_visible_object``); ``framed`` counts the viewpoints whose
aimed object's box fits the picture.

Scenes without labels (``aim_source``, :mod:`ltrrie.stages.aim_targets`): on a floor without labelled objects
(``auto``, the default) or always (``geometry``) the candidates are the floor's geometric segments, the things
standing in the room (:mod:`ltrrie.geometry.segments`), with the same rules; each viewpoint records its
``aim_source``, the aimed ``aimed_instance_id`` or ``aimed_segment_id``, and the ``aimed_box``. The segments go to
``segments.jsonl``.

Panorama scans (the ``mp3d-panoramas`` source) have no grid: their viewpoints are the connectivity panoramas, aimed
by the same rules (:mod:`ltrrie.stages.panorama_viewpoints`); no top-down pictures.
"""
from __future__ import annotations

import math
from typing import Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core import layout
from ltrrie.core.camera import Camera, write_recorded
from ltrrie.geometry.floors import detect_floors
from ltrrie.geometry.navgrid import NavGrid, NavParams, navigable_grid, sample_points
from ltrrie.geometry.raycast import Caster, shared_caster
from ltrrie.core.records import Floor, Scene, Segment, Viewpoint
from ltrrie.stages.aim_targets import AimSourceOption, floor_targets
from ltrrie.core.seeds import derive_seed


class ViewpointOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    spacing: float = Field(0.5, gt=0, description="grid spacing (m)")
    per_floor: Optional[int] = Field(None, ge=1, description="grid points sampled per floor; unset: all")
    fraction: Optional[float] = Field(None, gt=0, le=1, description="fraction of grid points sampled per floor")
    robot_radius: float = Field(0.25, ge=0)
    robot_height: float = Field(1.35, gt=0)
    resolution: float = Field(0.05, gt=0, description="raster cell of the obstacle and floor checks (m)")
    min_distance: float = Field(0.3, ge=0)
    max_distance: float = Field(8.0, gt=0)
    max_elevation_deg: float = Field(20.0, gt=0, le=90,
                                     description="aimed object centre at most this far above/below the optical axis")
    aim: Literal["nearest", "nearest_framed"] = Field(
        "nearest", description="nearest: the nearest visible object (the paper); nearest_framed: the nearest visible "
        "one whose box fits the aimed view, else the nearest")
    aim_source: AimSourceOption = Field(
        "auto", description="what to aim at: labels (the scene's labelled objects), geometry (things standing in "
        "the room, found from the geometry: segments.jsonl), auto (labels where a floor has them, else geometry)")
    topdown: bool = Field(True, description="write topdown_floor<k>.png")
    camera: Camera = Field(default_factory=Camera, description="the camera (in a build: the config's top-level "
                           "`camera:` section): its height above the floor and pitch place it, its picture is what "
                           "nearest_framed checks")

    def nav_params(self) -> NavParams:
        return NavParams(spacing=self.spacing, robot_radius=self.robot_radius, robot_height=self.robot_height,
                         resolution=self.resolution)


def _objects_on_floor(scene: Scene, floor: Floor, floors: list[Floor]):
    out = []
    for o in scene.objects:
        if o.role is None:
            continue
        if o.floor_index is not None and len(floors) > 1:
            if o.floor_index != floor.index:
                continue
        else:
            cz = 0.5 * (o.aabb[0][2] + o.aabb[1][2])
            lo = floor.z_min if floor.z_min is not None else floor.height - 0.3
            hi = floor.z_max if floor.z_max is not None else math.inf
            if not (lo <= cz < hi):
                continue
        out.append(o)
    return out


def _ray_box_entry(origins, dirs, lo, hi):
    """Entry parameter of rays (origin + t * dir) into boxes [lo, hi] (0 when the origin is inside; inf: missed).
    The slabs' entries and exits are combined by fmax / fmin of the three axes' columns: np.nanmax's and
    np.nanmin's values (they are fmax.reduce and fmin.reduce), without their strided reductions and nan checks."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
        t1 = (lo - origins) * inv
        t2 = (hi - origins) * inv
    near, far = np.minimum(t1, t2), np.maximum(t1, t2)
    tmin = np.fmax(np.fmax(near[..., 0], near[..., 1]), near[..., 2])
    tmax = np.fmin(np.fmin(far[..., 0], far[..., 1]), far[..., 2])
    tmin = np.maximum(tmin, 0.0)
    return np.where(tmax >= tmin, tmin, np.inf)


def framed(cams: np.ndarray, lo: np.ndarray, hi: np.ndarray, camera: Camera, margin_px: float = 1.0) -> np.ndarray:
    """For camera centres (P, 3) each aimed at the centre of its box [lo, hi] (P, 3) (heading to the centre, the
    camera's pitch): whether all eight corners of the box project inside the camera's image, ``margin_px`` inside
    its edges, and in front of the camera. The camera axes are those of
    :func:`ltrrie.core.frames.camera_to_world_from_yaw`."""
    pitch_deg, hfov_deg, aspect, width = camera.pitch_deg, camera.hfov_deg, camera.aspect, camera.width
    centre = 0.5 * (lo + hi)
    yaw = np.arctan2(centre[:, 1] - cams[:, 1], centre[:, 0] - cams[:, 0])
    p = math.radians(pitch_deg)
    forward = np.stack([np.cos(yaw) * math.cos(p), np.sin(yaw) * math.cos(p), np.full_like(yaw, math.sin(p))], 1)
    right = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], 1)
    down = np.cross(forward, right)
    signs = np.array([[sx, sy, sz] for sx in (0, 1) for sy in (0, 1) for sz in (0, 1)], float)
    corners = lo[:, None, :] + signs[None] * (hi - lo)[:, None, :]  # (P, 8, 3)
    rel = corners - cams[:, None, :]
    z = np.einsum("pkc,pc->pk", rel, forward)
    x = np.einsum("pkc,pc->pk", rel, right)
    y = np.einsum("pkc,pc->pk", rel, down)
    tx = math.tan(math.radians(hfov_deg) / 2) * (1 - 2 * margin_px / width)
    ty = math.tan(math.radians(hfov_deg) / 2) / aspect * (1 - 2 * margin_px * aspect / width)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = (z > 1e-6) & (np.abs(x) <= tx * z) & (np.abs(y) <= ty * z)
    return inside.all(axis=1)


def _in_sight(caster: Caster, cams: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per camera-box pair (P,): whether a ray to the box's centre or half way to one of its corners reaches it."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    offsets = np.concatenate([np.zeros((1, 3)), 0.25 * signs])  # centre, and half way to each corner
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    targets = centre[:, None, :] + offsets[None] * (2 * half[:, None, :])  # (P, 9, 3)
    origins = np.broadcast_to(cams[:, None, :], targets.shape)
    dirs = targets - origins  # t = 1 at the target
    hits = caster.cast(origins, dirs)
    entry = _ray_box_entry(origins, dirs, lo[:, None, :] - 0.01, hi[:, None, :] + 0.01)
    length = np.linalg.norm(dirs, axis=-1)
    return (hits.t >= entry - 0.02 / np.maximum(length, 1e-9)).any(axis=1)


def aim(caster: Optional[Caster], cams: np.ndarray, objects, opts: ViewpointOptions):
    """For each camera centre (K, 3): (index into ``objects`` or -1, distance, framed) of the aimed object: the
    nearest visible one, or with ``aim: nearest_framed`` the nearest visible one whose box fits the aimed view,
    else the nearest visible one. Without a mesh (``caster`` None): the nearest box within the distance and
    elevation limits, with no line-of-sight check, none counted framed."""
    K, M = len(cams), len(objects)
    best = np.full(K, -1)
    best_d = np.full(K, np.inf)
    best_framed = np.zeros(K, bool)
    if K == 0 or M == 0:
        return best, best_d, best_framed
    lo = np.array([o.aabb[0] for o in objects], float)
    hi = np.array([o.aabb[1] for o in objects], float)
    centre = 0.5 * (lo + hi)
    d = np.linalg.norm(np.maximum(np.maximum(lo[None] - cams[:, None], 0), cams[:, None] - hi[None]), axis=-1)
    rel = centre[None] - cams[:, None]
    horiz = np.linalg.norm(rel[..., :2], axis=-1)
    cam = opts.camera
    elev = np.degrees(np.arctan2(rel[..., 2], horiz)) - cam.pitch_deg
    ok = (d >= opts.min_distance) & (d <= opts.max_distance) & (np.abs(elev) <= opts.max_elevation_deg) & (horiz > 1e-6)
    ki, mi = np.nonzero(ok)
    if len(ki) == 0:
        return best, best_d, best_framed
    if caster is None:
        visible, fits = np.ones(len(ki), bool), np.zeros(len(ki), bool)
    else:
        visible = _in_sight(caster, cams[ki], lo[mi], hi[mi])
        fits = framed(cams[ki], lo[mi], hi[mi], cam)
    dv = np.where(visible, d[ki, mi], np.inf)
    if opts.aim == "nearest_framed":  # by camera, framed first, nearest first
        order = np.lexsort((dv, ~fits, ki))
    else:  # by camera, nearest first
        order = np.lexsort((dv, ki))
    first = np.ones(len(order), bool)
    first[1:] = ki[order][1:] != ki[order][:-1]
    sel = order[first]
    sel = sel[np.isfinite(dv[sel])]
    best[ki[sel]] = mi[sel]
    best_d[ki[sel]] = dv[sel]
    best_framed[ki[sel]] = fits[sel]
    return best, best_d, best_framed


def compute_viewpoints(loaded, opts: ViewpointOptions, seed: int, caster: Optional[Caster] = None,
                       segments: Optional[dict] = None):
    """Viewpoints of a LoadedScene: ``(viewpoints, grids, counts)``; ``grids`` maps floor index to its NavGrid.
    ``segments``, when given, receives floor index -> the floor's Segment records (floors aimed by geometry)."""
    scene: Scene = loaded.record
    caster = caster or shared_caster(loaded.color)
    floors = list(scene.floors) or detect_floors(loaded, caster=caster)
    viewpoints: list[Viewpoint] = []
    grids: dict[int, NavGrid] = {}
    counts = {"floors": len(floors), "grid_points": 0, "sampled": 0, "no_visible_object": 0, "viewpoints": 0,
              "framed": 0, "aim_source": {}, "segments": 0, "empty_floors": {}}
    for floor in floors:
        grid = navigable_grid(loaded, floor, opts.nav_params(), caster)
        grids[floor.index] = grid
        if not len(grid.points):
            counts["empty_floors"][str(floor.index)] = why_no_grid_points(grid)
        rng = np.random.default_rng(derive_seed(seed, scene.env_id, "viewpoints", str(floor.index)))
        idx = sample_points(grid, rng, opts.per_floor, opts.fraction)
        counts["grid_points"] += len(grid.points)
        counts["sampled"] += len(idx)
        objects, source, segs = floor_targets(_objects_on_floor(scene, floor, floors), grid, caster,
                                              opts.aim_source, scene.env_id)
        counts["segments"] += len(segs)
        if segments is not None and segs:
            segments[floor.index] = segs
        cams = grid.points[idx] + np.array([0.0, 0.0, opts.camera.above_floor])
        best, dist, fits = aim(caster, cams, objects, opts)
        for n, (gi, cam, b, dd, fit) in enumerate(zip(idx, cams, best, dist, fits)):
            if b < 0:
                counts["no_visible_object"] += 1
                continue
            counts["framed"] += int(fit)
            counts["aim_source"][source] = counts["aim_source"].get(source, 0) + 1
            obj = objects[b]
            c = 0.5 * (np.asarray(obj.aabb[0]) + np.asarray(obj.aabb[1]))
            yaw = math.degrees(math.atan2(c[1] - cam[1], c[0] - cam[0]))
            viewpoints.append(Viewpoint(
                viewpoint_id=f"f{floor.index}-{int(gi):04d}", env_id=scene.env_id, floor_index=floor.index,
                position=[round(float(x), 5) for x in cam], floor_height=round(float(grid.points[gi][2]), 5),
                yaw_deg=round(yaw, 4), pitch_deg=opts.camera.pitch_deg, aimed_instance_id=obj.instance_id,
                aimed_distance=round(float(dd), 4), grid_index=[int(x) for x in grid.lattice[gi]],
                aim_source=source, aimed_segment_id=obj.segment_id,
                aimed_box=[[round(float(v), 4) for v in row] for row in obj.aabb]))
    counts["viewpoints"] = len(viewpoints)
    return viewpoints, grids, counts


def why_no_grid_points(grid: NavGrid) -> str:
    """Why a floor's navigable grid has no points, in the grid rule's terms (README: Viewpoints)."""
    if not grid.floor_mask.any():
        return "no floor surface found at its height"
    if not grid.indoor.any():
        return "nothing above the floor (a grid point needs a ceiling or roof over it: an open-top storey or scan)"
    if not grid.free.any():
        n_floor, n_in = int(grid.floor_mask.sum()), int(grid.indoor.sum())
        return (f"no place for the robot: {n_in} of the {n_floor} floor cells have something above them (a grid "
                f"point needs a ceiling or roof over it), and each of those is within the robot's radius of an "
                f"obstacle")
    return "the free region holds no point of the grid's spacing"


def viewpoints_env(build, env_id: str, opts: Optional[ViewpointOptions] = None, seed: int = 0) -> dict:
    """Stage function: writes ``scenes/<env>/viewpoints.jsonl``, ``camera.json`` (the camera they were aimed with,
    which the renderer takes) and the top-down pictures; returns counts."""
    from ltrrie.core.io import read_json, write_jsonl
    from ltrrie.sources import load_scene

    opts = opts or ViewpointOptions()
    env = layout.env_dir(build, env_id)
    scene = read_json(env / layout.SCENE_JSON, Scene)
    loaded = load_scene(scene)
    segments: dict[int, list[Segment]] = {}
    camera = opts.camera
    if "panoramas" in loaded.extras:  # mp3d-panoramas: the connectivity panoramas are the viewpoints (no grid)
        from ltrrie.stages.panorama_viewpoints import panorama_viewpoints

        vps, counts, camera = panorama_viewpoints(loaded, opts, seed, segments, aim, _objects_on_floor)
        grids: dict = {}
    else:
        vps, grids, counts = compute_viewpoints(loaded, opts, seed, shared_caster(loaded.color), segments)
    write_jsonl(env / layout.VIEWPOINTS, vps)
    write_recorded(env, camera)
    all_segments = [s for k in sorted(segments) for s in segments[k]]
    if all_segments:
        write_jsonl(env / layout.SEGMENTS, all_segments)
    elif (env / layout.SEGMENTS).exists():
        (env / layout.SEGMENTS).unlink()
    for old in env.glob("topdown_floor*.png"):
        old.unlink()
    if opts.topdown:
        from ltrrie.stages.render.topdown import write_topdown

        for k, grid in grids.items():
            write_topdown(env / f"topdown_floor{k}.png", grid, [v for v in vps if v.floor_index == k], scene,
                          segments=segments.get(k, []))
    return counts
