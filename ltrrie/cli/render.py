from __future__ import annotations

import sys


def register(sub) -> None:
    from ltrrie.cli._camera import add_camera_flags
    from ltrrie.cli._command import add_assignments
    from ltrrie.cli._per_env import stage_command
    from ltrrie.core.options import add_flags
    from ltrrie.stages.render.stage import RenderOptions

    p = stage_command(sub, "render", run, "render the views of every viewpoint: RGB, depth, instance ids (writes "
                      "scenes/<env>/views.jsonl, images/, depth/, instances/)", "BUILD folder (after `ltrrie "
                      "viewpoints`)", section="render")
    add_flags(p, RenderOptions)
    add_assignments(p, "--options", "the renderer's own options (render.options), e.g. texture_filter=bilinear")
    add_camera_flags(p, "unset: the one the viewpoints were aimed with (scenes/<env>/camera.json); one that "
                     "differs from that is an error")


def _summary(r: dict) -> None:
    c = r["counts"]
    print(f"{r['env_id']}: {c['views']} views with {c['renderer']} ({c['views_per_s']} views/s, "
          f"{c['no_hit_pixels']} pixels without a hit)", file=sys.stderr)


def run(args) -> int:
    from ltrrie.cli._camera import camera_for_env
    from ltrrie.cli._per_env import exit_code, run_stage
    from ltrrie.core import layout
    from ltrrie.core.options import default_of, from_args, parse_assignments
    from ltrrie.stages.render import RENDERERS
    from ltrrie.stages.render.stage import RenderOptions

    name = getattr(args, "backend", default_of(RenderOptions, "backend"))
    model = RENDERERS.options_model(name)  # an unknown name fails here, listing the known ones
    options = parse_assignments(args.options, "--options", model)
    opts = from_args(args, RenderOptions, {"options": options})

    def args_of(env_id: str) -> tuple:  # a camera flag changes that field of the camera the env was aimed with
        camera = camera_for_env(args, layout.env_dir(args.build, env_id))
        return args.build, env_id, opts if camera is None else opts.model_copy(update={"camera": camera})

    results = run_stage(args, "render", "ltrrie.stages.render.stage:render_env", args_of,
                        None if args.quiet else _summary)
    return exit_code(results)
