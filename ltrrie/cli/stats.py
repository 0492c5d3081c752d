from __future__ import annotations

import json
from pathlib import Path


def register(sub) -> None:
    from ltrrie.dataset.stats import WORD_RULE

    p = sub.add_parser(
        "stats", help="dataset figures (instructions, images, environments, vocabulary, words) beside the paper's",
        description="Figures of an exported dataset beside the paper's LTRRIE-FC figures (6,581 instructions / 7,148 "
        "images / 774 environments / vocabulary 2,491 / 103,263 words / 15.69 words per instruction), counted as the "
        "lab's statistics script counts: counts per split and source, class histograms of targets and receptacles, "
        f"and a PNG histogram of instruction lengths. Word rule: {WORD_RULE}.")
    p.add_argument("dataset", help="DATASET folder (`ltrrie export`)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--png", help="histogram picture path; unset: DATASET/stats/instruction_lengths.png")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.dataset.export.dataset import read_records
    from ltrrie.dataset.split import SPLITS
    from ltrrie.dataset.stats import compute, format_table, histogram_png

    recs = {s: read_records(args.dataset, s) for s in SPLITS}
    st = compute(recs)
    png = Path(args.png) if args.png else Path(args.dataset) / "stats" / "instruction_lengths.png"
    histogram_png(st["instruction_lengths"], png)
    st["histogram_png"] = str(png)
    if args.json:
        print(json.dumps(st))
    else:
        print(format_table(st))
        print(f"histogram of instruction lengths: {png}")
    return 0
