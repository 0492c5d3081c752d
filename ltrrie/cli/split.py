from __future__ import annotations

import json
from pathlib import Path

TARGETS_HELP = """\
targets: `paper` (default) = the paper's 5,814 / 354 / 413 samples in 690 / 42 / 42 environments, with val and test
split per source as HM3D 261 samples / 31 envs + MP3D 93 / 11 (val) and HM3D 236 / 24 + MP3D 177 / 18 (test): the
MP3D environment counts are the standard Matterport3D val/test sizes, sample counts proportional (the paper does not
publish this breakdown). `scaled`: the paper's environment shares (42/774 for val and for test, at least 1 each)
scaled to this build, per source in proportion, sample counts free, train the rest. Or a JSON/YAML file:
  {"train": {"samples": N, "environments": K},            (optional: without it train takes every env left)
   "val":   {"samples": N, "environments": K, "sources": {"hm3d": {"samples": N, "environments": K}, ...}},
   "test":  {...}}
a missing or null count is not constrained. Environments that fit no split (only with a train target) are
written with split null and listed as unused."""


def register(sub) -> None:
    import argparse

    p = sub.add_parser(
        "split", help="assign whole environments to train/val/test with exact counts; writes samples.jsonl, split.json",
        description="Join accepted annotations with their pairs into samples, then assign whole environments to "
        "train / val / test so that sample and environment counts (per split and per source in val/test) hit the "
        "targets exactly when reachable, else as close as possible (the report shows the difference). No "
        "environment is in two splits. Seeded and deterministic. Writes BUILD/samples.jsonl (every sample with its "
        "split) and BUILD/split.json (environments per split and source, targets, report).",
        epilog=TARGETS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("build", help="BUILD folder (reads pairs.jsonl)")
    p.add_argument("--annotations", help="accepted annotations JSONL (`ltrrie annotate export`); "
                   "default BUILD/annotations.jsonl")
    p.add_argument("--targets", default="paper", help="`paper` (default), `scaled` or a JSON/YAML targets file "
                   "(see below)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print split.json's report as JSON instead of a table")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.dataset.split import format_report, run_split

    annotations = args.annotations or str(Path(args.build) / "annotations.jsonl")
    doc = run_split(args.build, annotations, args.targets, seed=args.seed)
    if args.json:
        print(json.dumps({"exact": doc["exact"], "report": doc["report"], "seconds": doc["seconds"]}))
    else:
        print(format_report(doc["report"]))
        print(f"wrote {Path(args.build) / 'samples.jsonl'} and {Path(args.build) / 'split.json'} "
              f"({doc['seconds']:.2f} s)")
    return 0
