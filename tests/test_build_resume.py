"""The build runner against a clean run of the same demo homes: a real SIGKILL of the whole build in the middle,
then a resume, gives what the clean run gave. Nothing is mocked. (The Ray executor: test_build_ray.py; a killed
worker and a full disk: test_build_faults.py.)"""
import signal
import subprocess
import sys
import time

from test_build import FAST, ROOT, build, clean_build  # noqa: F401  (clean_build is a fixture)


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
