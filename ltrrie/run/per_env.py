"""One function over the environments of a build, through the runner's executors: what every stage command
(``ltrrie scan``, ``viewpoints``, ``render``, ``detect``, ``filter``, ``pair``, ``preview``) runs.

Each environment is one task of :class:`~ltrrie.run.executors.LocalExecutor` (a fresh worker process, at most
``workers`` at a time, ``cores // workers`` threads each, as ``ltrrie build``; with one worker, of the
:class:`~ltrrie.run.executors.InlineExecutor`: one after the other in this process), shown by the build's progress
display. A failed environment is reported and the others go on; :func:`exit_code` says what went wrong.

A stage command writes beside the old outputs and swaps them in (:func:`run_in_place`), as the build does: the
environment's folder is copied as hard links into ``BUILD/.work/<env>.<nonce>/`` (the stage's own outputs left out),
the stage runs there, and only when it worked is the copy, with its marker updated
(:mod:`ltrrie.run.markers`), renamed into ``BUILD/scenes/<env>/``. A refused or failed stage leaves the folder as
it was. Before anything runs, a stage whose input stage was run again since (the marker's hashes) is refused:
"views are from an older viewpoints.jsonl: run `ltrrie render` again"; ``rerun_after`` runs the stages after it
again, each with the options it last ran with, in the same copy.
"""
from __future__ import annotations

import os
import shutil
import sys
import time
import uuid
from pathlib import Path
from typing import Callable, Optional

from ltrrie.run.executors import default_workers, make_executor, threads_for

BAD_INPUT, FAILED = 2, 1  # the CLI's exit codes


def plan(n_tasks: int, workers: Optional[int] = None, threads_per_worker: Optional[int] = None) -> tuple[int, int]:
    """(workers, threads per worker): ``workers`` or the number of cores, at most one per task; threads
    ``cores // workers`` unless given (the build's rule, :func:`~ltrrie.run.executors.threads_for`)."""
    n = max(1, min(workers or default_workers(), max(1, n_tasks)))
    return n, threads_for(n, threads_per_worker)


def refusal(env_id: str, stage: str, error: str) -> dict:
    """The result of an environment a stage did not run on: its input is bad (exit code 2)."""
    return {"env_id": env_id, "status": "error", "stage": stage, "error": error, "bad_input": True, "seconds": 0.0}


def run_per_env(stage: str, func: str, args_of: Callable[[str], tuple], env_ids: list[str], *,
                workers: Optional[int] = None, quiet: bool = False, on_result: Optional[Callable[[dict], None]] = None,
                max_memory_gb: Optional[float] = None, refused: Optional[dict[str, dict]] = None,
                settle: Optional[Callable[[dict], dict]] = None) -> list[dict]:
    """Call ``func`` (``"module:function"``) with ``args_of(env_id)`` for every environment, each in a worker
    process; returns one result per environment in ``env_ids`` order (``status`` ok with the function's return
    value as ``counts``, or error with ``error`` and ``bad_input``). ``refused``: results of environments not to
    run (reported as failed); ``settle(result)`` sees each result first and returns the one to report;
    ``on_result`` sees each ok one as it arrives. Errors are also printed as ``<env>: error: <message>``, with a
    count at the end."""
    from ltrrie.run.display import BuildDisplay
    from ltrrie.run.runner import RunResult

    refused = refused or {}
    todo = [e for e in env_ids if e not in refused]
    n, threads = plan(len(todo), workers)
    tasks = [{"job": "call", "stage": stage, "env_id": e, "func": func, "args": tuple(args_of(e)), "threads": threads,
              "max_memory_gb": max_memory_gb, "first_stage": stage} for e in todo]
    display = BuildDisplay(quiet=quiet)
    results: list[dict] = []
    t0 = time.time()

    def on_done(result: dict) -> None:
        if settle is not None:
            result = settle(result)
        results.append(result)
        if result.get("status") != "ok":
            print(f"{result['env_id']}: error: {result.get('error')}", file=sys.stderr)
        elif on_result is not None:
            on_result(result)
        counts = result.get("counts")
        display.done({**result, "counts": counts if isinstance(counts, dict) else {}})

    kind = "inline" if n == 1 else "local"  # one worker: no process to start
    display.begin(total=len(env_ids), skipped=0, workers=n, threads=threads, executor=kind)
    try:
        for e in env_ids:
            if e in refused:
                on_done(refused[e])
        if tasks:
            make_executor(kind, n, threads, None).run(tasks, display.started, on_done)
    finally:
        display.stop()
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


