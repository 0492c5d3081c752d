"""``ltrrie bench pipeline``: views per second through detect + filter with the semantic detector, beside the
renderer's views per second on the same views, so the ratio shows whether detection is the slow stage.

The views come from one demo home built with the real stages (demo-scenes -> scan -> viewpoints -> render), from an
existing BUILD (``--build``; its files are not touched: the timed stages run on a linked copy), or from the
synthetic box room (``--synthetic``, also the fallback when no demo home can be built). Detect + filter is timed as
the stages run in a build (reading the id/depth PNGs, loading the scene geometry for the visible fractions, writing
the JSONL files), best of ``--repeat``; the renderer is timed on the same view records without writing files.
"""
from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

HELP = "views/s of detect + filter (semantic) beside the renderer's views/s on the same views"


def add_arguments(p) -> None:
    from ltrrie.core.camera import DEFAULT

    p.add_argument("--build", help="an existing BUILD with rendered views (default: build one demo home)")
    p.add_argument("--env", help="the environment of --build (default: the one with the most views)")
    p.add_argument("--synthetic", action="store_true", help="use the synthetic box room instead of a demo home")
    p.add_argument("--size", choices=["small", "large"], default="small", help="demo home size")
    p.add_argument("--per-floor", type=int, default=20, help="viewpoints per floor of the demo home (x3 views)")
    p.add_argument("--width", type=int, default=DEFAULT.width, help="the camera's (default %(default)s)")
    p.add_argument("--height", type=int, default=DEFAULT.height, help="the camera's (default %(default)s)")
    p.add_argument("--repeat", type=int, default=3, help="detect + filter runs (best and median are reported)")
    p.add_argument("--out", help="keep the bench build here (default: a temporary folder)")


def _demo_build(root: Path, args) -> tuple[Path, str, dict]:
    from ltrrie.run.config import BuildConfig, apply_overrides
    from ltrrie.run.runner import run_build

    data = apply_overrides({"seed": 0, "demo": {"hm3d": 1, "mp3d": 0}},
                           [f"demo.size={args.size}", f"viewpoints.per_floor={args.per_floor}",
                            f"camera.width={args.width}", f"camera.height={args.height}"])
    build = root / "demo"
    rr = run_build(BuildConfig.model_validate(data), build, log=lambda *a, **k: None)
    ok = [r for r in rr.results if r.get("status") == "ok"]
    if not ok:
        raise RuntimeError(f"demo build failed: {str(rr.failed)[:300]}")
    return build, ok[0]["env_id"], {"stage_seconds": ok[0].get("stage_seconds", {})}


def _synthetic_build(root: Path, args) -> tuple[Path, str, dict]:
    from ltrrie.synth import rooms as synthetic

    build = root / "synthetic"
    cams = [synthetic.Camera((x, y, 1.0), yaw) for x in (-0.5, 0.0, 0.5) for y in (-1.0, 0.0, 1.0)
            for yaw in (-60.0, -30.0, 0.0, 30.0, 60.0)]
    t = time.perf_counter()
    synthetic.write_env(build, "synthetic-room", cameras=cams, width=args.width, height=args.height)
    return build, "synthetic-room", {"synthetic_write_s": round(time.perf_counter() - t, 3)}


def _linked_copy(build: Path, env_id: str, root: Path) -> Path:
    """A BUILD holding only ``env_id`` whose pixel folders are symlinks to the original (nothing is copied)."""
    import shutil

    from ltrrie.core import layout

    src, dst = layout.env_dir(build, env_id), layout.env_dir(root / "copy", env_id)
    dst.mkdir(parents=True)
    for name in (layout.SCENE_JSON, layout.VIEWS):
        shutil.copy2(src / name, dst / name)
    for sub in (layout.IMAGES_DIR, layout.DEPTH_DIR, layout.INSTANCES_DIR):
        if (src / sub).exists():
            os.symlink((src / sub).resolve(), dst / sub)
    return root / "copy"


