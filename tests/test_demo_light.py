"""`make demo` installs the package without extras (issue 23): the demo build must import none of them.

The demo runs with a `sitecustomize` on PYTHONPATH that makes importing any extra's top-level module an
ImportError, in the command's process and in every worker it starts (they inherit the environment). A demo that
starts to need torch, Ray, the web stack or the export libraries fails here, not on a newcomer's machine. (The
extras are installed in the test environment; the blocker stands in for their absence.)"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# top-level modules of the extras in pyproject.toml (web, ray, owlv2, export, dev) and of networkx, out of the base
EXTRA_MODULES = [
    "torch", "transformers", "ray", "fastapi", "uvicorn", "jinja2", "sqlalchemy", "alembic", "psycopg", "httpx",
    "aiohttp", "pyarrow", "webdataset", "datasets", "mlcroissant", "playwright", "schemathesis", "pytest", "ranx",
    "pycocotools", "networkx",
]

BLOCKER = f"""
import sys
_BLOCKED = set({EXTRA_MODULES!r})
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in _BLOCKED:
            raise ImportError(f"{{name}} is an extra's module: the demo must not import it")
        return None
sys.meta_path.insert(0, _Block())
"""


def test_pyproject_base_has_no_extra(tmp_path):
    import tomllib

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    names = {d.split(";")[0].split(">")[0].split("=")[0].split("<")[0].strip().lower() for d in deps}
    assert not names & {"torch", "transformers", "ray", "playwright", "networkx"}, names
    o3d = [d for d in deps if d.startswith("open3d")]
    assert any(d.startswith("open3d-cpu") and "x86_64" in d for d in o3d), o3d  # the CPU build on Linux x86_64
    assert any(d.startswith("open3d>=") and "!=" in d for d in o3d), o3d  # the default wheel elsewhere


def test_demo_imports_no_extra(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(BLOCKER)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    probe = subprocess.run([sys.executable, "-c", "import torch"], env=env, capture_output=True, text=True)
    assert probe.returncode != 0 and "extra's module" in probe.stderr  # the blocker works
    out = tmp_path / "demo-build"
    cmd = [str(Path(sys.executable).parent / "ltrrie"), "build", str(ROOT / "pipelines" / "demo.yaml"), "--out", str(out),
           "--quiet", "--workers", "2", "--set", "demo.hm3d=1", "--set", "demo.mp3d=1",
           "--set", "viewpoints.per_floor=2", "--set", "camera.width=320", "--set", "camera.height=240"]
    p = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert report["environments"]["ok"] == 2 and report["environments"]["failed"] == 0, report["environments"]
    assert (out / "report.html").stat().st_size > 0 and (out / "pairs.jsonl").exists()