# -- in place: beside the old outputs, swapped in --------------------------------------------------------------


def copy_as_links(src: Path, dst: Path, leave_out=()) -> None:
    """``dst`` = ``src``'s files as hard links, less the marker and the files matching the globs ``leave_out``
    (the outputs the stage is about to make; relative to ``src``). The stages replace files, never write into one."""
    from ltrrie.core.io import link_tree
    from ltrrie.run.markers import MARKER

    link_tree(src, dst, {MARKER} | {p.relative_to(src).as_posix() for pattern in leave_out for p in src.glob(pattern)})


def run_chain(func: str, args: tuple, then: tuple = ()) -> dict:
    """In a worker: ``func(*args)``, then each later stage of ``then`` (``(name, options as JSON, seed)``, the
    options it last ran with) on the same BUILD and environment (``args[:2]``); returns the first one's counts and
    the others'."""
    import importlib

    from ltrrie.run.stages import STAGES

    mod, attr = func.split(":")
    counts = getattr(importlib.import_module(mod), attr)(*args)
    after = {}
    for name, options, seed in then:
        stage = next(s for s in STAGES if s.name == name)
        after[name] = stage.load_func()(args[0], args[1], stage.make_options(options or {}), seed or 0)
    return {"counts": counts, "after": after}


def run_in_place(stage: str, func: str, args_of: Callable[[str], tuple], env_ids: list[str], build, *,
                 folder_of: Optional[Callable[[str], Path]] = None, record_of: Optional[Callable] = None,
                 worked: Optional[Callable[[object], bool]] = None, rerun_after: bool = False,
                 workers: Optional[int] = None, quiet: bool = False,
                 on_result: Optional[Callable[[dict], None]] = None) -> list[dict]:
    """A stage command's :func:`run_per_env`, each environment's outputs written beside its old ones and swapped
    in when the stage worked (the module docstring).

    ``args_of(env_id)``: the stage function's arguments, the BUILD folder and the env id first (a stage's
    ``f(build, env_id, opts, seed)``); it runs on the private copy's BUILD instead. ``record_of(args)``: (options as
    JSON, seed) for its hash in the marker (default: ``args[2]``, a pydantic model, and ``args[3]`` where given).
    ``worked(counts)``: whether the outputs are to be swapped in (default: it returned). ``folder_of(env_id)``:
    a stage that writes a folder of its own instead of the environment's (preview, no marker): it gets a fresh
    one beside that folder, as the argument equal to ``folder_of(env_id)``."""
    from ltrrie.core import layout
    from ltrrie.core.io import replace_dir, restore_parked, write_json
    from ltrrie.run import markers

    build = Path(build)
    chained = stage in markers.ORDER
    refused: dict[str, dict] = {}
    prepared: dict[str, dict] = {}  # env -> its private copy (_prepare) and marker
    for env_id in env_ids:
        env = layout.env_dir(build, env_id)
        final = env if folder_of is None else Path(folder_of(env_id))
        restore_parked(final, park=(build if folder_of is None else final.parent) / layout.WORK_DIR)
        marker = (markers.read(env) or markers.adopt(env)) if env.is_dir() else None
        args = tuple(args_of(env_id))
        if marker is not None:
            problem = markers.stale(marker, stage if chained else None)
            if problem:
                refused[env_id] = refusal(env_id, stage, f"{env / markers.MADE[problem[0]][1]}: "
                                          f"{markers.stale_message(marker, *problem)}")
                continue
        then = []
        if rerun_after and chained and marker is not None:
            ran = markers.runs(marker)
            missing = [s for s in markers.later(marker, stage) if (ran.get(s) or {}).get("options") is None]
            if missing:
                refused[env_id] = refusal(env_id, stage, f"{env / markers.MARKER}: --rerun-after: the options "
                                          f"{', '.join(missing)} last ran with are not recorded (made by an older "
                                          f"ltrrie or outside it): run {', '.join(missing)} yourself after {stage}")
                continue
            then = [(s, ran[s]["options"], ran[s].get("seed")) for s in markers.later(marker, stage)]
        try:
            prepared[env_id] = {**_prepare(build, env_id, env, stage, args, then, folder_of), "marker": marker}
        except OSError as e:  # e.g. no space left for the copy: this environment fails, as it was
            refused[env_id] = {**refusal(env_id, stage, f"{type(e).__name__}: {e}"), "bad_input": False}

    def record(env_id: str, p: dict) -> None:
        from ltrrie.run.worker import env_counts

        options, seed = (record_of or _record)(p["args"])
        marker = markers.record(p["marker"] or {"env_id": env_id}, stage, options, seed)
        for name, opts, s in p["then"]:
            marker = markers.record(marker, name, opts, s)
        was = p["marker"] or {}
        stale = [s for s in markers.later(marker, stage) if markers.stale(marker, s, only=True)
                 and not markers.stale(was, s, only=True)]
        if stale:  # what this run made stale: the next stage command refuses it
            print(f"{env_id}: the {' and '.join(markers.MADE[s][0] for s in stale)} are now from an older "
                  f"{markers.MADE[stage][1]}: run `ltrrie {stale[0]}` again (and the stages after it), or {stage} "
                  f"with --rerun-after", file=sys.stderr)
        marker["counts"] = env_counts(p["tmp"])
        write_json(p["tmp"] / markers.MARKER, marker)

    def settle(result: dict) -> dict:
        p = prepared.get(result["env_id"])
        if p is None:  # refused: nothing was made
            return result
        try:
            if result.get("status") != "ok":  # name the files where they are, not in the private copy
                result = {**result, **{k: result[k].replace(str(p["tmp"]), str(p["final"]))
                                       for k in ("error", "traceback") if isinstance(result.get(k), str)}}
            else:
                out = result["counts"]
                result = {**result, "counts": out["counts"], "after": out["after"]}
                if worked is not None and not worked(result["counts"]):
                    result = {**result, "worked": False}  # ran, and failed in its own terms (a scene's scan)
                else:
                    if folder_of is None:
                        record(result["env_id"], p)
                    replace_dir(p["tmp"], p["final"], park=p["tmp_root"].parent)
                    if result["after"] and not quiet:
                        print(f"{result['env_id']}: then ran again: {', '.join(result['after'])}", file=sys.stderr)
        except Exception as e:  # the swap failed: the old folder is still in place
            result = {**result, "status": "error", "error": f"{type(e).__name__}: {e}", "bad_input": False}
        finally:
            shutil.rmtree(p["tmp_root"], ignore_errors=True)
            _remove_if_empty(p["tmp_root"].parent)
        return result

    try:
        results = run_per_env(stage, "ltrrie.run.per_env:run_chain",
                              lambda e: (func, prepared[e]["args"], prepared[e]["then"]), env_ids, workers=workers,
                              quiet=quiet, on_result=on_result, refused=refused, settle=settle)
    finally:  # interrupted: the copies not swapped in go (the folders are as they were)
        for p in prepared.values():
            shutil.rmtree(p["tmp_root"], ignore_errors=True)
            _remove_if_empty(p["tmp_root"].parent)
    if any("pair" in (r.get("after") or {}) for r in results):
        from ltrrie.run.runner import merge_pairs

        merge_pairs(build, layout.env_ids(build))
    return results


