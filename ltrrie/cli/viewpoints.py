from __future__ import annotations

import sys


def register(sub) -> None:
    from ltrrie.cli._camera import add_camera_flags
    from ltrrie.cli._per_env import stage_command
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import BuildConfig
    from ltrrie.stages.viewpoints import ViewpointOptions

    p = stage_command(sub, "viewpoints", run, "navigable grid points per floor, aimed at the nearest visible object "
                      "(writes scenes/<env>/viewpoints.jsonl, camera.json and topdown_floor<k>.png)",
                      "BUILD folder (after `ltrrie scan`)", section="viewpoints")
    add_flags(p, ViewpointOptions)
    add_camera_flags(p, "viewpoints aim with it and record it in camera.json for `ltrrie render`")
    add_flags(p, BuildConfig, ["seed"])


def _summary(r: dict) -> None:
    c = r["counts"]
    aim = ", ".join(f"{k} {n}" for k, n in sorted((c.get("aim_source") or {}).items()))
    seg = f", {c['segments']} segments" if c.get("segments") else ""
    print(f"{r['env_id']}: {c['floors']} floor(s), {c['grid_points']} grid points, {c['viewpoints']} viewpoints "
          f"(aimed by {aim or 'nothing'}{seg}), {c['framed']} with the aimed object's box in the picture "
          f"({c['no_visible_object']} sampled points saw no object)", file=sys.stderr)


def run(args) -> int:
    from ltrrie.cli._camera import camera_or_default
    from ltrrie.cli._per_env import exit_code, run_stage
    from ltrrie.core.options import from_args
    from ltrrie.run.config import BuildConfig
    from ltrrie.stages.viewpoints import ViewpointOptions

    opts = from_args(args, ViewpointOptions, {"camera": camera_or_default(args).model_dump()})
    seed = from_args(args, BuildConfig).seed
    results = run_stage(args, "viewpoints", "ltrrie.stages.viewpoints:viewpoints_env",
                        lambda env_id: (args.build, env_id, opts, seed), None if args.quiet else _summary)
    return exit_code(results)
