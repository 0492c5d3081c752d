from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("preview", help="HTML page and PNG contact sheets: kept boxes, dropped boxes with reasons, "
                       "pairs side by side (BUILD/preview/index.html)")
    p.add_argument("build", help="the BUILD folder")
    p.add_argument("--env", nargs="*", default=None, metavar="E", help="only these environments")
    p.add_argument("--out", default=None, help="output folder (default BUILD/preview)")
    p.add_argument("--max-views", type=int, default=None, help="views shown per environment at most")
    p.add_argument("--thumb-width", type=int, default=320, help="width of one picture in the sheets")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.core import layout
    from ltrrie.stages.preview import write_preview

    index = write_preview(args.build, layout.select_envs(args.build, args.env), args.out,
                          thumb_width=args.thumb_width, max_views=args.max_views)
    print(f"wrote {index}")
    return 0