def _time_detect_filter(build: Path, env_id: str, repeat: int) -> dict:
    from ltrrie.stages.detect import DetectOptions, detect_env
    from ltrrie.stages.filters import filter_env

    det_s, filt_s, last = [], [], None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        d = detect_env(build, env_id, DetectOptions(detector="semantic"))
        t1 = time.perf_counter()
        f = filter_env(build, env_id)
        t2 = time.perf_counter()
        det_s.append(t1 - t0)
        filt_s.append(t2 - t1)
        last = (d, f)
    both = [a + b for a, b in zip(det_s, filt_s)]
    n = last[0]["views"]
    return {"views": n, "detections": last[0]["detections"], "kept": last[1]["kept"], "reasons": last[1]["reasons"],
            "visible_method": last[0]["visible_method"], "detect_s_best": round(min(det_s), 4),
            "filter_s_best": round(min(filt_s), 4), "detect_filter_s_best": round(min(both), 4),
            "detect_filter_s_median": round(statistics.median(both), 4),
            "detect_filter_views_per_s": round(n / max(min(both), 1e-9), 1)}


def _time_renderer(build: Path, env_id: str) -> dict:
    from ltrrie.core import layout
    from ltrrie.core.io import read_json, read_jsonl
    from ltrrie.core.records import Scene, View
    from ltrrie.sources import load_scene

    env = layout.env_dir(build, env_id)
    views = read_jsonl(env / layout.VIEWS, View)
    loaded = load_scene(read_json(env / layout.SCENE_JSON, Scene))
    if views[0].renderer == "synthetic":
        name = "synthetic room ray cast (ids only)"
        t = time.perf_counter()
        n = _render_with_caster(loaded, views)
    else:
        from ltrrie.stages.render.stage import RenderOptions, render_views

        name = views[0].renderer or "raycast"
        opts = RenderOptions(backend=name)  # the views are planned: their records carry the camera
        t = time.perf_counter()
        n = sum(1 for _ in render_views(loaded, views, opts))
    seconds = time.perf_counter() - t
    return {"renderer": name, "render_s": round(seconds, 4), "render_views_per_s": round(n / max(seconds, 1e-9), 1)}


def _render_with_caster(loaded, views) -> int:
    """Instance ids + depth by ray casting the whole scene per view (what the synthetic room's files came from)."""
    import numpy as np

    from ltrrie.core.frames import pixel_rays
    from ltrrie.geometry.raycast import Caster

    caster = Caster(loaded.semantic.mesh)
    face_ids = np.asarray(loaded.semantic.face_instance)
    for v in views:
        T = np.asarray(v.camera_to_world)
        origins, dirs = pixel_rays(v.intrinsics.model_dump(), T)
        hits = caster.cast(origins, dirs)
        _ = np.where(hits.hit, face_ids[np.where(hits.hit, hits.primitive, 0)], 0)
    return len(views)


def run(args) -> dict:
    from ltrrie.core import layout

    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-pipeline-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        extra: dict = {}
        if args.build:
            build = Path(args.build)
            envs = layout.env_ids(build)
            env_id = args.env or max(envs, key=lambda e: (layout.env_dir(build, e) / layout.VIEWS).stat().st_size
                                     if (layout.env_dir(build, e) / layout.VIEWS).exists() else -1)
            source = "build"
        elif args.synthetic:
            build, env_id, extra = _synthetic_build(root, args)
            source = "synthetic"
        else:
            try:
                build, env_id, extra = _demo_build(root, args)
                source = "demo"
            except Exception as e:  # a missing stage must not hide the measurement: say so and use the room
                build, env_id, extra = _synthetic_build(root, args)
                extra["demo_unavailable"] = f"{type(e).__name__}: {str(e)[:200]}"
                source = "synthetic"
        work = _linked_copy(build, env_id, root)
        result = {"source": source, "env_id": env_id, "cpus": os.cpu_count(), **extra}
        result.update(_time_detect_filter(work, env_id, args.repeat))
        try:
            result.update(_time_renderer(build, env_id))
            result["detect_filter_vs_render"] = round(
                result["detect_filter_views_per_s"] / max(result["render_views_per_s"], 1e-9), 2)
        except Exception as e:
            result["renderer_unavailable"] = f"{type(e).__name__}: {str(e)[:200]}"
        return result
