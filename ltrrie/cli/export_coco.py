from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("export-coco", help="COCO detection JSON of the kept detections (candidates.jsonl)")
    p.add_argument("build", help="the BUILD folder")
    p.add_argument("--out", required=True, help="the JSON file to write")
    p.add_argument("--env", nargs="*", default=None, metavar="E", help="only these environments")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.core import layout
    from ltrrie.interop.coco import export_coco

    s = export_coco(args.build, args.out, layout.select_envs(args.build, args.env))
    print(f"{s['out']}: {s['images']} images, {s['annotations']} annotations, {s['categories']} categories")
    return 0
