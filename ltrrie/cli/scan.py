from __future__ import annotations

import os
import sys


def register(sub) -> None:
    p = sub.add_parser("scan", help="find every scene under ROOT (HM3D, MP3D, meshes), write BUILD/scenes/<env>/"
                                    "scene.json and BUILD/scan_report.jsonl")
    p.add_argument("root", help="folder with HM3D scene folders, MP3D scans and/or mesh files (mixed is fine)")
    p.add_argument("--out", required=True, help="build folder")
    p.add_argument("--source", default="auto", help="hm3d | mp3d | mp3d-panoramas | generic | a plug-in source | "
                   "auto (default; MP3D scans with matterport_skybox_images/ are read as mp3d-panoramas)")
    p.add_argument("--connectivity", default=None, metavar="DIR",
                   help="mp3d-panoramas: the folder of the <scan>_connectivity.json files (the Matterport3DSimulator's "
                   "connectivity/); default: a connectivity/ folder beside the scans or above them")
    p.add_argument("--no-semantics", action="store_true",
                   help="load the scenes as if they had no object labels (no objects, no instance ids; config "
                   "scenes[].semantics: false), e.g. to measure the geometry aim and 3D instances against the labels")
    p.add_argument("--workers", type=int, default=min(4, os.cpu_count() or 1), help="scenes loaded in parallel")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.stages.scan import scan

    report = scan(args.root, args.out, source=args.source, workers=args.workers, quiet=args.quiet,
                  semantics=not args.no_semantics, connectivity=args.connectivity)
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
