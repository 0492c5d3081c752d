"""``ltrrie bench scene``: one demo home through the whole build (scan -> ... -> pair) with the raycast renderer,
and the same home with the filament renderer (the alternative a user would otherwise pick) in the same run.

Beside the build, in the same run, the raycast renderer alone on the same home, measured as ``ltrrie bench render``
measures it (in memory, no files; ``--alone-views`` of the build's views spread over all of them, one untimed pass,
the best of ``--alone-repeat`` timed passes): ``vs_render_alone`` is the build's end-to-end views/s (the views over
the sum of the stage seconds, scan to pair) over the renderer's, ``render_stage_vs_render_alone`` the same for the
render stage (encoding and writing the files, the scene load and the backend's set-up included). The best pass over
a few views again and again runs warmer than one pass over all of them, as the build makes: the renderer alone on
each of the build's views once is ``render_alone_every_view_per_s``, the build's share of it
``vs_render_alone_every_view``. An untimed warm-up build of the small demo home runs first (``--no-warmup`` leaves it
out), so that no timed build includes numba compiling the kernels of a fresh install."""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

HELP = "one demo home through the whole build; JSON with views, seconds per stage, views/s, peak RSS"


def add_arguments(p) -> None:
    from ltrrie.core.camera import DEFAULT

    p.add_argument("--size", choices=["small", "large"], default="large")
    p.add_argument("--per-floor", type=int, default=60, help="viewpoints per floor (x3 views each)")
    p.add_argument("--width", type=int, default=DEFAULT.width, help="the camera's (default %(default)s)")
    p.add_argument("--height", type=int, default=DEFAULT.height, help="the camera's (default %(default)s)")
    p.add_argument("--compare", choices=["filament", "none"], default="filament",
                   help="also run the build with this render backend on the same home")
    p.add_argument("--homes", type=int, default=1, help="demo homes built in the one run (default %(default)s); "
                   "more than one: the build's throughput instead, with its default workers (all the views over the "
                   "build's wall time; no --compare)")
    p.add_argument("--workers", type=int, default=None, help="build workers (default: 1 for one home, else the "
                   "build's default, one per core)")
    p.add_argument("--alone-views", type=int, default=24, help="views of the renderer-alone measurement (default "
                   "%(default)s, as bench render)")
    p.add_argument("--alone-repeat", type=int, default=3, help="its timed passes, the best reported (default "
                   "%(default)s)")
    p.add_argument("--runs", type=int, default=1, help="one home: build it and time the renderer alone this many "
                   "times, one after the other (default %(default)s); more than one adds the ratio's median, min and "
                   "max over the pairs (`vs_render_alone_runs`), for shared machines whose speed drifts between runs")
    p.add_argument("--no-warmup", action="store_true", help="leave out the untimed warm-up build (the small demo "
                   "home, 2 viewpoints a floor) that runs first, so that the timed builds do not include numba "
                   "compiling the kernels a fresh install has not cached yet (about 27 s on 2 cores, once per install)")
    p.add_argument("--out", help="keep the build folders here (default: a temporary folder)")


