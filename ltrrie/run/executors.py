"""Executors run environment tasks and report each result as it arrives.

``local``: one fresh worker process per environment (forkserver), at most ``workers`` at a time. A worker that
dies (out of memory, segfault in native code) fails only its environment. ``ray``: one Ray task per environment,
on a local instance or a cluster (``ray_address``); BUILD must then be on storage all nodes share. ``inline``: the
tasks one after the other in this process (the stage commands with one worker).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
from multiprocessing.connection import wait
from typing import Callable

from ltrrie.core.errors import require
from ltrrie.run.worker import child_main, run_task

OnEvent = Callable[[dict], None]


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover
        return max(1, os.cpu_count() or 1)


def threads_for(workers: int, threads_per_worker: int | None) -> int:
    return threads_per_worker or max(1, default_workers() // max(1, workers))


class LocalExecutor:
    name = "local"

    def __init__(self, workers: int):
        self.workers = max(1, workers)
        self.ctx = mp.get_context("forkserver")
        try:
            self.ctx.set_forkserver_preload(["ltrrie.run.worker", "numpy"])
        except Exception:  # pragma: no cover
            pass

    def run(self, tasks: list[dict], on_start: OnEvent, on_done: OnEvent) -> None:
        pending = list(tasks)
        running: dict = {}  # sentinel -> (proc, conn, task)
        try:
            while pending or running:
                while pending and len(running) < self.workers:
                    task = pending.pop(0)
                    parent_conn, child_conn = self.ctx.Pipe(duplex=False)
                    proc = self.ctx.Process(target=child_main, args=(task, child_conn), daemon=False,
                                            name=f"ltrrie-{task['env_id']}")
                    proc.start()
                    child_conn.close()
                    running[proc.sentinel] = (proc, parent_conn, task)
                    on_start(task)
                ready = wait(list(running.keys()) + [c for _, c, _ in running.values()], timeout=1.0)
                for key in list(running.keys()):
                    proc, conn, task = running[key]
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
                        why = "killed by SIGKILL (out of memory?)" if code == -signal.SIGKILL else f"exit code {code}"
                        result = {"env_id": task["env_id"], "status": "error", "stage": "worker",
                                  "error": f"worker process died: {why}", "tmp_env": None}
                    conn.close()
                    del running[key]
                    on_done(result)
        finally:
            for proc, conn, _ in running.values():
                proc.kill()
                proc.join(timeout=5)


class RayExecutor:
    name = "ray"

    def __init__(self, workers: int, threads: int, address: str | None):
        self.ray = require("ray", "ray", "--executor ray")
        self.workers, self.threads, self.address = workers, threads, address

    def run(self, tasks: list[dict], on_start: OnEvent, on_done: OnEvent) -> None:
        ray = self.ray
        started_here = False
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, log_to_driver=False)
            else:
                ray.init(num_cpus=self.workers * self.threads, include_dashboard=False, log_to_driver=False,
                         configure_logging=False)
            started_here = True
        try:
            remote = ray.remote(num_cpus=self.threads, max_retries=0)(run_task)
            futures = {}
            for task in tasks:
                futures[remote.remote(task)] = task
                on_start(task)
            while futures:
                done, _ = ray.wait(list(futures.keys()), num_returns=1)
                for ref in done:
                    task = futures.pop(ref)
                    try:
                        result = ray.get(ref)
                    except Exception as e:  # worker crash, OOM kill by Ray's memory monitor, ...
                        result = {"env_id": task["env_id"], "status": "error", "stage": "worker",
                                  "error": f"ray task failed: {type(e).__name__}: {e}", "tmp_env": None}
                    on_done(result)
        finally:
            if started_here:
                ray.shutdown()


class InlineExecutor:
    """One task after the other in this process: a stage command with one worker (``--workers 1``, or one
    environment). No process to start, so a small environment takes no longer than its own work; the thread rule
    applies as in a worker, the memory cap does not, and a crash in native code ends the command."""

    name = "inline"

    def __init__(self, threads: int):
        self.threads = threads

    def run(self, tasks: list[dict], on_start: OnEvent, on_done: OnEvent) -> None:
        for task in tasks:
            on_start(task)
            on_done(run_task({**task, "threads": self.threads, "max_memory_gb": None}))


def make_executor(kind: str, workers: int, threads: int, address: str | None):
    if kind == "local":
        return LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(workers, threads, address)
    if kind == "inline":
        return InlineExecutor(threads)
    raise ValueError(f"unknown executor {kind!r}; known: local, ray, inline")
