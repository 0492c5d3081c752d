from __future__ import annotations

import sys


def register(sub) -> None:
    p = sub.add_parser("viewpoints", help="navigable grid points per floor, aimed at the nearest visible object "
                       "(writes scenes/<env>/viewpoints.jsonl and topdown_floor<k>.png)")
    p.add_argument("build", help="BUILD folder (after `ltrrie scan`)")
    p.add_argument("--spacing", type=float, default=None, help="grid spacing in metres (default 0.5)")
    p.add_argument("--per-floor", type=int, default=None, help="grid points sampled per floor (default: all)")
    p.add_argument("--fraction", type=float, default=None, help="fraction of grid points sampled per floor")
    p.add_argument("--camera-height", type=float, default=None, help="camera above the floor in metres (default 1.0)")
    p.add_argument("--pitch", type=float, default=None, help="camera pitch in degrees, positive up (default 0)")
    p.add_argument("--aim", choices=["nearest", "nearest_framed"], default=None,
                   help="nearest: the nearest visible object (default, the paper); nearest_framed: the nearest "
                   "visible one whose box fits the aimed view, else the nearest")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env", nargs="+", default=None, metavar="E", help="only these environments")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.core import layout
    from ltrrie.stages.viewpoints import ViewpointOptions, viewpoints_env
    from ltrrie.cli._per_env import exit_code, for_each_env

    given = {"spacing": args.spacing, "per_floor": args.per_floor, "fraction": args.fraction,
             "camera_height": args.camera_height, "pitch_deg": args.pitch, "aim": args.aim}
    opts = ViewpointOptions(**{k: v for k, v in given.items() if v is not None})
    def one(env_id: str) -> dict:
        c = viewpoints_env(args.build, env_id, opts, args.seed)
        if not args.quiet:
            print(f"{env_id}: {c['floors']} floor(s), {c['grid_points']} grid points, {c['viewpoints']} "
                  f"viewpoints, {c['framed']} with the aimed object's box in the picture "
                  f"({c['no_visible_object']} sampled points saw no object)", file=sys.stderr)
        return c

    _, failed = for_each_env(layout.select_envs(args.build, args.env), one, "viewpoints", args.quiet)
    return exit_code(failed)