def _one(cfg_overrides: list[str], out: Path, workers: int | None, homes: int = 1) -> dict:
    from ltrrie.run.config import BuildConfig
    from ltrrie.run.config import apply_overrides
    from ltrrie.run.runner import run_build
    from ltrrie.run.sources import ensure_demo

    data = apply_overrides({"seed": 0, "demo": {"hm3d": homes, "mp3d": 0}}, cfg_overrides)
    cfg = BuildConfig.model_validate(data)
    t_gen = time.time()
    ensure_demo(cfg, out.resolve(), log=lambda *a, **k: None)  # generated before the timed build
    t0 = time.time()
    rr = run_build(cfg, out, workers=workers or (1 if homes == 1 else None), log=lambda *a, **k: None,
                   preview=False)
    build_wall = time.time() - t0
    envs = [r for r in rr.results if r.get("status") == "ok"]
    if len(envs) < homes:
        raise RuntimeError(f"bench build failed: {json.dumps(rr.failed)[:500]}")
    env = envs[0]
    if homes > 1:  # the build's throughput over all its homes: views over the build's wall time
        views_all = sum(int(e["counts"].get("views", 0)) for e in envs)
        wall = round(build_wall, 3)  # views_per_s from the seconds reported, so that the two printed agree
        return {"homes": homes, "views": views_all, "seconds_wall": wall,
                "views_per_s": round(views_all / max(wall, 1e-9), 2),
                "workers": (json.loads((out / "report.json").read_text()).get("workers")),
                "seconds_per_stage_summed": {k: round(sum(e.get("stage_seconds", {}).get(k, 0.0) for e in envs), 3)
                                             for k in env.get("stage_seconds", {})},
                "peak_rss_mb_per_worker": max(e.get("peak_rss_mb") or 0 for e in envs), "env_id": env["env_id"]}
    total = time.time() - t_gen
    stage_s = env.get("stage_seconds", {})
    views = int(env["counts"].get("views", 0))
    work = sum(stage_s.values())
    cores = int(json.loads((out / "report.json").read_text()).get("threads_per_worker") or 1)
    render = (env.get("stage_info") or {}).get("render") or {}
    before_views = {"scan": stage_s.get("scan", 0.0), "viewpoints": stage_s.get("viewpoints", 0.0),
                    "render_load": render.get("load_s", 0.0), "render_setup": render.get("setup_s", 0.0)}
    return {"views": views, "triangles": env["counts"].get("triangles"),
            # an environment's fixed cost: what runs before its first view is rendered
            "fixed_seconds": round(sum(before_views.values()), 3),
            "fixed_seconds_parts": {k: round(v, 3) for k, v in before_views.items()},
            "seconds_total": round(env.get("seconds", work), 3),  # scan -> pair of the home (worker wall time)
            "seconds_wall_with_generation": round(total, 3),  # + generating the demo home, planning, report
            "seconds_per_stage": stage_s,
            "views_per_s": round(views / max(work, 1e-9), 2), "peak_rss_mb": env.get("peak_rss_mb"),
            "render_stage_parts": _render_parts(render),
            **_core_use(stage_s, env.get("stage_cpu_seconds") or {}, cores),
            "pairs": env["counts"].get("pairs")}


def _core_use(wall: dict, cpu: dict, cores: int) -> dict:
    """Where the stages' core-seconds went: each stage's CPU seconds (the worker process, all its threads) and the
    cores it kept busy (CPU over wall seconds), the core-seconds left idle over all the stages (``cores`` x their
    wall seconds - their CPU seconds) and the share of the core-seconds used (``core_use``)."""
    total_cpu, total_wall = sum(cpu.values()), sum(wall.values())
    use = total_cpu / max(cores * total_wall, 1e-9)
    return {"cores": cores, "cpu_seconds_per_stage": cpu,
            "cores_busy_per_stage": {k: round(cpu[k] / max(wall[k], 1e-9), 2) for k in wall if k in cpu},
            "idle_core_seconds": round(cores * total_wall - total_cpu, 3), "core_use": round(use, 3)}


def _render_parts(render: dict) -> dict:
    """Where the render stage's seconds went: the scene's load, the backend's set-up (with the views' planning),
    the renderer's calls and the write turns (encoding and writing the files); the stage's seconds beyond them are
    the files made durable and views.jsonl."""
    parts = {"load": render.get("load_s", 0.0), "setup": render.get("setup_s", 0.0),
             "renderer": round(render.get("render_s", 0.0) - render.get("write_s", 0.0), 3),
             "write_turns": render.get("write_s", 0.0)}
    return {k: round(float(v), 3) for k, v in parts.items()}


def _render_only(build: Path, env_id: str, backend: str, out: Path) -> dict:
    """The render stage alone with another backend on the same scene, viewpoints and camera."""
    import shutil

    from ltrrie.core import layout
    from ltrrie.stages.render.stage import RenderOptions, render_env

    src, dst = layout.env_dir(build, env_id), layout.env_dir(out, env_id)
    dst.mkdir(parents=True, exist_ok=True)
    for name in (layout.SCENE_JSON, layout.VIEWPOINTS, layout.CAMERA):
        shutil.copy2(src / name, dst / name)
    t0 = time.time()
    counts = render_env(out, env_id, RenderOptions(backend=backend), 0)
    return {"render_seconds": round(time.time() - t0, 3), "counts": counts}


