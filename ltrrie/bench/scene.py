"""``ltrrie bench scene``: one demo home through the whole build (scan -> ... -> pair) with the raycast renderer,
and the same home with the filament renderer (the alternative a user would otherwise pick) in the same run."""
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
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--out", help="keep the build folders here (default: a temporary folder)")


def _one(cfg_overrides: list[str], out: Path, workers: int) -> dict:
    from ltrrie.run.config import BuildConfig
    from ltrrie.run.config import apply_overrides
    from ltrrie.run.runner import run_build

    data = apply_overrides({"seed": 0, "demo": {"hm3d": 1, "mp3d": 0}}, cfg_overrides)
    cfg = BuildConfig.model_validate(data)
    t0 = time.time()
    rr = run_build(cfg, out, workers=workers, log=lambda *a, **k: None, preview=False)
    total = time.time() - t0
    envs = [r for r in rr.results if r.get("status") == "ok"]
    if not envs:
        raise RuntimeError(f"bench build failed: {json.dumps(rr.failed)[:500]}")
    env = envs[0]
    stage_s = env.get("stage_seconds", {})
    views = int(env["counts"].get("views", 0))
    work = sum(stage_s.values())
    return {"views": views, "triangles": env["counts"].get("triangles"),
            "seconds_total": round(env.get("seconds", work), 3),  # scan -> pair of the home (worker wall time)
            "seconds_wall_with_generation": round(total, 3),  # + generating the demo home, planning, report
            "seconds_per_stage": stage_s,
            "views_per_s": round(views / max(work, 1e-9), 2), "peak_rss_mb": env.get("peak_rss_mb"),
            "pairs": env["counts"].get("pairs")}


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


def run(args) -> dict:
    base = [f"demo.size={args.size}", f"viewpoints.per_floor={args.per_floor}", f"camera.width={args.width}",
            f"camera.height={args.height}"]
    with tempfile.TemporaryDirectory(prefix="ltrrie-bench-scene-") as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        result = _one(base + ["render.backend=raycast"], root / "raycast", args.workers)
        result.update({"size": args.size, "width": args.width, "height": args.height, "backend": "raycast"})
        if args.compare != "none":
            # The semantic detector needs instance ids, which filament does not render: compare the render stage
            # on the same scene and viewpoints, and what the whole build would take with it.
            env_id = json.loads((root / "raycast" / "report.json").read_text())["per_environment"][0]["env_id"]
            other = _render_only(root / "raycast", env_id, args.compare, root / args.compare)
            ours = result["seconds_per_stage"]["render"]
            result[f"{args.compare}_render_seconds"] = other["render_seconds"]
            result[f"render_speedup_vs_{args.compare}"] = round(other["render_seconds"] / max(ours, 1e-9), 2)
            result[f"seconds_total_with_{args.compare}_render"] = round(
                result["seconds_total"] - ours + other["render_seconds"], 3)
    return result
