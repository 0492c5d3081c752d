from __future__ import annotations

import json
from pathlib import Path

DESCRIPTION = """Figures of an exported dataset beside the paper's LTRRIE-FC figures (6,581 instructions / 7,148
images / 774 environments / vocabulary 2,491 / 103,263 words / 15.69 words per instruction), counted as the lab's
statistics script counts: counts per split and source, class histograms of targets and receptacles, and a PNG
histogram of instruction lengths."""  # --help folds the lines


def register(sub) -> None:
    from ltrrie.cli._command import add_json_flag, command
    from ltrrie.dataset.stats import WORD_RULE

    p = command(sub, "stats", run, "dataset figures (instructions, images, environments, vocabulary, words) beside the "
                "paper's", ("dataset", "DATASET folder (`ltrrie export`)"),
                description=f"{DESCRIPTION} Word rule: {WORD_RULE}.")
    add_json_flag(p, "the figures as JSON")
    p.add_argument("--png", help="histogram picture path; unset: DATASET/stats/instruction_lengths.png")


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