def _render_alone(build: Path, env_id: str, n_views: int, repeat: int) -> dict:
    """The raycast renderer alone on ``n_views`` of the build's views (evenly spread), as bench render times it."""
    import numpy as np

    from ltrrie.bench.render import timed
    from ltrrie.core import layout
    from ltrrie.core.io import read_json, read_jsonl
    from ltrrie.core.records import Scene, View
    from ltrrie.run.worker import cpu_seconds
    from ltrrie.sources import load_scene
    from ltrrie.stages.render.raycast import RaycastBackend

    env = layout.env_dir(build, env_id)
    records = read_jsonl(env / layout.VIEWS, View)
    pick = np.unique(np.linspace(0, len(records) - 1, max(1, min(n_views, len(records)))).round().astype(int))
    views = [(records[k].intrinsics.model_dump(), np.asarray(records[k].camera_to_world)) for k in pick]
    backend = RaycastBackend(load_scene(read_json(env / layout.SCENE_JSON, Scene)))
    every = [(r.intrinsics.model_dump(), np.asarray(r.camera_to_world)) for r in records]
    try:
        rates, _ = timed({"raycast": lambda K, T: backend.render(K, T)}, views, repeat)
        t0, c0 = time.perf_counter(), cpu_seconds()
        for K, T in every:  # each of the build's views once, as the render stage sees them
            backend.render(K, T)
        every_s, every_cpu = time.perf_counter() - t0, cpu_seconds() - c0
    finally:
        backend.close()
    return {"views": len(views), "views_per_s": round(rates["raycast"], 2),
            "every_view_per_s": round(len(every) / max(every_s, 1e-9), 2), "every_view_cpu_seconds": round(every_cpu, 3)}


def _encode(build: Path, env_id: str, n_views: int) -> dict:
    """The view files' encoding on ``n_views`` of the build's views: the toolkit's encoder (:mod:`ltrrie.core.png`:
    one fixed PNG filter per kind of image, compiled, zlib-ng's deflate) against ``cv2.imencode`` with libpng's
    adaptive filter at the same zlib level (what ``cv2.imwrite`` does by default) and with the same fixed filters and
    RLE strategy (``opencv_same_filter``, OpenCV >= 4.10), ms per view and bytes per view, in one run; the decoded
    pixels are checked to be the same."""
    import cv2
    import numpy as np

    from ltrrie.core import layout
    from ltrrie.core.io import read_jsonl
    from ltrrie.core.records import View
    from ltrrie.core.png import encode_png
    from ltrrie.core.views import DEPTH_PNG, IDS_PNG, encode_jpeg, read_rgb

    env = layout.env_dir(build, env_id)
    records = read_jsonl(env / layout.VIEWS, View)
    pick = np.unique(np.linspace(0, len(records) - 1, max(1, min(n_views, len(records)))).round().astype(int))
    arrays = [(read_rgb(env / records[k].image), cv2.imread(str(env / records[k].depth), cv2.IMREAD_UNCHANGED),
               cv2.imread(str(env / records[k].instances), cv2.IMREAD_UNCHANGED)) for k in pick
              if records[k].depth and records[k].instances]
    if not arrays:
        return {}

    def ours(rgb, depth, ids):
        return [encode_jpeg(rgb), encode_png(depth, DEPTH_PNG), encode_png(ids, IDS_PNG)]

    level = [cv2.IMWRITE_PNG_COMPRESSION, 1]

    def adaptive(rgb, depth, ids):
        return [encode_jpeg(rgb), cv2.imencode(".png", depth, level)[1].tobytes(),
                cv2.imencode(".png", ids, level)[1].tobytes()]

    def same_filter(rgb, depth, ids):
        return [encode_jpeg(rgb)] + [cv2.imencode(".png", img, level + [
            cv2.IMWRITE_PNG_FILTER, flt, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE])[1].tobytes()
            for img, flt in ((depth, cv2.IMWRITE_PNG_FILTER_PAETH), (ids, cv2.IMWRITE_PNG_FILTER_UP))]

    out: dict = {"views": len(arrays)}
    coders = [("ours", ours), ("adaptive_filter", adaptive)]
    if hasattr(cv2, "IMWRITE_PNG_FILTER"):
        coders.append(("opencv_same_filter", same_filter))
    for name, fn in coders:
        best, size = float("inf"), 0
        for _ in range(3):
            t0 = time.perf_counter()
            files = [fn(*a) for a in arrays]
            best = min(best, time.perf_counter() - t0)
            size = sum(len(b) for f in files for b in f)
        for (rgb, depth, ids), f in zip(arrays, files):
            for arr, data in ((depth, f[1]), (ids, f[2])):
                if not np.array_equal(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED), arr):
                    raise RuntimeError(f"bench encode: {name} changed the pixels")
        out[f"{name}_ms_per_view"] = round(1000 * best / len(arrays), 2)
        out[f"{name}_kib_per_view"] = round(size / 1024 / len(arrays), 1)
    for name, _ in coders[1:]:
        out[f"speedup_vs_{name}"] = round(out[f"{name}_ms_per_view"] / max(out["ours_ms_per_view"], 1e-9), 2)
    return out


