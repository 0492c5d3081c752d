from __future__ import annotations

import json
from pathlib import Path

TARGETS_HELP = """\
targets: `paper` = the paper's 5,814 / 354 / 413 samples in 690 / 42 / 42 environments (published); val and test
each hold 40 HM3D scenes in 9 galleries (groups) of 2-6 scenes plus 2 MP3D scans, as the lab's code (RelaX-Former)
has them. Per-source sample counts are not published; assumed: HM3D 183 (val) / 182 (test) from the lab's group
sizes, MP3D the rest (171 / 231). `scaled`: the paper's environment shares (42/774 for val and for test, at least 1
each) scaled to this build, per source in proportion, HM3D in groups of 2-6 as in the lab's code, sample counts
free, train the rest. Or a JSON/YAML file:
  {"train": {"samples": N, "environments": K},            (optional: without it train takes every env left)
   "val":   {"samples": N, "environments": K,
             "sources": {"hm3d": {"samples": N, "environments": K, "groups": G, "group_size": [MIN, MAX]}, ...}},
   "test":  {...}}
a missing or null count is not constrained; sources are hm3d, mp3d, generic, robot. Priorities: (a) the split
totals (samples, environments; the sources' sums when a split gives only sources) exact whenever reachable; (b) the
structure (environments per source, groups and their sizes) whenever reachable with (a); (c) the per-source sample
counts, a preference: as close as (a) and (b) allow. The report says which held and by how much each missed;
`exact` = (a) and (b) held. groups: a number G (the source's environments of that split in G galleries of
near-equal image counts, seeded; group_size [MIN, MAX] environments each, MAX may be null, default no bounds), or
the groups themselves: a list of lists of env ids or lab environment ids (e.g. the HM3D scene hash), or of lab group
ids such as "TEEsavR23oF-W7k2QWzBrFY"; listed environments go to that split as given. Without groups each
environment is its own gallery. split.json records the groups (gallery_id = lab group id). Environments that fit no
split (only with a train target) are written with split null and listed as unused."""


DESCRIPTION = ("Join accepted annotations with their pairs into samples, then assign whole environments to train / "
               "val / test so that the sample and environment counts of each split hit the targets exactly when "
               "reachable, then the per-source structure (environments, galleries), then the per-source sample "
               "counts as close as those allow (the report shows each difference). No environment is in two "
               "splits. Seeded and deterministic. Writes BUILD/samples.jsonl (every sample with its split) and "
               "BUILD/split.json (environments per split and source, groups, targets, report).")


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
