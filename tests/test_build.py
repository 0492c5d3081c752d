"""The build runner end to end on real demo homes: resume, partial reruns, worker-count independence, a bad scene,
a real SIGKILL, and Ray. Nothing is mocked: demo homes in the real HM3D/MP3D formats, the real stages."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ltrrie.cli import main

ROOT = Path(__file__).resolve().parent.parent
# Small and fast: few viewpoints per floor, small images.
FAST = ["viewpoints.per_floor=3", "camera.width=320", "camera.height=240", "demo.hm3d=1", "demo.mp3d=1"]


def build(out, *extra, workers=1):
    args = ["build", str(ROOT / "pipelines/demo.yaml"), "--out", str(out), "--quiet", "--workers", str(workers)]
    for s in FAST + list(extra):
        args += ["--set", s]
    return main(args)


def markers(out):
    return {p.parent.name: json.loads(p.read_text()) for p in (Path(out) / "scenes").glob("*/.ltrrie-done.json")}


@pytest.fixture(scope="module")
def clean_build(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    assert build(out) == 0
    return out


def test_build_leaves_pairs_report_and_markers(clean_build):
    out = clean_build
    pairs = [json.loads(line) for line in (out / "pairs.jsonl").read_text().splitlines()]
    assert pairs, "the demo build must produce pairs"
    envs = {p["env_id"] for p in pairs}
    assert any(e.startswith("hm3d-") for e in envs) and any(e.startswith("mp3d-") for e in envs)
    for p in pairs:
        assert (out / p["target"]["image"]).exists() and (out / p["receptacle"]["image"]).exists()
    report = json.loads((out / "report.json").read_text())
    assert report["environments"]["failed"] == 0
    for env in report["per_environment"]:
        assert env["counts"]["views"] > 0 and env["peak_rss_mb"] > 0 and "render" in env["stage_seconds"]
    assert "<table" in (out / "report.html").read_text()
    m = markers(out)
    assert set(m) == {e["env_id"] for e in report["per_environment"]}
    assert all(v["config_hash"] and v["code_version"] and "seed" in v for v in m.values())
    assert not (out / ".work").exists()


def test_rerun_skips_and_config_change_reruns_only_affected_stages(clean_build, tmp_path):
    out = tmp_path / "b"
    shutil.copytree(clean_build, out)
    before = (out / "pairs.jsonl").read_bytes()
    assert build(out) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["environments"]["skipped_up_to_date"] == report["environments"]["total"]
    assert (out / "pairs.jsonl").read_bytes() == before
    assert build(out, "pair.per_env=2") == 0
    for marker in markers(out).values():
        assert marker["reused_stages"] == ["viewpoints", "render", "detect", "filter"]
    for env in json.loads((out / "report.json").read_text())["per_environment"]:
        assert set(env["stage_seconds"]) == {"pair"}


def test_a_camera_change_reruns_viewpoints_and_everything_after(clean_build, tmp_path):
    out = tmp_path / "cam"
    shutil.copytree(clean_build, out)
    assert build(out, "camera.hfov_deg=90") == 0
    for env_id, marker in markers(out).items():
        assert marker["reused_stages"] == []  # viewpoints onwards ran again (the scan's output was kept)
        env = out / "scenes" / env_id
        assert json.loads((env / "camera.json").read_text())["hfov_deg"] == 90.0
        views = [json.loads(line) for line in (env / "views.jsonl").read_text().splitlines()]
        assert views and all(abs(v["intrinsics"]["fx"] - 160.0) < 1e-9 for v in views)  # 320 / 2 / tan(45 deg)
    for env in json.loads((out / "report.json").read_text())["per_environment"]:
        assert set(env["stage_seconds"]) == {"viewpoints", "render", "detect", "filter", "pair"}


def test_same_result_with_one_and_two_workers(clean_build, tmp_path):
    out = tmp_path / "two"
    assert build(out, workers=2) == 0
    assert (out / "pairs.jsonl").read_bytes() == (clean_build / "pairs.jsonl").read_bytes()


def test_bad_scene_is_reported_and_run_goes_on(clean_build, tmp_path):
    out = tmp_path / "bad"
    shutil.copytree(clean_build / "raw", out / "raw")
    glb = sorted((out / "raw").rglob("*.semantic.glb"))[0]
    victim = glb.with_name(glb.name.replace(".semantic.glb", ".glb"))
    victim.write_bytes(victim.read_bytes()[:200])  # truncated
    # keep the demo marker so the runner does not regenerate the (now damaged) demo homes
    assert build(out) == 1
    report = json.loads((out / "report.json").read_text())
    failed = [e for e in report["per_environment"] if e["status"] == "error"]
    assert len(failed) == 1 and victim.name in failed[0]["error"]
    assert report["environments"]["ok"] == report["environments"]["total"] - 1
    assert (out / "pairs.jsonl").read_text().strip()


def test_kill_and_resume_equals_clean_run(clean_build, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "ltrrie", "build", str(ROOT / "pipelines/demo.yaml"), "--out", str(out), "--quiet",
           "--workers", "1"]
    for s in FAST:
        cmd += ["--set", s]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / "scenes").glob("*/.ltrrie-done.json")):
        time.sleep(0.05)
    time.sleep(0.3)  # into the second environment
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "pairs.jsonl").exists() or (out / "pairs.jsonl").read_bytes() != b"partial"
    assert build(out) == 0
    assert (out / "pairs.jsonl").read_bytes() == (clean_build / "pairs.jsonl").read_bytes()
    for env in (clean_build / "scenes").iterdir():
        a = sorted(p.relative_to(env).as_posix() for p in env.rglob("*") if p.is_file() and p.name != ".ltrrie-done.json")
        b_env = out / "scenes" / env.name
        b = sorted(p.relative_to(b_env).as_posix() for p in b_env.rglob("*") if p.is_file() and p.name != ".ltrrie-done.json")
        assert a == b


def test_ray_executor_gives_the_same_pairs(clean_build, tmp_path):
    import ray  # noqa: F401  (the ray extra is installed by `make test`)
    out = tmp_path / "ray"
    os.environ.setdefault("RAY_DISABLE_USAGE_STATS", "1")
    args = ["--executor", "ray"]
    assert main(["build", str(ROOT / "pipelines/demo.yaml"), "--out", str(out), "--quiet", "--workers", "2", *args,
                 *sum((["--set", s] for s in FAST), [])]) == 0
    assert (out / "pairs.jsonl").read_bytes() == (clean_build / "pairs.jsonl").read_bytes()
