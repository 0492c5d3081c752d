"""The render stage: the views of every viewpoint of an environment (the aimed view and the same position turned
60 degrees left and right by default) -> ``views.jsonl``, ``images/``, ``depth/``, ``instances/``.

View ids are ``<viewpoint_id>_c`` (the aimed view), ``_l60`` (turned left: yaw offset +60, counter-clockwise seen
from above) and ``_r60`` (turned right: offset -60). Every view of a viewpoint carries the viewpoint's aimed
instance id; the ``_c`` view is the one looking at it. The camera is the one the viewpoints were aimed with
(``camera.json``, :mod:`ltrrie.core.camera`); the pose (height above the floor, pitch) is the viewpoint's. A renderer
that plans its own views (``plans_views``: ``skybox``, the discretized views of MP3D panoramas with the simulator's
camera, :mod:`ltrrie.stages.render.skybox`) gets the viewpoints instead. The scene is loaded and the backend built
once per environment; files are encoded and written on a small pool of threads, a batch of views at a time while
the renderer waits, and made durable together (one ``syncfs``) before ``views.jsonl`` records them.
"""
from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Iterator, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ltrrie.core import layout
from ltrrie.core.camera import Camera, read_recorded
from ltrrie.core.frames import camera_to_world_from_yaw
from ltrrie.core.records import Intrinsics, Scene, View, Viewpoint
from ltrrie.core.views import image_file


class RenderOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    backend: str = Field("raycast", description="renderer: raycast (CPU ray casting), filament (open3d's "
                         "rasteriser, RGB + depth) or a plug-in of the ltrrie.renderers entry points")
    yaw_offsets_deg: list[float] = Field(default_factory=lambda: [-60.0, 0.0, 60.0], description="views per "
                                         "viewpoint: yaw offsets from the aimed heading (degrees, positive left)")
    jpeg_quality: int = Field(95, ge=1, le=100, description="quality of the JPEG images")
    write_threads: int = Field(2, ge=1, description="threads encoding and writing files")
    options: dict[str, Any] = Field(default_factory=dict, description="the renderer's own options (raycast: "
                                    "texture_filter; filament: timeout_s, start_timeout_s, attempts, max_edge_m)")
    camera: Optional[Camera] = Field(None, description="the camera (in a build: the config's `camera:` section); "
                                     "unset: the one the viewpoints were aimed with (camera.json); one that differs "
                                     "from that is an error")
    views: Optional[Literal["aimed", "level", "all"]] = Field(
        None, description="backend skybox: which of each panorama's 36 views: aimed (the paper's three), level (12) "
        "or all (36); the same as options.views")
    depth_from_mesh: Optional[bool] = Field(None, description="backend skybox: each view's depth ray cast from the "
                                            "scan's mesh; the same as options.depth_from_mesh")

    @model_validator(mode="after")
    def _check(self):
        from ltrrie.stages.render import RENDERERS

        for key in RENDERER_SHORTHANDS:  # render.views is render.options.views: one value reaches the renderer
            value = getattr(self, key)
            if value is None:
                continue
            if key in self.options and self.options[key] != value:
                raise ValueError(f"{key}={value!r} and options.{key}={self.options[key]!r} disagree")
            self.options = {**self.options, key: value}
        RENDERERS.validate(self.backend, self.options)
        return self


RENDERER_SHORTHANDS = ("views", "depth_from_mesh")  # RenderOptions fields that are options of the renderer
# a write turn: this many rendered views a writer thread (on the large demo home the turns' 2 threads kept 1.87-1.90
# cores busy at 16, against 1.73-1.74 at 4 and 1.64 at 1: fewer waits at each turn's end)
VIEWS_PER_WRITE_THREAD = 16


def view_tag(offset: float) -> str:
    o = float(offset)
    if abs(o) < 1e-9:
        return "c"
    mag = f"{abs(o):g}"
    return f"l{mag}" if o > 0 else f"r{mag}"


def plan_views(viewpoints: list[Viewpoint], opts: RenderOptions, camera: Optional[Camera] = None) -> Iterator[View]:
    """View records (without file paths) of the viewpoints, in order, taken with ``camera`` (default: the default
    camera) from each viewpoint's position and pitch."""
    camera = camera or Camera()
    intr = camera.intrinsics()
    for vp in viewpoints:
        for off in opts.yaw_offsets_deg:
            T = camera_to_world_from_yaw(vp.position, math.radians(vp.yaw_deg + off), math.radians(vp.pitch_deg))
            vid = f"{vp.viewpoint_id}_{view_tag(off)}"
            yield View(view_id=vid, env_id=vp.env_id, viewpoint_id=vp.viewpoint_id, yaw_offset_deg=float(off),
                       aimed_instance_id=vp.aimed_instance_id, intrinsics=Intrinsics(**intr),
                       camera_to_world=[[float(x) for x in row] for row in T], width=camera.width,
                       height=camera.height,
                       image=image_file(vid), floor_index=vp.floor_index, renderer=opts.backend)


def render_views(loaded, views: list[View], opts: RenderOptions, backend=None):
    """Yield (view, RenderResult) for each planned view, with one backend for the environment (a backend with
    ``render_view(view)``, such as ``skybox``, gets the whole view record)."""
    from ltrrie.stages.render import RENDERERS

    own = backend is None
    backend = backend or RENDERERS.create(opts.backend, opts.options, loaded)
    by_view = getattr(backend, "render_view", None)
    try:
        for v in views:
            yield v, by_view(v) if by_view else backend.render(v.intrinsics.model_dump(), np.asarray(v.camera_to_world))
    finally:
        if own:
            backend.close()


