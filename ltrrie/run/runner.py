"""``ltrrie build``: plan the environments, run what is out of date, move results into place, merge and report."""
from __future__ import annotations

import shutil
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ltrrie import __version__
from ltrrie.core import layout
from ltrrie.core.disk import DiskFull, as_disk_full, free_bytes, human
from ltrrie.run.config import BuildConfig, canonical_hash
from ltrrie.core.io import atomic_write_text, replace_dir
from ltrrie.core.seeds import derive_seed
from ltrrie.run import sources
from ltrrie.run.executors import BUILD_RETRY, default_workers, make_executor, threads_for, warm_forkserver
from ltrrie.run.stages import STAGES, stages_for
from ltrrie.run.markers import read as read_marker

WORK_DIR = layout.WORK_DIR
RESUME = "free space there and run the same command again (finished environments are kept)"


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
    notes: list[str] = field(default_factory=list)  # what to do next (a full disk: where, how to resume)

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.results + self.problems if r.get("status") == "error"]


# -- what a build will write, before it starts (a warning when its disk has less free) ----------------------------

# bytes a pixel of a rendered view's files take: JPEG (quality 95), 16-bit PNG depth, 16-bit PNG ids; the demo homes
# take 0.35, 0.05 and 0.03 at 320x240, real scans' textures and depth more
BYTES_PER_PIXEL = {"image": 0.5, "depth": 0.5, "instances": 0.25}
ENV_RECORDS_BYTES = 512 * 1024  # scene.json, the JSONL records and the top-down maps of one environment
PREVIEW_BYTES = 5 * 1024**2  # BUILD/preview/<env>/: three pictures (3.0-4.6 MB an environment on the demo homes)


def view_bytes(cfg: BuildConfig) -> int:
    """What one view's files take on disk (an estimate from the camera and the formats)."""
    return int(cfg.camera.width * cfg.camera.height * sum(BYTES_PER_PIXEL.values()))


def expected_views(build: Path, ref: dict, first: int, marker: dict | None, opts: dict) -> int | None:
    """How many views an environment's run renders: 0 when it keeps its views; those of its viewpoints when only
    render onwards runs; else ``viewpoints.per_floor`` x floors (the marker's, else 1) x the render's yaw offsets.
    None when that is not known before it runs (``per_floor`` unset, or a robot source: ingestion makes them)."""
    names = [s.name for s in stages_for(ref)]
    if "render" not in names:
        return None
    at = names.index("render") + 1  # first: 0 = scan, i = names[i - 1]
    if first > at:
        return 0
    offsets = len(opts["render"].get("yaw_offsets_deg") or [0.0])
    viewpoints = layout.env_dir(build, ref["env_id"]) / layout.VIEWPOINTS
    if first == at and viewpoints.exists():
        with open(viewpoints, "rb") as f:
            return offsets * sum(1 for line in f if line.strip())
    per_floor = opts["viewpoints"].get("per_floor")
    if per_floor is None:
        return None
    floors = ((marker or {}).get("counts") or {}).get("floors") if first > 0 else None
    return int(per_floor) * int(floors or 1) * offsets


def space_warning(build: Path, cfg: BuildConfig, views: dict[str, int | None], preview: bool) -> str | None:
    """The warning when the build's disk has less free than the environments ``views`` (env id -> views) will
    write; None when it has enough."""
    if not views:
        return None
    known = [v for v in views.values() if v is not None]
    total = sum(known) * view_bytes(cfg) + len(views) * (ENV_RECORDS_BYTES + (PREVIEW_BYTES if preview else 0))
    free = free_bytes(build)
    if total <= free:
        return None
    unknown = len(views) - len(known)
    more = f"; more: the views of {unknown} not counted" if unknown else ""
    return (f"warning: {build}: this build writes about {human(total)} ({len(views)} environment(s), about "
            f"{sum(known)} views at {cfg.camera.width}x{cfg.camera.height}, {human(view_bytes(cfg))} a view"
            f"{', and the previews' if preview else ''}{more}), more than the {human(free)} its disk has free")


