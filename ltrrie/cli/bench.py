from __future__ import annotations

import importlib
import json
import os
import pkgutil
import sys


def register(sub) -> None:
    from ltrrie import bench

    p = sub.add_parser("bench", help="benchmarks that print JSON (each compares against the alternative a user would pick)")
    bsub = p.add_subparsers(dest="bench", metavar="NAME")
    for info in sorted(pkgutil.iter_modules(bench.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{bench.__name__}.{info.name}")
        bp = bsub.add_parser(info.name, help=getattr(mod, "HELP", ""))
        bp.add_argument("--json", action="store_true", help="print only the JSON result (default prints it too)")
        mod.add_arguments(bp)
        bp.set_defaults(func=lambda args, mod=mod: _run(mod, args))
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _run(mod, args) -> int:
    # Native libraries (Filament, Embree, Ray) print to file descriptor 1: send all of that to stderr while the
    # benchmark runs, so that stdout carries exactly one JSON document.
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        result = mod.run(args)
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)
    print(json.dumps(result, indent=None if args.json else 2))
    return 0
