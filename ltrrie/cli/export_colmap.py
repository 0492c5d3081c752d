"""``ltrrie export-colmap BUILD ENV --out DIR``."""
from __future__ import annotations


def register(sub) -> None:
    from ltrrie.cli._command import ENV_INPUTS, command

    p = command(sub, "export-colmap", run, "an environment's views as a COLMAP project (images/ + sparse/0)",
                *ENV_INPUTS)
    p.add_argument("--out", required=True, help="the project folder to write")
    p.add_argument("--text", action="store_true", help="also write the model as .txt")
    p.add_argument("--no-images", action="store_true", help="do not copy the images into DIR/images")


def run(args) -> int:
    from ltrrie.cli._command import out_folder
    from ltrrie.interop.colmap import export_colmap

    r = export_colmap(args.build, args.env, out_folder(args.out), text=args.text, copy_images=not args.no_images)
    print(f"wrote {r['model']}: {r['images']} images, {r['cameras']} cameras")
    return 0
