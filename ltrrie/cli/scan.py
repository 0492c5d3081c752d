from __future__ import annotations

import os
import sys


def register(sub) -> None:
    p = sub.add_parser("scan", help="find every scene under ROOT (HM3D, MP3D, meshes), write BUILD/scenes/<env>/"
                                    "scene.json and BUILD/scan_report.jsonl")
    p.add_argument("root", help="folder with HM3D scene folders, MP3D scans and/or mesh files (mixed is fine)")
    p.add_argument("--out", required=True, help="build folder")
    p.add_argument("--source", default="auto", help="hm3d | mp3d | generic | a plug-in source | auto (default)")
    p.add_argument("--workers", type=int, default=min(4, os.cpu_count() or 1), help="scenes loaded in parallel")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.stages.scan import scan

    report = scan(args.root, args.out, source=args.source, workers=args.workers, quiet=args.quiet)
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
    return 1 if failed else 0
