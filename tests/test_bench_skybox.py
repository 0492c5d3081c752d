"""``ltrrie bench skybox`` runs and prints one JSON object: the kernel against the plain-numpy formula."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_bench_skybox_prints_one_json_object():
    out = subprocess.run([sys.executable, "-m", "ltrrie", "bench", "skybox", "--panoramas", "1", "--face-size", "128",
                          "--repeat", "1", "--json"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout)
    assert (r["panoramas"], r["face_size"], r["views"]) == (1, 128, 36)
    assert r["kernel_views_per_s"] > 0 and r["numpy_views_per_s"] > 0 and r["kernel_vs_numpy"] > 1
    assert r["max_abs_diff"] <= 2 and r["within_2_fraction"] >= 0.999
    assert r["backend_views_per_s"] > 0 and r["backend_instances"] is True
