"""``ltrrie ingest mcap|rosbag|photos|colmap``: environments from real captures, each with its ingester's options
model (:mod:`ltrrie.sources.robot.options`) as its flags."""
from __future__ import annotations

# subcommand -> (help, positional inputs, options model): the ingesters of ltrrie.sources.robot.INGESTERS
SUBCOMMANDS = {
    "mcap": ("ROS 2 / Foxglove MCAP log: images, camera info and tf -> posed views",
             (("log", "the .mcap file"),), "McapIngestOptions"),
    "rosbag": ("ROS 1 bag (split files together) or ROS 2 bag folder: images, camera info and tf -> posed views",
               (("bag", "the .bag file(s) of one recording, or the ROS 2 bag folder or its metadata.yaml", "+"),),
               "McapIngestOptions"),
    "photos": ("a folder of overlapping photos, posed with pycolmap on the CPU",
               (("dir", "photo folder (jpg, png, ...; searched recursively)"),), "PhotosOptions"),
    "colmap": ("an existing COLMAP reconstruction and its images",
               (("model_dir", "model folder (cameras/images/points3D .bin or .txt), or a project with sparse/0"),
                ("images_dir", "the images the model names")), "ColmapOptions"),
}


def register(sub) -> None:
    from ltrrie.cli._command import command
    from ltrrie.core.options import add_flags
    from ltrrie.sources.robot import options

    p = sub.add_parser("ingest", help="make an environment from a robot log (MCAP, ROS bag), a photo folder or a "
                       "COLMAP model")
    isub = p.add_subparsers(dest="source", metavar="SOURCE")
    for name, (help_text, inputs, model_name) in SUBCOMMANDS.items():
        s = command(isub, name, run, help_text, *inputs, description="Each option flag is a key of the build config's "
                    f"`robot[].options` for kind {name}.")
        _common(s)
        add_flags(s, getattr(options, model_name))
        if name in ("mcap", "rosbag"):
            s.add_argument("--no-depth", action="store_true", help="write no depth images (depth_topic '')")
        s.set_defaults(inputs=[arg for arg, *_ in inputs], options_model=model_name)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _common(p) -> None:
    p.add_argument("--out", required=True, metavar="BUILD", help="build folder (writes BUILD/scenes/NAME/)")
    p.add_argument("--env", required=True, metavar="NAME", help="environment name (the folder name)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing environment of that name")
    p.add_argument("--quiet", action="store_true", help="no progress lines (photos, colmap: nor COLMAP's warnings; "
                   "its errors still show)")


def run(args) -> int:
    from ltrrie.cli._command import out_folder
    from ltrrie.core.options import from_args
    from ltrrie.run.per_env import ingest_in_place
    from ltrrie.sources.robot import INGESTERS, options
    from ltrrie.sources.robot.writer import check_target

    out_folder(args.out)
    model = getattr(options, args.options_model)
    base = {"depth_topic": ""} if getattr(args, "no_depth", False) else {}
    opts = from_args(args, model, base)
    source, *images = [getattr(args, a) for a in args.inputs]
    ingester = INGESTERS.create(args.source, opts)
    check_target(args.out, args.env, args.overwrite)
    env = ingest_in_place(args.out, args.env, lambda into: ingester.ingest(
        source, into, args.env, images=images[0] if images else None, overwrite=False, quiet=args.quiet))
    return _done(env, args.quiet)


def _done(env, quiet: bool) -> int:
    import json

    from ltrrie.sources.robot.writer import REPORT

    rep = json.loads((env / REPORT).read_text())
    if not quiet:
        dropped = rep.get("dropped_by_reason") or {}
        extra = "; dropped: " + ", ".join(f"{n} {r}" for r, n in dropped.items()) if dropped else ""
        print(f"wrote {env} ({rep['views']} views{extra})")
        for n in rep.get("notes") or []:
            print(f"note: {n}")
    return 0