def render_env(build, env_id: str, opts: Optional[RenderOptions] = None, seed: int = 0, progress=None) -> dict:
    """Stage function: render every view of the environment's viewpoints; returns counts."""
    from ltrrie.core.errors import InputError
    from ltrrie.core.io import read_json, read_jsonl, sync_files, write_jsonl
    from ltrrie.sources import load_scene

    opts = opts or RenderOptions()
    env = layout.env_dir(build, env_id)
    vp_path = env / layout.VIEWPOINTS
    if not vp_path.exists():
        raise InputError(vp_path, "no viewpoints: run `ltrrie viewpoints` first")
    scene = read_json(env / layout.SCENE_JSON, Scene)
    viewpoints = read_jsonl(vp_path, Viewpoint)
    from ltrrie.stages.render import RENDERERS

    # a renderer that plans its own views (skybox: the simulator's camera) has no camera.json to agree with
    plans_views = getattr(RENDERERS.get(opts.backend), "plans_views", False)
    camera = None if plans_views else aimed_camera(env, opts.camera)
    _clear(env, (f"{layout.IMAGES_DIR}/*", f"{layout.DEPTH_DIR}/*", f"{layout.INSTANCES_DIR}/*"))
    t0 = time.perf_counter()
    loaded = load_scene(scene)
    t_load = time.perf_counter() - t0
    records: list[View] = []
    no_hit = 0
    with RENDERERS.create(opts.backend, opts.options, loaded) as backend, \
            ThreadPoolExecutor(max_workers=opts.write_threads) as pool:
        notes: dict = {}
        if plans_views:  # skybox: each viewpoint's discretized views, not yaw offsets
            planned, notes = backend.plan(viewpoints)
        else:
            planned = list(plan_views(viewpoints, opts, camera))
        t1 = time.perf_counter()
        t_setup = t1 - t0 - t_load  # the backend built and the views planned
        batch: list = []  # rendered views whose files are not written yet
        t_write = 0.0  # the write turns' seconds (the rest of the loop is the renderer's)

        def write_turn() -> None:
            nonlocal t_write
            tw = time.perf_counter()
            records.extend(_write_batch(pool, env, batch, opts.jpeg_quality))
            batch.clear()
            t_write += time.perf_counter() - tw

        for view, result in render_views(loaded, planned, opts, backend):
            batch.append((view, result))
            no_hit += result.no_hit_pixels
            if len(batch) >= VIEWS_PER_WRITE_THREAD * opts.write_threads:
                write_turn()
            if progress:
                progress()
        write_turn()
    # every file written, then all made durable at once (one syncfs), before views.jsonl records them
    sync_files(env, [env / rel for v in records for rel in (v.image, v.depth, v.instances) if rel])
    write_jsonl(env / layout.VIEWS, records)
    seconds = time.perf_counter() - t1
    return {"views": len(records), "renderer": opts.backend, "no_hit_pixels": no_hit,
            "load_s": round(t_load, 3), "setup_s": round(t_setup, 3), "render_s": round(seconds, 3),
            "write_s": round(t_write, 3),
            "views_per_s": round(len(records) / seconds, 2) if seconds > 0 and records else None, **notes}


def aimed_camera(env, asked: Optional[Camera] = None) -> Camera:
    """The camera to render an environment with: the one its viewpoints were aimed with (``camera.json``); where
    there is none (viewpoints written without one), ``asked`` or the default camera. ``asked`` differing from the
    recorded one is an error: the aim (height, pitch, the framing check) was computed for that camera."""
    from ltrrie.core.errors import InputError

    recorded = read_recorded(env)
    if recorded is None:
        return asked or Camera()
    if asked is not None and asked != recorded:
        diff = ", ".join(f"{k} {a} (aimed with {b})" for k, (a, b) in asked.differences(recorded).items())
        raise InputError(env / layout.CAMERA, f"the camera asked for differs from the one the viewpoints were aimed "
                         f"with: {diff}; rerun `ltrrie viewpoints` with that camera (its views are rendered with "
                         f"the camera they were aimed with), or leave the camera settings out")
    return recorded


def _clear(env, patterns) -> None:
    """Remove an earlier run's files, so a rerun (another backend, fewer viewpoints) never mixes old and new."""
    for pattern in patterns:
        for p in env.glob(pattern):
            if p.is_file() or p.is_symlink():
                p.unlink()


def _write_batch(pool, env, batch: list, quality: int) -> list:
    """Encode the files of a batch of rendered views on the writer threads and write them on this one, in view
    order as each view's encoding is done, while the renderer waits; the view records, in order. Rendering and
    writing take turns instead of running at once: a writer running beside the renderer slowed its ray casts and
    parallel kernels by more than the writer's own CPU (on 2 cores, 22 -> 25 ms a view, against 2.8 ms of writing;
    at nice 19 or 0 alike; a writer thread or a writer process at ``SCHED_IDLE`` was no faster than the turns
    either), and the turns take the renderer back to its speed alone. The files are created by one thread: two
    threads creating and renaming files in the same three folders at once took three times as long a file (the
    folders' locks), while the encoders (compiled, the GIL released) scale over the writer threads.
    ``VIEWS_PER_WRITE_THREAD * write_threads`` views a batch bounds the results held in memory (about 3 MB a
    640x480 view: about 100 MB with 2 write threads)."""
    from ltrrie.core.views import encode_view_files, write_encoded

    futures = [pool.submit(encode_view_files, view.view_id, result.rgb, result.depth, result.instances,
                           jpeg_quality=quality) for view, result in batch]
    return [view.model_copy(update={**write_encoded(env, f.result(), sync=False),
                                    "no_hit_pixels": int(result.no_hit_pixels)})
            for f, (view, result) in zip(futures, batch)]
