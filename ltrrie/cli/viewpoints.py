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
    """One line per environment: a grid's points and what they saw, or (mp3d-panoramas: the counts of
    ``ltrrie.stages.panorama_viewpoints``) the connectivity panoramas, which are the viewpoints themselves."""
    c = r["counts"]
    aim = ", ".join(f"{k} {n}" for k, n in sorted((c.get("aim_source") or {}).items()))
    seg = f", {c['segments']} segments" if c.get("segments") else ""
    framed = f"{c['framed']} with the aimed object's box in the picture"
    if "panoramas" in c:
        sampled = f"all {c['panoramas']}" if c["sampled"] == c["panoramas"] else \
            f"{c['sampled']} of {c['panoramas']} sampled"
        print(f"{r['env_id']}: {c['floors']} floor(s), {c['viewpoints']} viewpoints = connectivity panoramas "
              f"({sampled}; no grid), aimed by {aim or 'nothing'}{seg}, {framed}, {c['not_aimed']} not aimed "
              f"(rendered as their 12 level views); line of sight: {c['line_of_sight']}", file=sys.stderr)
        return
    print(f"{r['env_id']}: {c['floors']} floor(s), {c['grid_points']} grid points, {c['viewpoints']} viewpoints "
          f"(aimed by {aim or 'nothing'}{seg}), {framed} ({c['no_visible_object']} sampled points saw no object)",
          file=sys.stderr)
    for k, why in sorted((c.get("empty_floors") or {}).items(), key=lambda kv: int(kv[0])):
        print(f"{r['env_id']}: floor {k}: no grid points, no viewpoints: {why}", file=sys.stderr)


def run(args) -> int:
    from ltrrie.cli._camera import camera_or_default
    from ltrrie.cli._per_env import exit_code, run_stage
    from ltrrie.core.options import from_args
    from ltrrie.core.seeds import derive_seed
    from ltrrie.run.config import BuildConfig
    from ltrrie.stages.viewpoints import ViewpointOptions

    opts = from_args(args, ViewpointOptions, {"camera": camera_or_default(args).model_dump()})
    seed = from_args(args, BuildConfig).seed
    # each environment's seed as `ltrrie build` derives it (ltrrie.run.runner), so both sample the same viewpoints
    results = run_stage(args, "viewpoints", "ltrrie.stages.viewpoints:viewpoints_env",
                        lambda env_id: (args.build, env_id, opts, derive_seed(seed, env_id)),
                        None if args.quiet else _summary)
    return exit_code(results)
