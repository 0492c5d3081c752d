from __future__ import annotations


def register(sub) -> None:
    from ltrrie.cli._command import command

    p = command(sub, "export-coco", run, "COCO detection JSON of the kept detections (candidates.jsonl)",
                ("build", "the BUILD folder"))
    p.add_argument("--out", required=True, help="the JSON file to write")
    p.add_argument("--env", nargs="*", default=None, metavar="E", help="only these environments")


def run(args) -> int:
    from ltrrie.core import layout
    from ltrrie.interop.coco import export_coco

    s = export_coco(args.build, args.out, layout.select_envs(args.build, args.env))
    print(f"{s['out']}: {s['images']} images, {s['annotations']} annotations, {s['categories']} categories")
    return 0