def run(args) -> dict:
    base = [f"demo.size={args.size}", f"viewpoints.per_floor={args.per_floor}", f"camera.width={args.width}",
            f"camera.height={args.height}"]
    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-scene-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        if args.homes < 1:
            raise SystemExit("bench scene: --homes must be at least 1")
        if args.runs < 1:
            raise SystemExit("bench scene: --runs must be at least 1")
        if args.homes > 1 and args.runs > 1:
            raise SystemExit("bench scene: --runs is for one home (--homes 1)")
        warmup = None if args.no_warmup else _warmup(args, root / "warmup")
        if args.homes > 1:
            return {**_many(args, base, root), "warmup_seconds": warmup}
        result = _one(base + ["render.backend=raycast"], root / "raycast", args.workers)
        result.update({"size": args.size, "width": args.width, "height": args.height, "backend": "raycast",
                       "warmup_seconds": warmup})
        env_id = json.loads((root / "raycast" / "report.json").read_text())["per_environment"][0]["env_id"]
        alone = _render_alone(root / "raycast", env_id, args.alone_views, args.alone_repeat)
        if args.runs > 1:
            result["vs_render_alone_runs"] = _runs(args, base, root, result, alone)
        result["encode"] = _encode(root / "raycast", env_id, args.alone_views)
        render_s = result["seconds_per_stage"].get("render", 0.0)
        result.update(_against_alone(result["views_per_s"], alone))
        result.update(_beyond_renderer(result, alone))
        result.update({
            "render_stage_views_per_s": round(result["views"] / max(render_s, 1e-9), 2),
            "render_stage_vs_render_alone": round(result["views"] / max(render_s, 1e-9)
                                                  / max(alone["views_per_s"], 1e-9), 3)})
        if args.compare != "none":
            # The semantic detector needs instance ids, which filament does not render: compare the render stage
            # on the same scene and viewpoints, and what the whole build would take with it.
            other = _render_only(root / "raycast", env_id, args.compare, root / args.compare)
            ours = result["seconds_per_stage"]["render"]
            result[f"{args.compare}_render_seconds"] = other["render_seconds"]
            result[f"render_speedup_vs_{args.compare}"] = round(other["render_seconds"] / max(ours, 1e-9), 2)
            result[f"seconds_total_with_{args.compare}_render"] = round(
                result["seconds_total"] - ours + other["render_seconds"], 3)
    return result


def _warmup(args, out: Path) -> float:
    """The untimed warm-up: the small demo home through the whole build with the timed builds' camera, 2 viewpoints a
    floor, in a worker as theirs. A fresh install's first build compiles the numba kernels it has not cached on disk
    yet (27 s on 2 cores; with them cached the warm-up takes about 5 s, most of it generating the home and starting
    the worker); the timed builds then load them from that cache, as every build after a user's first does. Returns
    its wall seconds."""
    t0 = time.time()
    _one(["demo.size=small", "viewpoints.per_floor=2", f"camera.width={args.width}", f"camera.height={args.height}",
          "render.backend=raycast"], out, args.workers)
    return round(time.time() - t0, 3)


