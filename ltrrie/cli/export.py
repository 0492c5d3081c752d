from __future__ import annotations

import json

DESCRIPTION = """Export the samples of `ltrrie split` as a dataset folder. jsonl (always written: stats, eval and the
other formats use it): train/val/test.jsonl, val_/test_<source>.jsonl, galleries/, images/. lab: lab/data/, a drop-in
data/ folder for the DM2RM lab's RelaX-Former (databases, per-split and gallery files, images, ids.json; lab/README.md
lists their steps to run). hf: Parquet shards with embedded images + the dataset card's YAML header for
`datasets.load_dataset`. webdataset: tar shards. croissant: croissant.json (MLCommons Croissant 1.0). README.md
(dataset card with a datasheet) and export.json (manifest) are always written. The export is written to a hidden
temporary folder and renamed into place when complete."""  # --help folds the lines


def register(sub) -> None:
    from ltrrie.cli._command import add_json_flag, command
    from ltrrie.core.options import add_flags
    from ltrrie.dataset.export.driver import ExportOptions

    p = command(sub, "export", run, "export a split BUILD as a dataset: jsonl (always), lab, hf, webdataset, croissant",
                ("build", "BUILD folder (after `ltrrie split`)"), description=DESCRIPTION)
    p.add_argument("--out", required=True, help="DATASET folder to (re)create")
    add_flags(p, ExportOptions)
    add_json_flag(p, "the manifest as JSON")


def run(args) -> int:
    from ltrrie.core.options import from_args
    from ltrrie.dataset.export.driver import ExportOptions, export, parse_formats

    manifest = export(args.build, args.out, parse_formats(from_args(args, ExportOptions).formats))
    if args.json:
        print(json.dumps(manifest))
    else:
        c = manifest["counts"]
        print(f"exported {args.out} ({', '.join(manifest['formats'])}): " + ", ".join(
            f"{s} {d['instructions']} instructions / {d['environments']} envs / {d['images']} images"
            for s, d in c.items()))
    return 0
