from __future__ import annotations

import os
import sys


def register(sub) -> None:
    p = sub.add_parser("render", help="render the views of every viewpoint: RGB, depth, instance ids "
                       "(writes scenes/<env>/views.jsonl, images/, depth/, instances/)")
    p.add_argument("build", help="BUILD folder (after `ltrrie viewpoints`)")
    p.add_argument("--backend", default="raycast", help="renderer: raycast (default, CPU ray casting) or filament "
                   "(open3d offscreen rasteriser, RGB + depth), or one from the ltrrie.renderers entry points")
    p.add_argument("--workers", type=int, default=1, help="environments rendered in parallel (processes); each "
                   "uses cores / workers threads")
    p.add_argument("--width", type=int, default=None)
    p.add_argument("--height", type=int, default=None)
    p.add_argument("--hfov", type=float, default=None, help="horizontal field of view in degrees (default 60)")
    p.add_argument("--env", nargs="+", default=None, metavar="E", help="only these environments")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def _one(args_tuple):
    build, env_id, opts_dict, threads = args_tuple
    if threads:
        os.environ["LTRRIE_THREADS"] = str(threads)
    from ltrrie.stages.render.stage import RenderOptions, render_env

    try:
        return env_id, render_env(build, env_id, RenderOptions(**opts_dict)), None
    except Exception as e:  # reported per environment; the others go on
        return env_id, None, str(e) or type(e).__name__


def run(args) -> int:
    from ltrrie.core import layout
    from ltrrie.core.progress import progress
    from ltrrie.stages.render import RENDERERS
    from ltrrie.stages.render.stage import RenderOptions

    RENDERERS.get(args.backend)  # an unknown name fails now, listing the known ones
    given = {"backend": args.backend, "width": args.width, "height": args.height, "hfov_deg": args.hfov}
    opts = RenderOptions(**{k: v for k, v in given.items() if v is not None})
    envs = layout.select_envs(args.build, args.env)
    workers = max(1, min(int(args.workers or 1), len(envs) or 1))
    threads = max(1, (os.cpu_count() or 1) // workers) if workers > 1 else 0
    jobs = [(str(args.build), e, opts.model_dump(), threads) for e in envs]
    failed = 0
    with progress("render", len(envs), args.quiet) as advance:
        if workers == 1:
            results = map(_one, jobs)
        else:
            import multiprocessing as mp

            pool = mp.get_context("spawn").Pool(workers)
            results = pool.imap_unordered(_one, jobs)
        for env_id, counts, err in results:
            if err:
                failed += 1
                print(f"{env_id}: error: {err}", file=sys.stderr)
            elif not args.quiet:
                print(f"{env_id}: {counts['views']} views with {counts['renderer']} "
                      f"({counts['views_per_s']} views/s, {counts['no_hit_pixels']} pixels without a hit)",
                      file=sys.stderr)
            advance()
        if workers > 1:
            pool.close()
            pool.join()
    return 1 if failed else 0
