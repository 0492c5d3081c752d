"""What one worker does for one environment: scan -> stages, inside a private temporary build folder.

The worker never touches the environment's final folder: the parent moves the finished temporary folder into place
(atomically, marker included), so a kill at any moment leaves either the old complete result or nothing.
"""
from __future__ import annotations

import collections
import json
import os
import resource
import shutil
import sys
import time
import traceback
from pathlib import Path

from ltrrie.core import layout
from ltrrie.core.disk import DiskFull, as_disk_full
from ltrrie.core.io import iter_jsonl, link_tree, write_json
from ltrrie.run.markers import MARKER
from ltrrie.run.stages import clear_outputs, ingested, stages_for
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS", "LTRRIE_THREADS")


def set_thread_limits(threads: int) -> None:
    for var in THREAD_VARS:
        os.environ[var] = str(threads)
    try:
        import cv2

        cv2.setNumThreads(threads)
    except Exception:  # pragma: no cover
        pass


def _die_with_parent() -> None:
    """Linux: get SIGKILL when the parent dies, so no orphan keeps working after the runner was killed."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # pragma: no cover - non-Linux
        pass


def _count_lines(p: Path) -> int:
    if not p.exists():
        return 0
    with open(p, "rb") as f:
        return sum(1 for line in f if line.strip())


def env_counts(env_dir: Path) -> dict:
    counts: dict = {}
    scene_path = env_dir / layout.SCENE_JSON
    if scene_path.exists():
        scene = json.loads(scene_path.read_text())
        counts["floors"] = len(scene.get("floors") or [])
        counts["objects"] = len(scene.get("objects") or [])
        counts["triangles"] = scene.get("triangle_count", 0)
    counts["viewpoints"] = _count_lines(env_dir / layout.VIEWPOINTS)
    counts["views"] = _count_lines(env_dir / layout.VIEWS)
    counts["detections"] = _count_lines(env_dir / layout.DETECTIONS)
    counts["candidates"] = _count_lines(env_dir / layout.CANDIDATES)
    # what the viewpoints aimed at, which detector ran, where the kept boxes' instances come from (report.html)
    for key, name, field in (("aim", layout.VIEWPOINTS, "aim_source"), ("detector", layout.DETECTIONS, "detector"),
                             ("instances", layout.CANDIDATES, "instance_source")):
        if (env_dir / name).exists():
            counts[key] = dict(sorted(collections.Counter(str(r.get(field) or "none")
                                                          for r in iter_jsonl(env_dir / name)).items()))
    counts["segments"] = _count_lines(env_dir / layout.SEGMENTS)
    counts["associated_instances"] = _count_lines(env_dir / layout.INSTANCES)
    reasons: collections.Counter = collections.Counter()
    if (env_dir / layout.DROPPED).exists():
        reasons.update(d.get("reason", "?") for d in iter_jsonl(env_dir / layout.DROPPED))
    counts["dropped"] = dict(sorted(reasons.items()))
    counts["pairs"] = _count_lines(env_dir / layout.PAIRS)
    return counts


def peak_rss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return round(r / 1024.0, 1)


def cpu_seconds() -> float:
    """This process's CPU seconds so far, user and system, all its threads."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run_env_task(task: dict) -> dict:
    """Run scan (when needed) and the stages from ``task['first_stage']`` for one environment. Each stage's wall
    seconds (``stage_seconds``) and the worker process's CPU seconds meanwhile (``stage_cpu_seconds``, all its
    threads: over the wall seconds, the cores the stage kept busy) are in the result."""
    t_start = time.time()
    env_id = task["env_id"]
    build = Path(task["build"])
    tmp_build = Path(task["tmp_build"])
    tmp_env = layout.env_dir(tmp_build, env_id)
    stage_seconds: dict = {}
    stage_cpu: dict = {}
    stage_info: dict = {}
    current = "setup"
    try:
        _limits(task)
        if tmp_build.exists():
            shutil.rmtree(tmp_build)
        tmp_env.mkdir(parents=True)
        stages = stages_for(task["ref"])
        first = int(task["first_stage"])  # 0 = scan (ingest for a robot source), i = stages[i-1]
        if first > 0:
            link_tree(layout.env_dir(build, env_id), tmp_env, skip={MARKER})
            for stage in stages[first - 1:]:
                clear_outputs(tmp_env, stage)
        else:
            current = "ingest" if ingested(task["ref"]) else "scan"
            t0, c0 = time.time(), cpu_seconds()
            from ltrrie.run.sources import scan_into

            if current == "ingest":
                tmp_env.rmdir()  # ingestion writes the environment folder itself
            scan_into(task["ref"], tmp_build)
            stage_seconds[current] = round(time.time() - t0, 3)
            stage_cpu[current] = round(cpu_seconds() - c0, 3)
        for stage in stages[max(first, 1) - 1:]:
            current = stage.name
            t0, c0 = time.time(), cpu_seconds()
            opts = stage.make_options(task["options"].get(stage.name) or {})
            out = stage.load_func()(tmp_build, env_id, opts, int(task["seed"]))
            stage_seconds[stage.name] = round(time.time() - t0, 3)
            stage_cpu[stage.name] = round(cpu_seconds() - c0, 3)
            if isinstance(out, dict):  # the stage's own counts and timings (bench scene reads the render's)
                stage_info[stage.name] = {k: v for k, v in out.items()
                                          if isinstance(v, (int, float, str, type(None)))}
        current = "marker"
        counts = env_counts(tmp_env)
        hashes = list(task["stage_hashes"].items())  # the chain, in order: each stage made from the one before
        runs = {name: {"input": hashes[i - 1][1] if i else None, "seed": int(task["seed"]),
                       "options": _resolved(stages, name, task["options"])} for i, (name, _) in enumerate(hashes)}
        marker = {
            "env_id": env_id,
            "config_hash": task["config_hash"],
            "stage_hashes": task["stage_hashes"],
            "stage_runs": runs,
            "code_version": task["code_version"],
            "seed": task["seed"],
            "counts": counts,
            "stage_seconds": stage_seconds,
            "reused_stages": [s.name for s in stages[: max(first, 1) - 1]],
        }
        write_json(tmp_env / MARKER, marker)
        return {"env_id": env_id, "status": "ok", "counts": counts, "stage_seconds": stage_seconds,
                "stage_cpu_seconds": stage_cpu, "stage_info": stage_info,
                "seconds": round(time.time() - t_start, 3), "peak_rss_mb": peak_rss_mb(), "tmp_env": str(tmp_env)}
    except BaseException as e:  # one bad scene never stops the run: report it
        if isinstance(e, KeyboardInterrupt):
            raise
        tb = traceback.format_exc(limit=6)
        kind = "out of memory" if isinstance(e, MemoryError) else type(e).__name__
        full = disk_full_fields(e, tmp_env, tmp_build, build)
        return {"env_id": env_id, "status": "error", "stage": current, "error": f"{kind}: {e}", "traceback": tb,
                "seconds": round(time.time() - t_start, 3), "peak_rss_mb": peak_rss_mb(), "tmp_env": str(tmp_env),
                **full}


