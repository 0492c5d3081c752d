"""One function over the environments of a build, through the runner's executors: what every stage command
(``ltrrie scan``, ``viewpoints``, ``render``, ``detect``, ``filter``, ``pair``, ``preview``) runs.

Each environment is one task of :class:`~ltrrie.run.executors.LocalExecutor` (a fresh worker process, at most
``workers`` at a time, ``cores // workers`` threads each, as ``ltrrie build``; with one worker, of the
:class:`~ltrrie.run.executors.InlineExecutor`: one after the other in this process), shown by the build's progress
display. A failed environment is reported and the others go on; :func:`exit_code` says what went wrong.
"""
from __future__ import annotations

import sys
import time
from typing import Callable, Optional

from ltrrie.run.executors import default_workers, make_executor, threads_for

BAD_INPUT, FAILED = 2, 1  # the CLI's exit codes


def plan(n_tasks: int, workers: Optional[int] = None, threads_per_worker: Optional[int] = None) -> tuple[int, int]:
    """(workers, threads per worker): ``workers`` or the number of cores, at most one per task; threads
    ``cores // workers`` unless given (the build's rule, :func:`~ltrrie.run.executors.threads_for`)."""
    n = max(1, min(workers or default_workers(), max(1, n_tasks)))
    return n, threads_for(n, threads_per_worker)


def run_per_env(stage: str, func: str, args_of: Callable[[str], tuple], env_ids: list[str], *,
                workers: Optional[int] = None, quiet: bool = False, on_result: Optional[Callable[[dict], None]] = None,
                max_memory_gb: Optional[float] = None) -> list[dict]:
    """Call ``func`` (``"module:function"``) with ``args_of(env_id)`` for every environment, each in a worker
    process; returns one result per environment in ``env_ids`` order (``status`` ok with the function's return
    value as ``counts``, or error with ``error`` and ``bad_input``). ``on_result`` sees each as it arrives.
    Errors are also printed as ``<env>: error: <message>``, with a count at the end."""
    from ltrrie.run.display import BuildDisplay
    from ltrrie.run.runner import RunResult

    n, threads = plan(len(env_ids), workers)
    tasks = [{"job": "call", "stage": stage, "env_id": e, "func": func, "args": tuple(args_of(e)), "threads": threads,
              "max_memory_gb": max_memory_gb, "first_stage": stage} for e in env_ids]
    display = BuildDisplay(quiet=quiet)
    results: list[dict] = []
    t0 = time.time()

    def on_done(result: dict) -> None:
        results.append(result)
        if result.get("status") != "ok":
            print(f"{result['env_id']}: error: {result.get('error')}", file=sys.stderr)
        elif on_result is not None:
            on_result(result)
        counts = result.get("counts")
        display.done({**result, "counts": counts if isinstance(counts, dict) else {}})

    kind = "inline" if n == 1 else "local"  # one worker: no process to start
    display.begin(total=len(tasks), skipped=0, workers=n, threads=threads, executor=kind)
    try:
        if tasks:
            make_executor(kind, n, threads, None).run(tasks, display.started, on_done)
    finally:
        if display.live is not None and display.live.is_started:
            display.live.stop()
    order = {e: i for i, e in enumerate(env_ids)}
    results.sort(key=lambda r: order.get(r["env_id"], len(order)))
    display.finish(RunResult(results=results, seconds=time.time() - t0))
    failed = [r for r in results if r.get("status") != "ok"]
    if failed:
        print(f"{stage}: {len(failed)} of {len(env_ids)} environment(s) failed: "
              f"{', '.join(r['env_id'] for r in failed)}", file=sys.stderr)
    return results


def exit_code(results: list[dict]) -> int:
    """0 when every environment worked; 2 when one had bad input (its error names the file); else 1."""
    failed = [r for r in results if r.get("status") != "ok"]
    if not failed:
        return 0
    return BAD_INPUT if any(r.get("bad_input") for r in failed) else FAILED
