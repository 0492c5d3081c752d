from __future__ import annotations

import json
from pathlib import Path

TARGETS_HELP = """\
targets: `paper` = the paper's 5,814 / 354 / 413 samples in 690 / 42 / 42 environments; val and test each
hold 40 HM3D scenes in 9 galleries (groups) plus 2 MP3D scans, as the lab's code (RelaX-Former) has them. Per-source
sample counts are not published; assumed: HM3D 183 (val) / 182 (test) from the lab's group sizes, MP3D the rest
(171 / 231). `scaled`: the paper's environment shares (42/774 for val and for test, at least 1 each) scaled to this
build, per source in proportion, sample counts free, train the rest. Or a JSON/YAML file:
  {"train": {"samples": N, "environments": K},            (optional: without it train takes every env left)
   "val":   {"samples": N, "environments": K, "sources": {"hm3d": {"samples": N, "environments": K, "groups": G},
                                                         ...}},
   "test":  {...}}
a missing or null count is not constrained. groups: a number G (the source's environments of that split in G
galleries of near-equal image counts, seeded), or the groups themselves: a list of lists of env ids or lab
environment ids (e.g. the HM3D scene hash), or of lab group ids such as "TEEsavR23oF-W7k2QWzBrFY"; listed
environments go to that split as given. Without groups each environment is its own gallery. split.json records the
groups (gallery_id = lab group id). Environments that fit no split (only with a train target) are
written with split null and listed as unused."""


DESCRIPTION = ("Join accepted annotations with their pairs into samples, then assign whole environments to train / "
               "val / test so that sample and environment counts (per split and per source in val/test) hit the "
               "targets exactly when reachable, else as close as possible (the report shows the difference). No "
               "environment is in two splits. Seeded and deterministic. Writes BUILD/samples.jsonl (every sample with "
               "its split) and BUILD/split.json (environments per split and source, targets, report).")


def register(sub) -> None:
    import argparse

    from ltrrie.cli._command import add_json_flag, command
    from ltrrie.core.options import add_flags
    from ltrrie.dataset.split import SplitOptions

    p = command(sub, "split", run, "assign whole environments to train/val/test with exact counts; writes "
                "samples.jsonl, split.json", ("build", "BUILD folder (reads pairs.jsonl)"), description=DESCRIPTION,
                epilog=TARGETS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--annotations", help="accepted annotations JSONL (`ltrrie annotate export`); "
                   "unset: BUILD/annotations.jsonl")
    add_flags(p, SplitOptions)
    add_json_flag(p, "split.json's report as JSON instead of a table")


def run(args) -> int:
    from ltrrie.core.options import from_args
    from ltrrie.dataset.split import SplitOptions, format_report, run_split

    o = from_args(args, SplitOptions)
    annotations = args.annotations or str(Path(args.build) / "annotations.jsonl")
    doc = run_split(args.build, annotations, o.targets, seed=o.seed)
    if args.json:
        print(json.dumps({"exact": doc["exact"], "report": doc["report"], "seconds": doc["seconds"]}))
    else:
        print(format_report(doc["report"]))
        print(f"wrote {Path(args.build) / 'samples.jsonl'} and {Path(args.build) / 'split.json'} "
              f"({doc['seconds']:.2f} s)")
    return 0