def disk_full_fields(e: BaseException, folder: Path, tmp_build: Path, build: Path) -> dict:
    """For an error a full disk caused: ``error`` (the folder, named where it will be, not in the private copy,
    and its free space) and ``disk_full`` (``folder``, ``free_bytes``); else nothing."""
    full = as_disk_full(e, folder)
    if full is None:
        return {}
    return DiskFull(full.folder.replace(str(tmp_build), str(build), 1), full.free).fields()


def _resolved(stages, name: str, options: dict):
    """A stage's options as they ran (defaults filled in), as JSON; None for the scan (or ingest)."""
    stage = next((s for s in stages if s.name == name), None)
    return None if stage is None else stage.make_options(options.get(name) or {}).model_dump(mode="json")


def _limits(task: dict) -> None:
    if task.get("threads"):
        set_thread_limits(int(task["threads"]))
    if task.get("max_memory_gb"):
        lim = int(task["max_memory_gb"] * 1024**3)
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))


def run_call_task(task: dict) -> dict:
    """One function for one environment, in place (the stage commands): ``task['func']`` (``"module:function"``)
    called with ``task['args']``; its return value is the result's ``counts``. An error is reported, never raised;
    ``bad_input`` says it was the input's fault (an LtrrieError, which names the file)."""
    import importlib

    from ltrrie.core.errors import LtrrieError, MissingExtra

    t_start = time.time()
    try:
        _limits(task)
        mod, attr = task["func"].split(":")
        counts = getattr(importlib.import_module(mod), attr)(*task["args"])
        return {"env_id": task["env_id"], "status": "ok", "counts": counts, "seconds": round(time.time() - t_start, 3),
                "peak_rss_mb": peak_rss_mb()}
    except BaseException as e:  # one bad environment never stops the others: report it
        if isinstance(e, KeyboardInterrupt):
            raise
        bad = isinstance(e, LtrrieError) and not isinstance(e, MissingExtra)  # a missing extra: exit code 1
        kind = "out of memory" if isinstance(e, MemoryError) else type(e).__name__
        return {"env_id": task["env_id"], "status": "error", "stage": task.get("stage", "?"),
                "error": str(e) if isinstance(e, LtrrieError) else f"{kind}: {e}", "bad_input": bad,
                "traceback": traceback.format_exc(limit=6), "seconds": round(time.time() - t_start, 3),
                "peak_rss_mb": peak_rss_mb()}


def run_task(task: dict) -> dict:
    """A build task (:func:`run_env_task`) or, with ``job: call``, a stage command's (:func:`run_call_task`)."""
    import ltrrie.run.worker_setup  # noqa: F401 - done once per process (the forkserver's workers have it already)

    return run_call_task(task) if task.get("job") == "call" else run_env_task(task)


def child_main(task: dict, conn) -> None:
    """Entry point of a local worker process: run one task, send the result through the pipe."""
    _die_with_parent()
    try:
        result = run_task(task)
    except BaseException as e:  # pragma: no cover
        result = {"env_id": task["env_id"], "status": "error", "stage": "worker", "error": repr(e)}
    try:
        try:
            conn.send(result)
        except Exception as e:  # a result that does not pickle: say so instead of dying without a word
            conn.send({"env_id": task["env_id"], "status": "error", "stage": task.get("stage", "worker"),
                       "error": f"the worker's result could not be sent back: {type(e).__name__}: {e}"})
    finally:
        conn.close()
        sys.stdout.flush()
