"""The Ray executor on one Ray instance the module's tests share (Ray starts slowly): a build equals the local
executor's clean build, also when a Ray worker is killed by PID with SIGKILL in the middle of an environment (a
preempted node, the OOM killer: Ray says WorkerCrashedError; the task runs again); a task whose worker dies every
time fails alone, with the reason and the peak memory (issue 20). Nothing is mocked."""
import json
import os

import pytest

from fault_fixtures import Killer, same_build
from test_build import FAST, ROOT, clean_build  # noqa: F401  (clean_build is a fixture)
from ltrrie.cli import main


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray")  # the ray extra is installed by `make test`
    os.environ.setdefault("RAY_DISABLE_USAGE_STATS", "1")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def build_on_ray(out, *flags):
    args = ["build", str(ROOT / "pipelines/demo.yaml"), "--out", str(out), "--quiet", "--workers", "2",
            "--executor", "ray", *flags]
    for s in FAST:
        args += ["--set", s]
    return main(args)


def envs_of(build_dir):
    return sorted(p.name for p in (build_dir / "scenes").iterdir())


def test_ray_worker_killed_mid_environment_runs_again_and_gives_the_clean_build(ray_instance, clean_build, tmp_path):
    out, log = tmp_path / "ray", tmp_path / "events.jsonl"
    env = envs_of(clean_build)[-1]
    with Killer(out, env) as killer:
        assert build_on_ray(out, "--log-json", str(log)) == 0
    assert len(killer.killed) == 1
    retries = [json.loads(line) for line in log.read_text().splitlines() if '"retry"' in line]
    assert [(e["env_id"], e["lost"], e["attempt"]) for e in retries] == [(env, "Ray: WorkerCrashedError", 2)]
    same_build(clean_build, out)


def test_ray_worker_killed_every_time_fails_its_environment_only(ray_instance, clean_build, tmp_path, capsys):
    out = tmp_path / "doomed"
    doomed, other = envs_of(clean_build)[:2]
    with Killer(out, doomed, times=3, ready=lambda tmp_env: True) as killer:
        assert build_on_ray(out) == 1
    assert len(killer.killed) == 3
    line = next(line for line in capsys.readouterr().err.splitlines() if line.startswith(f"{doomed}:"))
    assert line.startswith(f"{doomed}: error in worker: worker died 3 times; out of memory? (Ray: WorkerCrashedError, "
                           "peak memory ") and line.endswith(" MB)"), line
    assert not (out / "scenes" / doomed).exists()
    same_build(clean_build, out, envs={other})
