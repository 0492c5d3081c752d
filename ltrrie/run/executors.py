"""Executors run environment tasks and report each result as it arrives.

``local``: one fresh worker process per environment (forkserver), at most ``workers`` at a time. A worker that
dies (out of memory, segfault in native code) fails only its environment. ``ray``: one Ray task per environment,
on a local instance or a cluster (``ray_address``); BUILD must then be on storage all nodes share. ``inline``: the
tasks one after the other in this process (the stage commands with one worker).

A lost worker (local: killed by SIGKILL, as the OOM killer or a preempted machine does; Ray: the worker or its node
died, or Ray's memory monitor killed it) is one failure mode of both executors, with one policy (:class:`Retry`):
a build task is idempotent (it writes only into its private folder, cleared when it starts, and is moved into place
by the parent), so it runs again, at most ``attempts`` times in all, after a backoff; a task whose worker is lost
every time ends as a failed environment, "worker died 3 times; out of memory?", with the peak memory its workers
reached. Each worker writes that peak, with its host and pid, beside its private folder every second
(``<folder>.alive``: :func:`read_alive`), which is also where to look for what runs where.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import signal
import socket
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path
from typing import Callable, Optional

from ltrrie.core.errors import require
from ltrrie.run.worker import child_main, peak_rss_mb, run_task

OnEvent = Callable[[dict], None]
ALIVE_SUFFIX = ".alive"
ALIVE_EVERY_S = 1.0


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover
        return max(1, os.cpu_count() or 1)


def threads_for(workers: int, threads_per_worker: int | None) -> int:
    return threads_per_worker or max(1, default_workers() // max(1, workers))


@dataclass(frozen=True)
class Retry:
    """How a task whose worker was lost runs again: ``attempts`` runs in all, waiting ``backoff_s`` before the
    second, twice that before the third, ... (at most ``max_backoff_s``)."""

    attempts: int = 3
    backoff_s: float = 1.0
    max_backoff_s: float = 30.0

    def delay(self, lost: int) -> float:
        """The wait before the next run after ``lost`` lost runs."""
        return min(self.max_backoff_s, self.backoff_s * 2 ** max(0, lost - 1))


BUILD_RETRY = Retry()  # the build's tasks (the stage commands' run in place once: no retry)


# -- in the worker: the alive file ---------------------------------------------------------------------------------

def alive_path(task: dict) -> Optional[Path]:
    """``<the task's private folder>.alive``: its worker's host, pid and peak memory (tasks with such a folder)."""
    return Path(task["tmp_build"] + ALIVE_SUFFIX) if task.get("tmp_build") else None


def read_alive(task: dict) -> dict:
    """What the task's (last) worker wrote: ``host``, ``pid``, ``peak_rss_mb``, ``t``; {} when nothing was."""
    p = alive_path(task)
    try:
        return json.loads(p.read_text()) if p is not None else {}
    except (OSError, ValueError):
        return {}


def _keep_alive(task: dict) -> Callable[[], None]:
    """Start writing the alive file every :data:`ALIVE_EVERY_S` in this worker; returns what stops it."""
    path = alive_path(task)
    if path is None:
        return lambda: None
    stop = threading.Event()
    host, pid = socket.gethostname(), os.getpid()

    def beat() -> None:
        while True:
            tmp = path.with_name(f".{path.name}.{pid}")
            try:  # best effort: a full disk must not stop the work
                tmp.write_text(json.dumps({"host": host, "pid": pid, "peak_rss_mb": peak_rss_mb(), "t": time.time()}))
                os.replace(tmp, path)
            except OSError:
                pass
            if stop.wait(ALIVE_EVERY_S):
                return

    thread = threading.Thread(target=beat, name="ltrrie-alive", daemon=True)
    thread.start()

    def end() -> None:
        stop.set()
        thread.join(timeout=5)

    return end


def tracked_task(task: dict) -> dict:
    """A task run with its alive file (a Ray task's function)."""
    end = _keep_alive(task)
    try:
        return run_task(task)
    finally:
        end()


def _tracked_child(task: dict, conn) -> None:
    """A local worker process's entry point: :func:`ltrrie.run.worker.child_main` with the alive file."""
    end = _keep_alive(task)
    try:
        child_main(task, conn)
    finally:
        end()


