from __future__ import annotations

import os
import sys


def register(sub) -> None:
    from ltrrie.cli._command import command
    from ltrrie.cli._per_env import add_env_flags, add_rerun_flag
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import SceneRoot

    p = command(sub, "scan", run, "find every scene under ROOT (HM3D, MP3D, meshes), write BUILD/scenes/<env>/"
                "scene.json and BUILD/scan_report.jsonl",
                ("root", "folder with HM3D scene folders, MP3D scans and/or mesh files (mixed is fine)"),
                description="--source, --connectivity and --semantics are the keys of a `scenes:` entry of the config.")
    p.add_argument("--out", required=True, help="build folder")
    add_flags(p, SceneRoot, ["source", "connectivity", "semantics"])
    add_env_flags(p, "scenes (env ids)")
    add_rerun_flag(p)


def _record(args: tuple) -> tuple:
    """What a scan's hash covers (its marker's options): the source, its files (names, sizes, times), the labels
    switch and the code version; no seed."""
    from ltrrie import __version__
    from ltrrie.run.sources import fingerprint, ref_to_dict

    _, _, ref, semantics = args
    return {"source": ref.source, "files": fingerprint(ref_to_dict(ref)), "semantics": semantics,
            "version": __version__}, None


def run(args) -> int:
    from ltrrie.cli._command import out_folder
    from ltrrie.cli._per_env import workers
    from ltrrie.core.options import from_args
    from ltrrie.run.config import SceneRoot
    from ltrrie.run.per_env import BAD_INPUT, FAILED, run_in_place
    from ltrrie.stages.scan import scan

    opts = from_args(args, SceneRoot, {"root": args.root})
    out_folder(args.out)
    n = workers(args)

    def load(refs, out, semantics):  # each scene in a worker process, in place, as the other stage commands
        by_env = {r.env_id: r for r in refs if not args.env or r.env_id in args.env}
        results = run_in_place("scan", "ltrrie.stages.scan:scan_env", lambda e: (out, e, by_env[e], semantics),
                               list(by_env), out, record_of=_record, worked=lambda line: line["status"] == "ok",
                               rerun_after=args.rerun_after, workers=n, quiet=args.quiet)
        return [r["counts"] if r["status"] == "ok" else  # the worker died: no line of its own
                {"env_id": r["env_id"], "source": by_env[r["env_id"]].source, "path": str(by_env[r["env_id"]].path),
                 "status": "error", "error": {"file": str(by_env[r["env_id"]].path), "line": None,
                                              "reason": r["error"]},
                 "bad_input": bool(r.get("bad_input")), "triangles": 0, "objects": 0, "unmapped": []}
                for r in results]

    report = scan(args.root, args.out, source=opts.source, semantics=opts.semantics, run=load,
                  connectivity=opts.connectivity)
    failed = [r for r in report if r["status"] != "ok"]
    for r in report:
        if r["status"] == "ok":
            msg = f"ok     {r['env_id']}: {r['triangles']} triangles, {r['objects']} objects, {r['floors']} floors"
            if r["unmapped"]:
                msg += f", {len(r['unmapped'])} unmapped raw names"
            print(msg)
            for w in r["warnings"]:
                print(f"       warning: {w}", file=sys.stderr)
        else:
            e = r["error"]
            where = e["file"] if e.get("line") is None else f"{e['file']}:{e['line']}"
            print(f"error  {r['env_id']}: {where}: {e['reason']}")
    print(f"{len(report)} scenes: {len(report) - len(failed)} ok, {len(failed)} failed; report in "
          f"{os.path.join(args.out, 'scan_report.jsonl')}")
    if not failed:
        return 0
    return BAD_INPUT if any(r.get("bad_input") for r in failed) else FAILED