def env_bytes(cfg: BuildConfig, views: int | None) -> int:
    """What one environment's run writes into scenes/ (an estimate)."""
    return (views or 0) * view_bytes(cfg) + ENV_RECORDS_BYTES


def merge_pairs(build: Path, env_ids: list[str]) -> int:
    """BUILD/pairs.jsonl = every finished environment's pairs, in env id order (byte-identical across runs)."""
    lines = []
    for env_id in sorted(env_ids):
        p = layout.env_dir(build, env_id) / layout.PAIRS
        if p.exists():
            lines.extend(line for line in p.read_text().splitlines() if line.strip())
    atomic_write_text(build / layout.PAIRS, "".join(line + "\n" for line in lines))
    return len(lines)


def _warn(msg: str) -> None:
    print(msg, file=sys.stderr)


def run_build(cfg: BuildConfig, build: Path, *, executor: str | None = None, workers: int | None = None,
              ray_address: str | None = None, only: list[str] | None = None, force: bool = False,
              display=None, log=print, preview: bool = True, warn=_warn) -> RunResult:
    """Build every environment of ``cfg`` that is out of date into ``build``. A full disk fails the environments
    it hits, each with the folder and its free space (the others that would not fit are not started); one before
    any environment runs (the demo homes, BUILD itself) is a :class:`~ltrrie.core.disk.DiskFull`."""
    build = Path(build).resolve()
    kind = executor or cfg.executor.kind
    if kind == "local":
        warm_forkserver()  # its imports run while the environments are discovered and planned
    try:
        build.mkdir(parents=True, exist_ok=True)
        t0 = time.time()
        # leftovers of a killed run; a worker of that run may still be dying and writing there (its forkserver and
        # it go down just after the build process): whatever it leaves is under its own uuid-named folder
        shutil.rmtree(build / WORK_DIR, ignore_errors=True)
        (build / WORK_DIR).mkdir(exist_ok=True)
        refs, problems = sources.discover(cfg, build, log=log)
    except OSError as e:
        full = as_disk_full(e, build)
        if full is None:
            raise
        raise DiskFull(full.folder, full.free, RESUME) from e
    if only:
        refs = [r for r in refs if r["env_id"] in set(only)]
    ex_cfg = cfg.executor
    n_workers = workers or ex_cfg.workers or default_workers()
    n_workers = max(1, min(n_workers, max(1, len(refs))))
    threads = threads_for(n_workers, ex_cfg.threads_per_worker)
    options = {s.name: s.section(cfg) for s in STAGES}  # with the camera for the stages that take it
    resolved = stage_options(cfg)
    config_hash = canonical_hash(cfg.model_dump(mode="json"))
    tasks, results = [], []
    views: dict[str, int | None] = {}  # env id -> the views its run will render (an estimate)
    for ref in refs:
        env_id = ref["env_id"]
        want = stage_hashes(cfg, ref, resolved)
        marker = read_marker(layout.env_dir(build, env_id))
        first = 0 if force else first_stale_stage(marker, want)
        if first is None:
            results.append({"env_id": env_id, "status": "ok", "skipped": True, "counts": marker.get("counts", {}),
                            "stage_seconds": marker.get("stage_seconds", {}), "seconds": 0.0})
            continue
        views[env_id] = expected_views(build, ref, first, marker, resolved)
        tasks.append({
            "env_id": env_id, "build": str(build), "ref": ref, "first_stage": first,
            "tmp_build": str(build / WORK_DIR / f"{env_id}.{uuid.uuid4().hex[:8]}"),
            "seed": derive_seed(cfg.seed, env_id), "stage_hashes": want, "options": options,
            "threads": threads, "code_version": __version__, "config_hash": config_hash,
            "max_memory_gb": ex_cfg.max_memory_gb,
        })
    warning = space_warning(build, cfg, views, preview)
    if warning:
        warn(warning)
    if display is not None:
        display.begin(total=len(refs), skipped=len(results), workers=n_workers, threads=threads, executor=kind)
        for r in results:
            display.done(r)

    def on_start(task):
        if display is not None:
            display.started(task)

    full: dict = {}  # the disk that filled up ("folder"), once an environment failed on it

    def admit(task):
        """Not started (a result) when a disk filled up and still has less free than the environment needs."""
        if not full:
            return None
        need = env_bytes(cfg, views.get(task["env_id"]))
        free = free_bytes(full["folder"])
        if free >= need:
            return None
        full_now = DiskFull(full["folder"], free)
        return {"env_id": task["env_id"], "status": "error", "stage": "not started", "not_started": True,
                **full_now.fields(), "error": f"{full_now}, it needs about {human(need)}", "seconds": 0.0}

    def on_done(result):
        if result.get("status") == "ok":
            move_into_place(build, result["env_id"], Path(result["tmp_env"]))
        elif result.get("tmp_env"):
            shutil.rmtree(Path(result["tmp_env"]).parent.parent, ignore_errors=True)
        result.pop("tmp_env", None)
        if result.get("disk_full") and not result.get("not_started"):  # BUILD's disk, or the other folder's
            folder = Path(result["disk_full"]["folder"])
            full["folder"] = str(build if folder.is_relative_to(build) else folder)
        results.append(result)
        if display is not None:
            display.done(result)

    if tasks:
        make_executor(kind, n_workers, threads, ray_address or ex_cfg.ray_address, retry=BUILD_RETRY).run(
            tasks, on_start, on_done, admit=admit, on_retry=getattr(display, "retried", None))
    ok_envs = [r["env_id"] for r in results if r.get("status") == "ok"]
    _on_full_disk(problems, "merge", build, lambda: merge_pairs(build, ok_envs))
    shutil.rmtree(build / WORK_DIR, ignore_errors=True)
    if ok_envs and preview:
        try:  # pictures of the kept/dropped boxes and pairs; a failure here is reported, not fatal
            from ltrrie.stages.preview import write_preview

            write_preview(build, sorted(ok_envs), max_views=12)
        except Exception as e:
            full_disk = as_disk_full(e, build / "preview")
            problems.append({"env_id": None, "status": "error", "stage": "preview",
                             **(full_disk.fields() if full_disk else {"error": f"{type(e).__name__}: {e}"})})
    rr = RunResult(results=sorted(results, key=lambda r: r["env_id"]), problems=problems, seconds=time.time() - t0)
    from ltrrie.run.report import write_report

    _on_full_disk(problems, "report", build, lambda: write_report(build, cfg, rr, executor=kind, workers=n_workers,
                                                                   threads=threads))
    rr.notes += resume_notes(rr, cfg, views, build)
    return rr