# -- the scheduling both pools share -------------------------------------------------------------------------------

class _Pool:
    """Start tasks while there is room, collect results, run a task again whose worker was lost (:class:`Retry`).
    A subclass starts one task (:meth:`_start` -> a handle), waits for some (:meth:`_wait` -> (handle, result)
    pairs; a lost worker's result has ``lost``: what happened) and stops what still runs (:meth:`_stop`)."""

    name = "?"
    capacity = 1

    def __init__(self, retry: Optional[Retry] = None):
        self.retry = retry

    def run(self, tasks: list[dict], on_start: OnEvent, on_done: OnEvent,
            admit: Optional[Callable[[dict], Optional[dict]]] = None,
            on_retry: Optional[Callable[[dict, dict], None]] = None) -> None:
        """Run ``tasks``; ``admit(task)`` may answer a result instead of starting it (it is then reported as
        done, not run); ``on_retry(task, info)`` hears of a lost worker whose task runs again (info: ``lost``,
        ``attempt``: the run about to start, ``attempts``, ``delay_s``)."""
        queue: list[tuple[float, int, dict]] = [(0.0, i, t) for i, t in enumerate(tasks)]  # (not before, order, task)
        running: dict = {}
        lost: dict[str, list[dict]] = {}  # env id -> what each lost run left (lost, peak memory)
        self._open()
        try:
            while queue or running:
                now = time.monotonic()
                while len(running) < self.capacity:
                    due = [q for q in queue if q[0] <= now]
                    if not due:
                        break
                    item = min(due, key=lambda q: q[1])
                    queue.remove(item)
                    task = item[2]
                    refused = admit(task) if admit is not None else None
                    if refused is not None:
                        on_done(refused)
                        continue
                    running[self._start(task)] = task
                    on_start(task)
                if not running:  # only retries waiting for their backoff
                    time.sleep(max(0.0, min(q[0] for q in queue) - time.monotonic()) if queue else 0.0)
                    continue
                for handle, result in self._wait(list(running), timeout=1.0):
                    task = running.pop(handle)
                    alive = read_alive(task)
                    _forget(task, lost=bool(result.get("lost")))
                    runs = lost.get(task["env_id"], [])
                    if result.get("lost"):
                        runs = lost[task["env_id"]] = runs + [{"lost": result["lost"], "peak_rss_mb":
                                                              alive.get("peak_rss_mb")}]
                        if self.retry is not None and task.get("tmp_build") and len(runs) < self.retry.attempts:
                            delay = self.retry.delay(len(runs))
                            queue.append((time.monotonic() + delay, -len(runs), task))
                            if on_retry is not None:
                                on_retry(task, {"lost": result["lost"], "attempt": len(runs) + 1,
                                                "attempts": self.retry.attempts, "delay_s": delay})
                            continue
                        result = _gave_up(task, runs)
                    elif runs:
                        result = {**result, "lost_workers": runs}
                    on_done(result)
        finally:
            self._stop(running)
            self._close()

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def _start(self, task: dict):  # pragma: no cover - abstract
        raise NotImplementedError

    def _wait(self, handles: list, timeout: float) -> list[tuple[object, dict]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _stop(self, running: dict) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


def _forget(task: dict, lost: bool) -> None:
    """Remove what a run left beside the build's own outputs: its alive file and, when its worker was lost, the
    half-made private folder (its space is free while the task waits; the next run starts afresh anyway)."""
    p = alive_path(task)
    if p is not None:
        try:
            p.unlink()
        except FileNotFoundError:
            pass
    if lost and task.get("tmp_build"):
        shutil.rmtree(task["tmp_build"], ignore_errors=True)


def _gave_up(task: dict, runs: list[dict]) -> dict:
    """The failed result of a task whose worker was lost on every run."""
    peaks = [r["peak_rss_mb"] for r in runs if r.get("peak_rss_mb")]
    peak = f", peak memory {max(peaks):.0f} MB" if peaks else ""
    last = runs[-1]["lost"]
    n = len(runs)
    error = (f"worker died {n} times; out of memory? ({last}{peak})" if n > 1 else
             f"worker process died: {last} (out of memory?{peak})")
    return {"env_id": task["env_id"], "status": "error", "stage": "worker", "error": error, "tmp_env": None,
            "lost_workers": runs, "peak_rss_mb": max(peaks) if peaks else None}


# Imported once by the forkserver, so each fresh worker starts with them (about 0.6 s an environment on the small
# demo homes; worker_setup: numba's CPU target, another 0.4 s, the kernels numba has cached on disk loaded, numpy's
# huge pages and the transparent ones off). Imports and cached code: nothing
# here starts a thread or reads the thread settings, which each worker sets before its first parallel call
# (set_thread_limits, the kernels' set_threads). A missing one is skipped.
PRELOAD = ["ltrrie.run.executors", "numpy", "cv2", "scipy.ndimage", "open3d", "numba", "ltrrie.run.worker",
           "ltrrie.stages.render.kernels", "ltrrie.stages.render.raycast", "ltrrie.stages.scan",
           "ltrrie.stages.viewpoints", "ltrrie.stages.detect", "ltrrie.stages.filters", "ltrrie.stages.pairing",
           "ltrrie.sources.hm3d", "ltrrie.sources.hm3d_kernels", "ltrrie.sources.mp3d", "ltrrie.geometry.floors",
           "ltrrie.geometry.navgrid", "ltrrie.core.png", "ltrrie.core._png_kernel",
           "ltrrie.core._depth_kernel", "ltrrie.stages.detect.kernels", "ltrrie.run.worker_setup"]


def warm_forkserver() -> None:
    """Start the forkserver now, without waiting for it: its ``PRELOAD`` imports (about 1.8 s on one core) run while
    the build discovers its environments and plans them, instead of after, when the first worker is asked for. The
    workers inherit the forkserver's environment, as before; nothing the runner does between here and the first
    worker changes ``os.environ`` (each worker sets its own thread limits)."""
    from multiprocessing import forkserver

    try:
        mp.get_context("forkserver").set_forkserver_preload(PRELOAD)
        forkserver.ensure_running()
    except Exception:  # pragma: no cover - no forkserver here: the executor starts its workers as it can
        pass


class LocalExecutor(_Pool):
    name = "local"

    def __init__(self, workers: int, retry: Optional[Retry] = None):
        super().__init__(retry)
        self.workers = self.capacity = max(1, workers)
        self.ctx = mp.get_context("forkserver")
        try:
            self.ctx.set_forkserver_preload(PRELOAD)
        except Exception:  # pragma: no cover
            pass
        self.procs: dict = {}  # sentinel -> (proc, conn, task)

    def _start(self, task: dict):
        parent_conn, child_conn = self.ctx.Pipe(duplex=False)
        proc = self.ctx.Process(target=_tracked_child, args=(task, child_conn), daemon=False,
                                name=f"ltrrie-{task['env_id']}")
        proc.start()
        child_conn.close()
        self.procs[proc.sentinel] = (proc, parent_conn, task)
        return proc.sentinel

    def _wait(self, handles: list, timeout: float) -> list[tuple[object, dict]]:
        ready = wait(handles + [self.procs[h][1] for h in handles], timeout=timeout)
        out = []
        for key in handles:
            proc, conn, task = self.procs[key]
            if conn not in ready and key not in ready:
                continue
            result = None
            if conn.poll():
                try:
                    result = conn.recv()
                except (EOFError, OSError):
                    result = None
            if result is None and proc.is_alive():
                continue
            proc.join(timeout=30)
            if result is None:
                code = proc.exitcode
                if code == -signal.SIGKILL:  # the OOM killer, a kill by hand, a machine going away: try again
                    result = {"env_id": task["env_id"], "lost": "killed by SIGKILL"}
                else:
                    result = {"env_id": task["env_id"], "status": "error", "stage": "worker",
                              "error": f"worker process died: exit code {code}", "tmp_env": None}
            conn.close()
            del self.procs[key]
            out.append((key, result))
        return out

    def _stop(self, running: dict) -> None:
        for key in running:
            proc, conn, _ = self.procs.pop(key)
            proc.kill()
            proc.join(timeout=5)
            conn.close()


LOST_RAY_ERRORS = ("WorkerCrashedError", "NodeDiedError", "LocalRayletDiedError", "OutOfMemoryError",
                   "ObjectLostError", "OwnerDiedError", "ObjectReconstructionFailedError")


class RayExecutor(_Pool):
    name = "ray"

    def __init__(self, workers: int, threads: int, address: str | None, retry: Optional[Retry] = None):
        super().__init__(retry)
        self.ray = require("ray", "ray", "--executor ray")
        self.workers, self.threads, self.address = workers, threads, address
        self.started_here = False

    def _open(self) -> None:
        ray = self.ray
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, log_to_driver=False)
            else:
                ray.init(num_cpus=self.workers * self.threads, include_dashboard=False, log_to_driver=False,
                         configure_logging=False)
            self.started_here = True
        # as many tasks in flight as the cluster runs at once: the rest wait here, where a full disk can stop them
        cpus = int(ray.cluster_resources().get("CPU", 0))
        self.capacity = max(self.workers, cpus // max(1, self.threads))
        self.remote = ray.remote(num_cpus=self.threads, max_retries=0)(tracked_task)  # retries: ours (Retry)
        self.refs: dict = {}

    def _close(self) -> None:
        if self.started_here:
            self.ray.shutdown()

    def _start(self, task: dict):
        ref = self.remote.remote(task)
        self.refs[ref] = task
        return ref

    def _wait(self, handles: list, timeout: float) -> list[tuple[object, dict]]:
        ray = self.ray
        done, rest = ray.wait(handles, num_returns=1, timeout=timeout)
        if done and rest:
            done += ray.wait(rest, num_returns=len(rest), timeout=0)[0]
        out = []
        for ref in done:
            task = self.refs.pop(ref)
            try:
                result = ray.get(ref)
            except Exception as e:  # worker crash, OOM kill by Ray's memory monitor, ...
                out.append((ref, self._failure(task, e)))
                continue
            out.append((ref, result))
        return out

    def _failure(self, task: dict, e: Exception) -> dict:
        kind = type(e).__name__
        first = (str(e).strip().splitlines() or [""])[0][:200]
        if any(isinstance(e, getattr(self.ray.exceptions, n, ())) for n in LOST_RAY_ERRORS):
            return {"env_id": task["env_id"], "lost": f"Ray: {kind}"}
        result = {"env_id": task["env_id"], "status": "error", "stage": "worker",
                  "error": f"ray task failed: {kind}: {first}", "tmp_env": None}
        if isinstance(e, self.ray.exceptions.OutOfDiskError):  # the object store could not spill to its disk
            from ltrrie.core.disk import DiskFull

            folder = _ray_session_dir(self.ray) or "Ray's temporary folder"
            full = DiskFull(folder) if Path(folder).exists() else None
            result["error"] = f"Ray's object spill: {full}" if full else f"Ray's object spill: disk full ({first})"
            result["disk_full"] = {"folder": folder, "free_bytes": full.free if full else None}
        return result

    def _stop(self, running: dict) -> None:
        for ref in running:
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # pragma: no cover - already gone
                pass
            self.refs.pop(ref, None)


def _ray_session_dir(ray) -> Optional[str]:
    try:
        return ray._private.worker._global_node.get_session_dir_path()
    except Exception:  # pragma: no cover - a Ray without it
        return None


class InlineExecutor:
    """One task after the other in this process: a stage command with one worker (``--workers 1``, or one
    environment). No process to start, so a small environment takes no longer than its own work; the thread rule
    applies as in a worker, the memory cap does not, and a crash in native code ends the command."""

    name = "inline"

    def __init__(self, threads: int):
        self.threads = threads

    def run(self, tasks: list[dict], on_start: OnEvent, on_done: OnEvent, admit=None, on_retry=None) -> None:
        for task in tasks:
            refused = admit(task) if admit is not None else None
            if refused is not None:
                on_done(refused)
                continue
            on_start(task)
            on_done(run_task({**task, "threads": self.threads, "max_memory_gb": None}))


def make_executor(kind: str, workers: int, threads: int, address: str | None, retry: Optional[Retry] = None):
    """The executor ``kind``; ``retry``: how a task whose worker is lost runs again (None: it fails)."""
    if kind == "local":
        return LocalExecutor(workers, retry)
    if kind == "ray":
        return RayExecutor(workers, threads, address, retry)
    if kind == "inline":
        return InlineExecutor(threads)
    raise ValueError(f"unknown executor {kind!r}; known: local, ray, inline")
