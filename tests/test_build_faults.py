"""Faults a long build meets, injected into real builds with the local executor (issue 20): a full disk (BUILD on
a small tmpfs) and a worker killed by PID with SIGKILL in the middle of an environment, once or every time. Each
build that survives is compared with a clean build of the same homes (pairs.jsonl's bytes, every environment's
files, views.jsonl and pairs.jsonl). The same faults under Ray: tests/test_build_ray.py."""
import json
from pathlib import Path

import pytest

from fault_fixtures import Killer, Tmpfs, allocated, same_build
from ltrrie.cli import main

ROOT = Path(__file__).resolve().parent.parent
# three small homes (the disk test needs one that is not started), few viewpoints, small images
SMALL = ["viewpoints.per_floor=3", "camera.width=320", "camera.height=240", "demo.hm3d=2", "demo.mp3d=1"]


def build(out, *flags, workers=1):
    args = ["build", str(ROOT / "pipelines/demo.yaml"), "--out", str(out), "--quiet", "--workers", str(workers),
            *flags]
    for s in SMALL:
        args += ["--set", s]
    return main(args)


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    assert build(out, workers=2) == 0
    return out


def envs_of(build_dir):
    return sorted(p.name for p in (build_dir / "scenes").iterdir())


def test_a_full_disk_names_the_folder_stops_and_resumes_to_a_clean_build(clean, tmp_path, capsys):
    first, second, third = envs_of(clean)
    # room for the demo homes, the first environment and half the second
    disk = Tmpfs(tmp_path / "disk", allocated(clean / "raw") + allocated(clean / "scenes" / first)
                 + allocated(clean / "scenes" / second) // 2)
    try:
        out = disk.path / "b"
        assert build(out) == 1
        err = capsys.readouterr().err
        assert "Traceback" not in err
        assert f"warning: {out}: this build writes about " in err and "its disk has free" in err
        lines = {line.split(":")[0]: line for line in err.splitlines()}
        assert f"{out / 'scenes' / second}" in lines[second] and " disk full (" in lines[second], err
        assert lines[second].endswith(" free)")
        assert lines[third].startswith(f"{third}: error in not started: {out}") and "disk full (" in \
            lines[third], err
        assert "run the same command again" in lines["disk full"]
        report = json.loads((out / "report.json").read_text())
        status = {e["env_id"]: e["status"] for e in report["per_environment"]}
        assert status == {first: "ok", second: "error", third: "error"}
        assert not list((out / "scenes").glob(f"{second}*")) and not list((out / "scenes").glob(f"{third}*"))

        disk.resize(64 * 1024**2)  # space freed: the same command resumes (with two workers: sooner)
        assert build(out, workers=2) == 0
        assert json.loads((out / "report.json").read_text())["environments"]["skipped_up_to_date"] == 1
        same_build(clean, out)
    finally:
        disk.unmount()


def test_a_worker_killed_mid_environment_runs_again_and_the_build_equals_a_clean_one(clean, tmp_path):
    out, log = tmp_path / "killed", tmp_path / "events.jsonl"
    env = envs_of(clean)[1]
    with Killer(out, env) as killer:
        assert build(out, "--log-json", str(log), workers=2) == 0
    assert len(killer.killed) == 1
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(e["env_id"], e["lost"], e["attempt"]) for e in events if e["event"] == "retry"] == \
        [(env, "killed by SIGKILL", 2)]
    report = {e["env_id"]: e for e in json.loads((out / "report.json").read_text())["per_environment"]}
    assert [r["lost"] for r in report[env]["lost_workers"]] == ["killed by SIGKILL"]
    same_build(clean, out)


def test_a_worker_killed_every_time_fails_its_environment_only(clean, tmp_path, capsys):
    out = tmp_path / "doomed"
    doomed, other = envs_of(clean)[:2]
    with Killer(out, doomed, times=3, ready=lambda tmp_env: True) as killer:
        assert build(out, "--env", doomed, other, workers=2) == 1
    assert len(killer.killed) == 3
    err = capsys.readouterr().err
    line = next(line for line in err.splitlines() if line.startswith(f"{doomed}:"))
    assert line.startswith(f"{doomed}: error in worker: worker died 3 times; out of memory? (killed by SIGKILL, "
                           "peak memory "), err
    assert line.endswith(" MB)")
    report = {e["env_id"]: e for e in json.loads((out / "report.json").read_text())["per_environment"]}
    assert report[doomed]["peak_rss_mb"] > 0 and len(report[doomed]["lost_workers"]) == 3
    assert not (out / "scenes" / doomed).exists()
    same_build(clean, out, envs={other})
