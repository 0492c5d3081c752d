"""Viewpoints of a panorama scan (the ``mp3d-panoramas`` source): the robot's positions are the connectivity
panoramas, so there is no grid; each is aimed as the paper aims a grid point.

Per panorama (``included`` and with a skybox; ``per_floor`` / ``fraction`` sample them per floor with the seed): the
camera is the pose's position, the floor the one whose band holds the floor under it (position minus the
connectivity ``height``). The aim (``aim_source`` as for grid points): the nearest object with a role (target or
receptacle) of that floor; with the segmentation mesh, the nearest one in sight by the rules of
:func:`ltrrie.stages.viewpoints.aim` (line of sight, ``min_distance`` .. ``max_distance``, within
``max_elevation_deg`` of the horizon; ``nearest_framed`` checks the skybox views' picture), and on a floor without
labelled objects the geometric segments of the mesh (:mod:`ltrrie.stages.aim_targets`); without the mesh, the
nearest labelled object by its box within the same distances and elevation (no line-of-sight check, said in the
counts). The ``skybox`` renderer turns the aim into the level view whose heading is nearest it and the level views
60 degrees left and right. A panorama that sees nothing to aim at is kept without an aim (``aimed_instance_id``
null, ``yaw_deg`` 90: heading 0): its views fall back to the 12 level views, and the counts say how many
(``not_aimed``).
"""
from __future__ import annotations

import math

import numpy as np

from ltrrie.core.records import Viewpoint
from ltrrie.core.seeds import derive_seed
from ltrrie.geometry.floors import floor_of_height

NO_AIM_YAW = 90.0  # heading 0 (world +y)
DEFAULT_HEIGHT = 1.5  # camera above the floor when a connectivity entry has no height


def simulator_camera(above_floor: float = DEFAULT_HEIGHT):
    """The skybox views' camera (640 x 480, vertical FOV 60 degrees, level) as a :class:`~ltrrie.core.camera.Camera`:
    what ``nearest_framed`` checks and ``camera.json`` records for a panorama scan."""
    from ltrrie.core.camera import Camera
    from ltrrie.sources.formats import skybox as sb

    K = sb.view_intrinsics()
    hfov = 2 * math.degrees(math.atan(K["width"] / 2 / K["fx"]))
    return Camera(width=K["width"], height=K["height"], hfov_deg=round(hfov, 4), above_floor=above_floor, pitch_deg=0.0)


def panorama_viewpoints(loaded, opts, seed: int, segments: dict, aim, objects_on_floor):
    """(viewpoints, counts, camera) of a LoadedScene of the mp3d-panoramas source. ``opts``: the ViewpointOptions;
    ``segments`` receives floor index -> the Segment records of floors aimed by geometry; ``aim`` and
    ``objects_on_floor``: :func:`ltrrie.stages.viewpoints.aim` and its floor filter (passed in by that stage)."""
    from ltrrie.geometry.navgrid import navigable_grid
    from ltrrie.stages.aim_targets import AimTarget, floor_targets

    scene = loaded.record
    floors = list(scene.floors)
    panos = loaded.extras["panoramas"]
    has_mesh = len(loaded.color.faces) > 0  # the segmentation mesh (with or without object ids)
    heights = [p.pano.height for p in panos if p.pano.height is not None]
    camera = simulator_camera(float(np.median(heights)) if heights else DEFAULT_HEIGHT)
    opts = opts.model_copy(update={"camera": camera})
    counts = {"floors": len(floors), "panoramas": len(panos), "sampled": 0, "viewpoints": 0, "aimed": 0,
              "not_aimed": 0, "framed": 0, "aim_source": {}, "segments": 0,
              "line_of_sight": "segmentation mesh" if has_mesh else "none (no segmentation mesh: nearest box)"}
    caster = None
    if has_mesh:
        from ltrrie.geometry.raycast import Caster

        caster = Caster(loaded.color)
    by_floor: dict = {}
    for p in panos:
        z = p.pano.floor_z if p.pano.floor_z is not None else float(p.pano.pose[2, 3]) - DEFAULT_HEIGHT
        k = floor_of_height(floors, z + 0.05) if floors else 0
        by_floor.setdefault(0 if k is None else k, []).append((p, z))
    out: list[Viewpoint] = []
    for fi in sorted(by_floor):
        items = sorted(by_floor[fi], key=lambda t: t[0].pano.index)
        rng = np.random.default_rng(derive_seed(seed, scene.env_id, "viewpoints", str(fi)))
        n = len(items)
        keep = n if opts.per_floor is None else min(opts.per_floor, n)
        if opts.fraction is not None:
            keep = min(keep, int(round(n * opts.fraction)))
        idx = np.arange(n) if keep >= n else np.sort(rng.choice(n, size=keep, replace=False))
        items = [items[i] for i in idx]
        counts["sampled"] += len(items)
        floor = next((f for f in floors if f.index == fi), None)
        labelled = objects_on_floor(scene, floor, floors) if floor is not None else \
            [o for o in scene.objects if o.role is not None]
        cams = np.array([p.pano.position for p, _ in items]).reshape(-1, 3)
        if opts.aim_source == "labels" or (opts.aim_source == "auto" and labelled) or not has_mesh or floor is None:
            targets = [AimTarget(o.aabb, instance_id=o.instance_id) for o in labelled]
            source = "labels" if targets else None
        else:  # no labels on this floor: the things standing in the room, from the segmentation mesh
            grid = navigable_grid(loaded, floor, opts.nav_params(), caster)
            targets, source, segs = floor_targets(labelled, grid, caster, opts.aim_source, scene.env_id)
            counts["segments"] += len(segs)
            if segs:
                segments[fi] = segs
        best, dist, fits = aim(caster, cams, targets, opts)  # no caster without the mesh: the nearest box
        for (p, z), cam, b, d, fit in zip(items, cams, best, dist, fits):
            vp = Viewpoint(viewpoint_id=p.pano.image_id, env_id=scene.env_id, floor_index=fi,
                           position=[round(float(x), 6) for x in cam], floor_height=round(float(z), 5),
                           yaw_deg=NO_AIM_YAW, pitch_deg=0.0)
            if b >= 0:
                t = targets[b]
                c = 0.5 * (np.asarray(t.aabb[0]) + np.asarray(t.aabb[1]))
                vp.yaw_deg = round(math.degrees(math.atan2(c[1] - cam[1], c[0] - cam[0])), 4)
                vp.aimed_instance_id = t.instance_id
                vp.aimed_segment_id = t.segment_id
                vp.aimed_box = [[round(float(v), 4) for v in row] for row in t.aabb]
                vp.aimed_distance = round(float(d), 4)
                vp.aim_source = source
                counts["aimed"] += 1
                counts["framed"] += int(fit)
                counts["aim_source"][source] = counts["aim_source"].get(source, 0) + 1
            else:
                counts["not_aimed"] += 1
            out.append(vp)
    counts["viewpoints"] = len(out)
    if counts["not_aimed"]:
        counts["not_aimed_views"] = "level (the 12 level views under render views: aimed)"
    return out, counts, camera


def is_panorama_scene(loaded) -> bool:
    return "panoramas" in getattr(loaded, "extras", {})
