import json
import subprocess
import sys
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parent.parent


def test_bench_scene_prints_one_json_object(tmp_path):
    out = subprocess.run([sys.executable, "-m", "ltrrie", "bench", "scene", "--size", "small", "--per-floor", "2",
                          "--width", "160", "--height", "120", "--compare", "filament", "--out", str(tmp_path),
                          "--json"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)  # stdout is exactly the JSON (native libraries' prints go to stderr)
    # the untimed warm-up build ran first (the small home, the timed build's camera), in a folder of its own
    warm = json.loads((tmp_path / "warmup" / "report.json").read_text())["per_environment"]
    assert [e["status"] for e in warm] == ["ok"] and r["warmup_seconds"] > 0
    warm_cam = json.loads(next((tmp_path / "warmup" / "scenes").glob("*/camera.json")).read_text())
    assert (warm_cam["width"], warm_cam["height"]) == (160, 120)
    assert r["views"] > 0 and r["views"] % 3 == 0
    assert set(r["seconds_per_stage"]) == {"scan", "viewpoints", "render", "detect", "filter", "pair"}
    assert r["seconds_total"] >= sum(r["seconds_per_stage"].values()) * 0.99
    assert r["views_per_s"] > 0 and r["peak_rss_mb"] > 0 and r["filament_render_seconds"] > 0
    assert r["render_speedup_vs_filament"] > 0
    # the renderer alone on the same home in the same run, and the build's share of its speed
    assert 0 < r["render_alone_views"] <= min(24, r["views"]) and r["render_alone_views_per_s"] > 0
    assert r["vs_render_alone"] == round(r["views_per_s"] / r["render_alone_views_per_s"], 3)
    assert r["render_stage_views_per_s"] >= r["views_per_s"] > 0
    assert r["render_stage_vs_render_alone"] >= r["vs_render_alone"]
    assert r["render_alone_every_view_per_s"] > 0
    # where the render stage's seconds went: load, set-up, the renderer's calls, the write turns (and the sync after)
    rp = r["render_stage_parts"]
    assert set(rp) == {"load", "setup", "renderer", "write_turns"}
    assert rp["renderer"] > 0 and rp["write_turns"] > 0 and rp["setup"] > 0
    assert sum(rp.values()) <= r["seconds_per_stage"]["render"] + 0.005
    assert r["vs_render_alone_every_view"] == round(r["views_per_s"] / r["render_alone_every_view_per_s"], 3)
    # where the cores went: each stage's CPU seconds and busy cores, the idle core-seconds, the CPU beyond the
    # renderer's own on the same views, and the ratio had no core idled (the same CPU seconds packed onto the cores)
    wall, cpu, cores = r["seconds_per_stage"], r["cpu_seconds_per_stage"], r["cores"]
    assert set(cpu) == set(wall) and cores >= 1 and cpu["render"] > 0
    assert r["cores_busy_per_stage"] == {k: round(cpu[k] / max(wall[k], 1e-9), 2) for k in wall}
    assert abs(r["idle_core_seconds"] - (cores * sum(wall.values()) - sum(cpu.values()))) < 0.002
    assert abs(r["core_use"] - sum(cpu.values()) / (cores * sum(wall.values()))) < 0.001 and 0 < r["core_use"] <= 1.02
    assert r["render_alone_every_view_cpu_seconds"] > 0
    assert abs(r["cpu_seconds_beyond_renderer"]
               - (sum(cpu.values()) - r["render_alone_every_view_cpu_seconds"])) < 0.002
    assert abs(r["vs_render_alone_if_no_core_idled"] - r["vs_render_alone"] / r["core_use"]) < 0.003
    assert r["vs_render_alone_if_no_core_idled"] >= r["vs_render_alone"]
    # an environment's fixed cost: the stages and set-up before its first view
    parts = r["fixed_seconds_parts"]
    assert set(parts) == {"scan", "viewpoints", "render_load", "render_setup"}
    assert parts["scan"] == r["seconds_per_stage"]["scan"] and parts["viewpoints"] == r["seconds_per_stage"]["viewpoints"]
    assert 0 < r["fixed_seconds"] == round(sum(parts.values()), 3) < r["seconds_total"]
    # the view files' encoder against OpenCV's (libpng's adaptive filter, and the same fixed filters where OpenCV has
    # them), on the same views (pixels checked equal)
    enc = r["encode"]
    assert enc["views"] == min(24, r["views"]) and enc["ours_ms_per_view"] > 0 and enc["adaptive_filter_ms_per_view"] > 0
    others = ["adaptive_filter"] + (["opencv_same_filter"] if hasattr(cv2, "IMWRITE_PNG_FILTER") else [])
    for other in others:
        assert enc[f"speedup_vs_{other}"] == round(enc[f"{other}_ms_per_view"] / enc["ours_ms_per_view"], 2)
        assert enc[f"{other}_kib_per_view"] > 0


def test_bench_render_prints_both_backends_and_the_ceiling():
    out = subprocess.run([sys.executable, "-m", "ltrrie", "bench", "render", "--size", "small", "--views", "3",
                          "--repeat", "1", "--width", "160", "--height", "120", "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    assert "filament_error" not in r, r.get("filament_error")
    assert (r["width"], r["height"], r["views"]) == (160, 120, 3) and r["triangles"] > 1000
    for k in ("raycast_views_per_s", "filament_views_per_s", "cast_rays_views_per_s", "peak_rss_mb"):
        assert r[k] > 0, k
    ratio = r["raycast_views_per_s"] / r["filament_views_per_s"]  # both already rounded to 0.01
    assert abs(r["raycast_vs_filament"] - ratio) < 0.01 * ratio
    assert r["depth_within_2cm_fraction"] > 0.95  # the two renderers see the same home


def test_bench_scene_homes_reports_the_builds_throughput():
    """--homes N: N homes in one build with its default workers; views over the build's wall time against the
    renderer alone on the first home."""
    out = subprocess.run([sys.executable, "-m", "ltrrie", "bench", "scene", "--size", "small", "--per-floor", "2",
                          "--width", "160", "--height", "120", "--homes", "2", "--alone-views", "3", "--no-warmup",
                          "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    assert r["homes"] == 2 and r["views"] >= 2 * 6 and r["views"] % 3 == 0 and r["warmup_seconds"] is None
    assert r["workers"] >= 1 and r["seconds_wall"] > 0
    assert r["views_per_s"] == round(r["views"] / r["seconds_wall"], 2)
    assert set(r["seconds_per_stage_summed"]) == {"scan", "viewpoints", "render", "detect", "filter", "pair"}
    assert r["render_alone_views"] == 3 and r["render_alone_views_per_s"] > 0
    assert r["vs_render_alone"] == round(r["views_per_s"] / r["render_alone_views_per_s"], 3)


def test_bench_scene_runs_reports_every_pair_and_the_median():
    """--runs N (one home): N builds, each with the renderer alone timed after it; every pair's ratio and their
    median, min and max. With several homes it is refused."""
    cmd = [sys.executable, "-m", "ltrrie", "bench", "scene", "--size", "small", "--per-floor", "2", "--width", "160",
           "--height", "120", "--compare", "none", "--alone-views", "3", "--alone-repeat", "1", "--no-warmup",
           "--json"]
    out = subprocess.run(cmd + ["--runs", "2"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    runs = r["vs_render_alone_runs"]
    assert runs["runs"] == 2 and len(runs["pairs"]) == 2
    first = runs["pairs"][0]
    assert first["vs_render_alone"] == r["vs_render_alone"] and first["views_per_s"] == r["views_per_s"]
    ratios = sorted(p["vs_render_alone"] for p in runs["pairs"])
    for p in runs["pairs"]:
        assert p["vs_render_alone"] == round(p["views_per_s"] / p["render_alone_views_per_s"], 3)
        assert set(p["seconds_per_stage"]) == {"scan", "viewpoints", "render", "detect", "filter", "pair"}
        assert set(p["cpu_seconds_per_stage"]) == set(p["seconds_per_stage"])
        assert abs(p["vs_render_alone_if_no_core_idled"] - p["vs_render_alone"] / p["core_use"]) < 0.003
    assert (runs["min"], runs["max"]) == (ratios[0], ratios[-1])
    assert runs["median"] == round((ratios[0] + ratios[1]) / 2, 3)
    assert runs["median_if_no_core_idled"] == round(sum(p["vs_render_alone_if_no_core_idled"]
                                                        for p in runs["pairs"]) / 2, 3)
    refused = subprocess.run(cmd + ["--runs", "2", "--homes", "2"], cwd=ROOT, capture_output=True, text=True,
                             timeout=120)
    assert refused.returncode != 0 and "--runs is for one home" in refused.stderr
