"""The build runner end to end on real demo homes: resume, partial reruns, worker-count independence, a bad scene.
Nothing is mocked: demo homes in the real HM3D/MP3D formats, the real stages. (A real SIGKILL of the build:
test_build_resume.py, a file of its own so that the two run on two workers; Ray: test_build_ray.py; a killed worker
and a full disk: test_build_faults.py.)"""
import json
import shutil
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
        # each stage's CPU seconds beside its wall seconds (the worker process, all its threads)
        assert set(env["stage_cpu_seconds"]) == set(env["stage_seconds"])
        assert env["stage_cpu_seconds"]["render"] > 0
        assert all(cpu <= (report["threads_per_worker"] + 0.05) * env["stage_seconds"][k] + 0.02
                   for k, cpu in env["stage_cpu_seconds"].items())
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
