"""``ltrrie ingest mcap|photos|colmap``: environments from real captures."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("ingest", help="make an environment from a robot log (MCAP), a photo folder or a COLMAP model")
    isub = p.add_subparsers(dest="source", metavar="SOURCE")

    m = isub.add_parser("mcap", help="ROS 2 / Foxglove MCAP log: images, camera info and tf -> posed views")
    m.add_argument("log", help="the .mcap file")
    _common(m)
    m.add_argument("--image-topic", help="colour image topic (default: the one Image/CompressedImage topic)")
    m.add_argument("--camera-info-topic",
                   help="CameraInfo topic (default: found by type, preferring the image's namespace)")
    m.add_argument("--depth-topic", help="registered depth image topic (16UC1 mm or 32FC1 m); default: the one "
                                         "image topic with 'depth' in its name, if any")
    m.add_argument("--no-depth", action="store_true", help="write no depth images")
    m.add_argument("--frame", help="world frame of the poses (default: map, else odom, else the tf tree's root)")
    m.add_argument("--camera-frame", help="camera (optical) frame, when the image headers name the wrong one")
    m.add_argument("--blur-threshold", type=float, default=30.0,
                   help="drop frames whose variance of Laplacian is below this (0: keep blurred frames; default 30)")
    m.add_argument("--min-translation", type=float, default=0.3,
                   help="keep a frame only if it moved this far (metres) from the last kept one ... (default 0.3)")
    m.add_argument("--min-rotation", type=float, default=15.0,
                   help="... or turned this much (degrees; default 15). 0 and 0 keep every sharp frame")
    m.add_argument("--stops", help="keep only frames at these stop points: JSON [{id, x, y, yaw_deg: [..]}] or lines "
                                   "'x y [yaw_deg ...]' in the world frame")
    m.add_argument("--stop-radius", type=float, default=0.3, help="metres from a stop point (default 0.3)")
    m.add_argument("--stop-yaw-tolerance", type=float, default=10.0, help="degrees from a stop's yaw (default 10)")
    m.set_defaults(func=run_mcap)

    ph = isub.add_parser("photos", help="a folder of overlapping photos, posed with pycolmap on the CPU")
    ph.add_argument("dir", help="photo folder (jpg, png, ...; searched recursively)")
    _common(ph)
    ph.add_argument("--scale", type=float, help="metres per model unit (default: scale unknown, recorded in the views)")
    ph.add_argument("--matcher", default="auto", choices=["auto", "exhaustive", "sequential"],
                    help="feature matching (auto: exhaustive up to 120 photos, else sequential)")
    ph.add_argument("--camera-model", default="SIMPLE_RADIAL",
                    help="COLMAP camera model to estimate (default SIMPLE_RADIAL; undistorted to PINHOLE after)")
    ph.add_argument("--no-upright", action="store_true",
                    help="keep COLMAP's orientation (default: turn the mean camera up to +Z)")
    ph.add_argument("--threads", type=int, default=-1, help="CPU threads (default: all)")
    ph.add_argument("--max-features", type=int, default=8192, help="SIFT features per photo (default 8192)")
    ph.add_argument("--verbose", action="store_true", help="show COLMAP's own log")
    ph.set_defaults(func=run_photos)

    c = isub.add_parser("colmap", help="an existing COLMAP reconstruction and its images")
    c.add_argument("model_dir", help="model folder (cameras/images/points3D .bin or .txt), or a project with sparse/0")
    c.add_argument("images_dir", help="the images the model names")
    _common(c)
    c.add_argument("--scale", type=float,
                   help="metres per model unit (default: from an export-colmap marker, else unknown)")
    c.set_defaults(func=run_colmap)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _common(p) -> None:
    p.add_argument("--out", required=True, metavar="BUILD", help="build folder (writes BUILD/scenes/NAME/)")
    p.add_argument("--env", required=True, metavar="NAME", help="environment name (the folder name)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing environment of that name")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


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


def run_mcap(args) -> int:
    from ltrrie.sources.robot.mcap_ros2 import ingest_mcap, mcap_options

    opt = mcap_options(image_topic=args.image_topic, camera_info_topic=args.camera_info_topic,
                       depth_topic="" if args.no_depth else args.depth_topic, frame=args.frame,
                       camera_frame=args.camera_frame, blur_threshold=args.blur_threshold,
                       min_translation=args.min_translation, min_rotation=args.min_rotation, stops=args.stops,
                       stop_radius=args.stop_radius, stop_yaw_tolerance=args.stop_yaw_tolerance, quiet=args.quiet)
    env = ingest_mcap(args.log, args.out, args.env, opt, overwrite=args.overwrite)
    return _done(env, args.quiet)


def run_photos(args) -> int:
    from ltrrie.sources.robot.photos import ingest_photos

    env = ingest_photos(args.dir, args.out, args.env, scale=args.scale, matcher=args.matcher,
                        camera_model=args.camera_model, upright=not args.no_upright, num_threads=args.threads,
                        max_features=args.max_features, verbose=args.verbose, overwrite=args.overwrite)
    return _done(env, args.quiet)


def run_colmap(args) -> int:
    from ltrrie.sources.robot.colmap import ingest_colmap

    env = ingest_colmap(args.model_dir, args.images_dir, args.out, args.env, scale=args.scale, overwrite=args.overwrite)
    return _done(env, args.quiet)