INGESTS = ("scan", "render")  # what an ingest makes in the marker's terms: the scene and its views


def ingest_in_place(build, env_id: str, ingest: Callable[[Path], Path]) -> Path:
    """``ltrrie ingest`` as a stage command: ``ingest(private_build)`` writes the environment into
    ``BUILD/.work/<env>.<nonce>/``; the later stages' outputs of the environment there now (detections, candidates,
    pairs) are linked beside it, the marker records the ingest (the scene and the views, hashed by their bytes: the
    same views again leave the detections valid, other views make them stale, so `filter` refuses them until
    `detect` runs), and the folder is swapped in."""
    import hashlib

    from ltrrie.core import layout
    from ltrrie.core.io import replace_dir, restore_parked, write_json
    from ltrrie.run import markers
    from ltrrie.run.worker import env_counts

    build = Path(build)
    env = layout.env_dir(build, env_id)
    park = build / layout.WORK_DIR
    restore_parked(env, park=park)
    tmp_root = park / f"{env_id}.{uuid.uuid4().hex[:8]}"
    try:
        new = Path(ingest(tmp_root))
        digest = hashlib.sha256()
        for f in sorted(p for p in new.rglob("*") if p.is_file()):
            digest.update(f"{f.relative_to(new).as_posix()}\0{f.stat().st_size}\0".encode() + f.read_bytes())
        old = (markers.read(env) or markers.adopt(env)) if env.is_dir() else {}
        later = markers.ORDER[markers.ORDER.index(INGESTS[-1]) + 1:]  # the stages after the views, as they ran
        marker = {**{k: v for k, v in old.items() if k != "adopted"}, "env_id": env_id,
                  "stage_hashes": {s: h for s, h in (old.get("stage_hashes") or {}).items() if s in later},
                  "stage_runs": {s: r for s, r in markers.runs(old).items() if s in later}}
        for stage in INGESTS:
            marker = markers.record(marker, stage, {"ingested": digest.hexdigest()[:16]}, None)
        for stage in later:
            if stage in marker["stage_hashes"]:
                for p in (p for pattern in markers.OUTPUTS[stage] for p in env.glob(pattern)):
                    (new / p.relative_to(env)).parent.mkdir(parents=True, exist_ok=True)
                    os.link(p, new / p.relative_to(env))
        marker["counts"] = env_counts(new)
        write_json(new / markers.MARKER, marker)
        return replace_dir(new, env, park=park)
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
        _remove_if_empty(park)


