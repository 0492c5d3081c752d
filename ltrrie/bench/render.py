"""``ltrrie bench render``: the same views rendered by the ``raycast`` backend (RGB + depth + instance ids), by the
``filament`` backend (open3d OffscreenRenderer: RGB + depth), and by open3d ``cast_rays`` alone on the same rays
(the ceiling of the ray-casting approach), in one run, in memory (no files written).

The scene is a demo HM3D home (``--size large`` by default: about a million triangles, 2048 px textures) built with
the real stages (demo-scenes -> scan -> load_scene -> viewpoints); the synthetic box house stands in when the demo
generator is not there. Each backend renders every view once untimed first (warm-up: caches, shader compilation),
then timed passes (``--repeat`` for raycast and cast_rays, interleaved; one for filament); the best pass is
reported. Setup (scene build) is reported separately.
"""
from __future__ import annotations

import math
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

HELP = "views/s of the raycast renderer (RGB+depth+ids) vs filament (RGB+depth) vs raw open3d cast_rays"


def add_arguments(p) -> None:
    from ltrrie.core.camera import DEFAULT

    p.add_argument("--size", choices=["small", "large"], default="large", help="demo home size (default large)")
    p.add_argument("--views", type=int, default=24, help="views rendered per backend per pass")
    p.add_argument("--repeat", type=int, default=3, help="timed passes of raycast and cast_rays, interleaved (best "
                   "reported); filament: one (it is slow)")
    p.add_argument("--width", type=int, default=DEFAULT.width, help="the camera's (default %(default)s)")
    p.add_argument("--height", type=int, default=DEFAULT.height, help="the camera's (default %(default)s)")
    p.add_argument("--hfov", type=float, default=DEFAULT.hfov_deg, help="the camera's (default %(default)s)")
    p.add_argument("--no-filament", action="store_true", help="skip the filament backend")
    p.add_argument("--texture-filter", choices=["mipmap", "bilinear"], default="mipmap",
                   help="raycast texture sampling (default mipmap)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", help="keep the demo home and its build here (default: a temporary folder)")


def _scene(root: Path, size: str, seed: int):
    """(LoadedScene, description) of one demo HM3D home, or the synthetic box house without the generator."""
    try:
        from ltrrie.synth import demo
    except ImportError:
        demo = None
    if demo is None:
        from ltrrie.synth.boxes import box_house

        return box_house(2, subdivide=6 if size == "large" else 2), "synthetic box house (no demo generator)"
    from ltrrie.core.io import read_json
    from ltrrie.core.records import Scene
    from ltrrie.stages.scan import scan
    from ltrrie.sources import load_scene

    homes = demo.generate(root / "raw", hm3d=1, mp3d=0, seed=seed, size=size)
    scan(root / "raw", root / "build")
    rec = read_json(root / "build" / "scenes" / homes[0].env_id / "scene.json", Scene)
    return load_scene(rec), f"demo {size} HM3D home {homes[0].env_id}"


def _views(loaded, n: int, args, seed: int):
    from ltrrie.core.camera import Camera
    from ltrrie.core.records import Intrinsics
    from ltrrie.stages.render.stage import RenderOptions, plan_views
    from ltrrie.stages.viewpoints import ViewpointOptions, compute_viewpoints

    per_floor = max(1, math.ceil(n / 3 / max(1, len(loaded.record.floors) or 1)))
    camera = Camera(width=args.width, height=args.height, hfov_deg=args.hfov)
    vps, _, _ = compute_viewpoints(loaded, ViewpointOptions(per_floor=per_floor, camera=camera), seed)
    views = list(plan_views(vps, RenderOptions(), camera))[:n]
    if not views:  # pragma: no cover - a scene without visible objects
        raise RuntimeError("no viewpoints in the bench scene")
    return [(v.intrinsics.model_dump() if isinstance(v.intrinsics, Intrinsics) else v.intrinsics,
             np.asarray(v.camera_to_world)) for v in views]


def timed(fns: dict, views, repeat: int) -> tuple[dict, dict]:
    """Views per second of each function (best pass), the passes of the functions interleaved so that a change in
    the machine's load hits them alike; the first (warm-up) pass's outputs are returned for comparisons."""
    outs = {name: [fn(K, T) for K, T in views] for name, fn in fns.items()}
    best = {name: math.inf for name in fns}
    for _ in range(max(1, repeat)):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for K, T in views:
                fn(K, T)
            best[name] = min(best[name], time.perf_counter() - t0)
    return {name: len(views) / b for name, b in best.items()}, outs


def run(args) -> dict:
    from ltrrie.geometry.raycast import default_threads
    from ltrrie.stages.render.raycast import RaycastBackend

    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-render-") as tmp:
        root = Path(args.root) if args.root else Path(tmp)
        t0 = time.perf_counter()
        loaded, what = _scene(root, args.size, args.seed)
        t_scene = time.perf_counter() - t0
        views = _views(loaded, args.views, args, args.seed)

        t0 = time.perf_counter()
        ray = RaycastBackend(loaded, texture_filter=args.texture_filter)
        t_build = time.perf_counter() - t0
        rays = {id(T): ray.rays(K, T) for K, T in views}  # made before the clock starts
        rates, outs = timed({"raycast": lambda K, T: ray.render(K, T),
                              "cast_rays": lambda K, T: ray.caster.scene.cast_rays(rays[id(T)], nthreads=ray.nthreads)},
                             views, args.repeat)
        raycast_vps, cast_vps, ray_out = rates["raycast"], rates["cast_rays"], outs["raycast"]

        result = {
            "scene": what,
            "triangles": int(len(loaded.color.faces)),
            "textures": len(loaded.color.textures or []),
            "semantic": ("shares the colour mesh's triangles" if getattr(ray, "sem_shares_hits", False)
                         else "separate mesh (second cast)" if ray.renders_instances else "none"),
            "width": args.width,
            "height": args.height,
            "views": len(views),
            "threads": default_threads() or "all cores",
            "texture_filter": args.texture_filter,
            "raycast_views_per_s": round(raycast_vps, 2),
            "cast_rays_views_per_s": round(cast_vps, 2),
            "raycast_vs_cast_rays": round(raycast_vps / cast_vps, 3),
            "raycast_build_s": round(t_build, 3),
            "scene_setup_s": round(t_scene, 3),
            "no_hit_fraction": round(sum(r.no_hit_pixels for r in ray_out) / (len(views) * args.width * args.height), 4),
        }
        if not args.no_filament:
            from ltrrie.stages.render.filament import FilamentBackend

            t0 = time.perf_counter()
            fil = FilamentBackend(loaded)
            try:
                fil.render(*views[0])
                t_fil = time.perf_counter() - t0
                rates, outs = timed({"filament": lambda K, T: fil.render(K, T)}, views, 1)
                fil_vps, fil_out = rates["filament"], outs["filament"]
                agree = [np.mean(np.abs(a.depth - b.depth)[(a.depth > 0) & (b.depth > 0)] < 0.02)
                         for a, b in zip(ray_out, fil_out)]
                result.update({
                    "filament_views_per_s": round(fil_vps, 2),
                    "raycast_vs_filament": round(raycast_vps / fil_vps, 2),
                    "filament_setup_s": round(t_fil, 3),
                    "depth_within_2cm_fraction": round(float(np.mean(agree)), 4),
                    # engines given up on (a first frame that never ended): each one's wait is in filament's time
                    "filament_restarts": fil.restarts,
                })
            except Exception as e:  # pragma: no cover - no Vulkan/EGL driver
                result["filament_error"] = f"{type(e).__name__}: {e}"
            finally:
                fil.close()
        result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)
        return result
