"""``ltrrie build``: plan the environments, run what is out of date, move results into place, merge and report."""
from __future__ import annotations

import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ltrrie import __version__
from ltrrie.core import layout
from ltrrie.run.config import BuildConfig, canonical_hash
from ltrrie.core.io import atomic_write_text, replace_dir
from ltrrie.core.seeds import derive_seed
from ltrrie.run import sources
from ltrrie.run.executors import default_workers, make_executor, threads_for
from ltrrie.run.stages import STAGES, stages_for
from ltrrie.run.markers import read as read_marker

WORK_DIR = layout.WORK_DIR


def stage_options(cfg: BuildConfig) -> dict:
    """Each stage's validated options with their defaults filled in (what a stage hash covers)."""
    return {s.name: s.make_options(s.section(cfg)).model_dump(mode="json") for s in STAGES}


def stage_hashes(cfg: BuildConfig, ref: dict, opts: dict) -> dict:
    """One hash per stage over its own options and everything upstream: a change reruns only what it affects."""
    out = {}
    scan = {"scan": ref["source"], "fp": sources.fingerprint(ref), "seed": cfg.seed, "v": __version__}
    if ref.get("semantics") is False:  # labels hidden: another scene.json (only then in the hash: old builds stay)
        scan["semantics"] = False
    prev = canonical_hash(scan)
    out["scan"] = prev
    for stage in stages_for(ref):
        prev = canonical_hash({"stage": stage.name, "opts": opts[stage.name], "up": prev})
        out[stage.name] = prev
    return out


def first_stale_stage(marker: dict | None, want: dict) -> int | None:
    """None when everything is up to date; 0 when scan (or ingest) must rerun; i for the environment's i-th stage
    (``stages_for``) onwards. ``want``: its stage hashes, in order."""
    if not marker or marker.get("code_version") != __version__:
        return 0
    have = marker.get("stage_hashes") or {}
    names = list(want)
    for i, name in enumerate(names):
        if have.get(name) != want[name]:
            return i
    return None


def move_into_place(build: Path, env_id: str, tmp_env: Path) -> None:
    """Swap the finished temporary folder in; a kill in between leaves no env folder (rebuilt next run)."""
    replace_dir(tmp_env, layout.env_dir(build, env_id), park=build / WORK_DIR)  # leftovers there are cleared
    shutil.rmtree(tmp_env.parent.parent, ignore_errors=True)


@dataclass
class RunResult:
    results: list[dict] = field(default_factory=list)
    problems: list[dict] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.results + self.problems if r.get("status") == "error"]


def merge_pairs(build: Path, env_ids: list[str]) -> int:
    """BUILD/pairs.jsonl = every finished environment's pairs, in env id order (byte-identical across runs)."""
    lines = []
    for env_id in sorted(env_ids):
        p = layout.env_dir(build, env_id) / layout.PAIRS
        if p.exists():
            lines.extend(line for line in p.read_text().splitlines() if line.strip())
    atomic_write_text(build / layout.PAIRS, "".join(line + "\n" for line in lines))
    return len(lines)


def run_build(cfg: BuildConfig, build: Path, *, executor: str | None = None, workers: int | None = None,
              ray_address: str | None = None, only: list[str] | None = None, force: bool = False,
              display=None, log=print, preview: bool = True) -> RunResult:
    build = Path(build).resolve()
    build.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    shutil.rmtree(build / WORK_DIR, ignore_errors=True)  # leftovers of a killed run
    (build / WORK_DIR).mkdir()
    refs, problems = sources.discover(cfg, build, log=log)
    if only:
        refs = [r for r in refs if r["env_id"] in set(only)]
    ex_cfg = cfg.executor
    kind = executor or ex_cfg.kind
    n_workers = workers or ex_cfg.workers or default_workers()
    n_workers = max(1, min(n_workers, max(1, len(refs))))
    threads = threads_for(n_workers, ex_cfg.threads_per_worker)
    options = {s.name: s.section(cfg) for s in STAGES}  # with the camera for the stages that take it
    resolved = stage_options(cfg)
    config_hash = canonical_hash(cfg.model_dump(mode="json"))
    tasks, results = [], []
    for ref in refs:
        env_id = ref["env_id"]
        want = stage_hashes(cfg, ref, resolved)
        marker = read_marker(layout.env_dir(build, env_id))
        first = 0 if force else first_stale_stage(marker, want)
        if first is None:
            results.append({"env_id": env_id, "status": "ok", "skipped": True, "counts": marker.get("counts", {}),
                            "stage_seconds": marker.get("stage_seconds", {}), "seconds": 0.0})
            continue
        tasks.append({
            "env_id": env_id, "build": str(build), "ref": ref, "first_stage": first,
            "tmp_build": str(build / WORK_DIR / f"{env_id}.{uuid.uuid4().hex[:8]}"),
            "seed": derive_seed(cfg.seed, env_id), "stage_hashes": want, "options": options,
            "threads": threads, "code_version": __version__, "config_hash": config_hash,
            "max_memory_gb": ex_cfg.max_memory_gb,
        })
    if display is not None:
        display.begin(total=len(refs), skipped=len(results), workers=n_workers, threads=threads, executor=kind)
        for r in results:
            display.done(r)

    def on_start(task):
        if display is not None:
            display.started(task)

    def on_done(result):
        if result.get("status") == "ok":
            move_into_place(build, result["env_id"], Path(result["tmp_env"]))
        elif result.get("tmp_env"):
            shutil.rmtree(Path(result["tmp_env"]).parent.parent, ignore_errors=True)
        result.pop("tmp_env", None)
        results.append(result)
        if display is not None:
            display.done(result)

    if tasks:
        make_executor(kind, n_workers, threads, ray_address or ex_cfg.ray_address).run(tasks, on_start, on_done)
    ok_envs = [r["env_id"] for r in results if r.get("status") == "ok"]
    merge_pairs(build, ok_envs)
    shutil.rmtree(build / WORK_DIR, ignore_errors=True)
    if ok_envs and preview:
        try:  # pictures of the kept/dropped boxes and pairs; a failure here is reported, not fatal
            from ltrrie.stages.preview import write_preview

            write_preview(build, sorted(ok_envs), max_views=12)
        except Exception as e:  # pragma: no cover
            problems.append({"env_id": None, "status": "error", "stage": "preview", "error": f"{type(e).__name__}: {e}"})
    rr = RunResult(results=sorted(results, key=lambda r: r["env_id"]), problems=problems, seconds=time.time() - t0)
    from ltrrie.run.report import write_report

    write_report(build, cfg, rr, executor=kind, workers=n_workers, threads=threads)
    return rr