def _prepare(build: Path, env_id: str, env: Path, stage: str, args: tuple, then: list, folder_of) -> dict:
    """The private copy an environment's stage runs in: ``BUILD/.work/<env>.<nonce>/scenes/<env>/`` (the
    environment's files as hard links, less the outputs of the stages about to run), or for a stage with a folder of
    its own an empty ``<folder's parent>/.work/<env>.<nonce>/<name>/``; the stage's arguments pointed at it."""
    from ltrrie.core import layout
    from ltrrie.run import markers

    nonce = uuid.uuid4().hex[:8]
    final = env if folder_of is None else Path(folder_of(env_id))
    tmp_root = (build if folder_of is None else final.parent) / layout.WORK_DIR / f"{env_id}.{nonce}"
    tmp = layout.env_dir(tmp_root, env_id) if folder_of is None else tmp_root / final.name
    try:
        if folder_of is None and env.is_dir():
            copy_as_links(env, tmp, [p for s in [stage] + [t[0] for t in then] for p in markers.OUTPUTS.get(s, ())])
        else:
            tmp.mkdir(parents=True)
    except OSError:
        shutil.rmtree(tmp_root, ignore_errors=True)
        raise
    args = (tmp_root,) + args[1:] if folder_of is None else tuple(tmp if a == final else a for a in args)
    return {"tmp_root": tmp_root, "tmp": tmp, "final": final, "then": then, "args": args}


def _record(args: tuple) -> tuple:
    """(options as JSON, seed) of a stage function's arguments ``(build, env_id, opts[, seed])``."""
    opts = args[2] if len(args) > 2 else None
    return (opts.model_dump(mode="json") if hasattr(opts, "model_dump") else opts), (args[3] if len(args) > 3 else None)


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:
        pass