def _on_full_disk(problems: list, stage: str, build: Path, write) -> None:
    """``write()``; a full disk there is one more problem of the run (pairs.jsonl or the report not written)."""
    try:
        write()
    except OSError as e:
        full = as_disk_full(e, build)
        if full is None:
            raise
        problems.append({"env_id": None, "status": "error", "stage": stage, **full.fields()})


def resume_notes(rr: RunResult, cfg: BuildConfig, views: dict, build: Path) -> list[str]:
    """After a full disk: which (BUILD's, or the other folder's), its free space now, what did not run, how to
    resume."""
    hit = [r for r in rr.results + rr.problems if r.get("disk_full")]
    if not hit:
        return []
    folders = [Path(r["disk_full"]["folder"]) for r in hit]
    folder = next((f for f in folders if not f.is_relative_to(build)), build)
    failed = [r for r in hit if r.get("env_id") and not r.get("not_started")]
    waiting = [r for r in hit if r.get("not_started")]
    need = sum(env_bytes(cfg, views.get(r["env_id"])) for r in failed + waiting)
    ok = sum(r.get("status") == "ok" for r in rr.results)
    return [f"disk full: {folder} has {human(free_bytes(folder))} free; {len(failed)} environment(s) failed on it, "
            f"{len(waiting)} not started (about {human(need)} more to write, {ok} done); {RESUME}"]
