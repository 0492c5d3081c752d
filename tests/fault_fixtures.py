"""Faults injected into real builds for tests/test_build_faults.py and tests/test_build_ray.py: a worker killed by
PID with SIGKILL (as the OOM killer or a preempted node does) while it works on an environment, and a small tmpfs
under BUILD (a full disk). Nothing is mocked: the real executors, the real stages, a real file system."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest


def same_build(a: Path, b: Path, envs=None) -> None:
    """``b`` holds what ``a`` holds: pairs.jsonl's bytes (of ``envs`` only, when given) and per environment the
    same files, views.jsonl and pairs.jsonl byte for byte."""
    pairs = (a / "pairs.jsonl").read_text().splitlines(keepends=True)
    if envs is not None:
        pairs = [line for line in pairs if json.loads(line)["env_id"] in envs]
    assert (b / "pairs.jsonl").read_text() == "".join(pairs)
    for env in sorted((a / "scenes").iterdir()):
        if envs is not None and env.name not in envs:
            continue
        other = b / "scenes" / env.name
        files = sorted(p.relative_to(env).as_posix() for p in env.rglob("*") if p.is_file())
        assert files == sorted(p.relative_to(other).as_posix() for p in other.rglob("*") if p.is_file())
        for name in ("views.jsonl", "pairs.jsonl", "candidates.jsonl"):
            assert (other / name).read_bytes() == (env / name).read_bytes(), f"{env.name}/{name}"
    assert not (b / ".work").exists()


class Killer(threading.Thread):
    """Kills the worker of environment ``env`` of the build in ``out``, ``times`` times, by the PID its alive file
    (``BUILD/.work/<env>.<nonce>.alive``) names, once ``ready(private env folder)`` holds (default: the scan has
    written scene.json there: the environment is half made). ``with Killer(...) as k:`` around the build; ``k.killed``:
    the PIDs killed."""

    def __init__(self, out: Path, env: str, times: int = 1, ready=None):
        super().__init__(daemon=True)
        self.out, self.env, self.times = Path(out), env, times
        self.ready = ready or (lambda tmp_env: (tmp_env / "scene.json").exists())
        self.killed: list[int] = []
        self.done = threading.Event()

    def __enter__(self) -> "Killer":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.done.set()
        self.join()

    def run(self) -> None:
        while len(self.killed) < self.times and not self.done.is_set():
            for alive in (self.out / ".work").glob(f"{self.env}.*.alive"):
                try:
                    pid = json.loads(alive.read_text())["pid"]
                except (OSError, ValueError, KeyError):
                    continue
                tmp_env = Path(str(alive)[: -len(".alive")]) / "scenes" / self.env
                if pid in self.killed or not self.ready(tmp_env):
                    continue
                try:
                    os.kill(pid, signal.SIGKILL)
                    self.killed.append(pid)
                except ProcessLookupError:  # finished just now
                    pass
            time.sleep(0.02)


class Tmpfs:
    """A tmpfs of ``size`` bytes mounted at ``path`` (root only; skipped with the reason where mounting is refused,
    a failure under CI=true, where the suite runs as root)."""

    def __init__(self, path: Path, size: int):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={_kb(size)}k", "tmpfs", str(self.path)],
                           capture_output=True, text=True)
        if r.returncode != 0:
            why = f"cannot mount a tmpfs here: {(r.stderr or r.stdout).strip() or r.returncode}"
            if os.environ.get("CI") == "true":
                pytest.fail(why)
            pytest.skip(why)

    def resize(self, size: int) -> None:
        subprocess.run(["mount", "-o", f"remount,size={_kb(size)}k", str(self.path)], check=True)

    def unmount(self) -> None:
        subprocess.run(["umount", "-l", str(self.path)], check=False)


def _kb(size: int) -> int:
    return -(-int(size) // 4096) * 4  # whole pages, in KiB


def allocated(path: Path) -> int:
    """Bytes the files under ``path`` take on disk (whole blocks, as a tmpfs counts them)."""
    return sum(p.stat().st_blocks * 512 for p in Path(path).rglob("*") if p.is_file())
