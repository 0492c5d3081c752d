import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_bench_scene_prints_one_json_object():
    out = subprocess.run([sys.executable, "-m", "ltrrie", "bench", "scene", "--size", "small", "--per-floor", "2",
                          "--width", "160", "--height", "120", "--compare", "filament", "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)  # stdout is exactly the JSON (native libraries' prints go to stderr)
    assert r["views"] > 0 and r["views"] % 3 == 0
    assert set(r["seconds_per_stage"]) == {"scan", "viewpoints", "render", "detect", "filter", "pair"}
    assert r["seconds_total"] >= sum(r["seconds_per_stage"].values()) * 0.99
    assert r["views_per_s"] > 0 and r["peak_rss_mb"] > 0 and r["filament_render_seconds"] > 0
    assert r["render_speedup_vs_filament"] > 0