def _runs(args, base: list[str], root: Path, first: dict, first_alone: dict) -> dict:
    """``--runs N``: the first pair (build, renderer alone) and N - 1 more, each build in a folder of its own: every
    pair's ``vs_render_alone`` and their median, min and max."""
    import statistics

    pairs = [_pair(first, first_alone)]
    for i in range(1, args.runs):
        out = root / f"raycast-run{i + 1}"
        r = _one(base + ["render.backend=raycast"], out, args.workers)
        env_id = json.loads((out / "report.json").read_text())["per_environment"][0]["env_id"]
        pairs.append(_pair(r, _render_alone(out, env_id, args.alone_views, args.alone_repeat)))
    ratios = [p["vs_render_alone"] for p in pairs]
    return {"runs": len(pairs), "median": round(statistics.median(ratios), 3), "min": min(ratios),
            "max": max(ratios),
            "median_if_no_core_idled": round(statistics.median(p["vs_render_alone_if_no_core_idled"]
                                                               for p in pairs), 3), "pairs": pairs}


def _pair(build: dict, alone: dict) -> dict:
    ratio = _against_alone(build["views_per_s"], alone)["vs_render_alone"]
    beyond = _beyond_renderer({**build, "vs_render_alone": ratio}, alone)
    return {"views_per_s": build["views_per_s"], "render_alone_views_per_s": alone["views_per_s"],
            "vs_render_alone": ratio, "seconds_per_stage": build["seconds_per_stage"],
            "cpu_seconds_per_stage": build["cpu_seconds_per_stage"], "core_use": build["core_use"],
            "cpu_seconds_beyond_renderer": beyond["cpu_seconds_beyond_renderer"],
            "vs_render_alone_if_no_core_idled": beyond["vs_render_alone_if_no_core_idled"]}


def _many(args, base: list[str], root: Path) -> dict:
    """``--homes N``: N demo homes in one build with its default workers (one per core, the cores shared out), as a
    dataset is built; the throughput (views over the build's wall time) against the renderer alone (one process,
    every core) on the first home, as ``bench render`` times it."""
    result = _one(base + ["render.backend=raycast"], root / "raycast", args.workers, homes=args.homes)
    alone = _render_alone(root / "raycast", result.pop("env_id"), args.alone_views, args.alone_repeat)
    result.update({"size": args.size, "width": args.width, "height": args.height, "backend": "raycast"})
    result.update(_against_alone(result["views_per_s"], alone))
    return result


def _beyond_renderer(build: dict, alone: dict) -> dict:
    """What keeps one home's build under the renderer's speed, in two parts: the CPU seconds its stages spend beyond
    the renderer's own work on the same views (the renderer alone on each of them once, in this process) and the
    core-seconds they leave idle (``idle_core_seconds``); and the build's share of the renderer's speed had its
    stages kept every core busy (the same CPU seconds, no idle core: ``vs_render_alone / core_use``), this design's
    ceiling on this machine in this minute."""
    return {"render_alone_every_view_cpu_seconds": alone["every_view_cpu_seconds"],
            "cpu_seconds_beyond_renderer": round(sum(build["cpu_seconds_per_stage"].values())
                                                 - alone["every_view_cpu_seconds"], 3),
            "vs_render_alone_if_no_core_idled": round(build["vs_render_alone"] / max(build["core_use"], 1e-9), 3)}


def _against_alone(views_per_s: float, alone: dict) -> dict:
    """The renderer alone's figures and the build's share of its views/s (best pass, and every view once)."""
    return {"render_alone_views_per_s": alone["views_per_s"], "render_alone_views": alone["views"],
            "vs_render_alone": round(views_per_s / max(alone["views_per_s"], 1e-9), 3),
            "render_alone_every_view_per_s": alone["every_view_per_s"],
            "vs_render_alone_every_view": round(views_per_s / max(alone["every_view_per_s"], 1e-9), 3)}
