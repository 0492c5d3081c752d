from __future__ import annotations


def register(sub) -> None:
    from ltrrie.cli._command import add_assignments, add_json_flag
    from ltrrie.cli._per_env import stage_command
    from ltrrie.core.options import add_flags
    from ltrrie.stages.detect import DetectOptions

    p = stage_command(sub, "detect", run, "run a detector over the views: writes scenes/<env>/detections.jsonl",
                      build_optional=True)  # not with --list
    add_flags(p, DetectOptions, ["detector"])
    add_assignments(p, "--options", "the detector's own options (detect.options), e.g. visibility=aabb")
    p.add_argument("--list", action="store_true", help="list the known detectors and exit")
    add_json_flag(p, "the summaries as JSON lines")


def _summary(s: dict) -> str:
    note = f"  ({s['note']})" if s.get("note") else ""
    return (f"{s['env_id']}: {s['detector']}: {s['views']} views -> {s['detections']} detections "
            f"{s['by_role']} visible fraction by {s['visible_method']}{note}")


def run(args) -> int:
    from ltrrie.cli._per_env import exit_code, report, run_stage
    from ltrrie.core.options import default_of, from_args, parse_assignments
    from ltrrie.stages.detect import DETECTORS, DetectOptions

    if args.list:
        for name in DETECTORS.names():
            print(name)
        return 0
    if not args.build:
        print("ltrrie detect: error: BUILD is required")
        return 2
    name = getattr(args, "detector", default_of(DetectOptions, "detector"))
    model = None if name == "auto" else DETECTORS.options_model(name)  # an unknown name fails, listing the known
    opts = from_args(args, DetectOptions, {"options": parse_assignments(args.options, "--options", model)})
    results = run_stage(args, "detect", "ltrrie.stages.detect:detect_env", lambda env_id: (args.build, env_id, opts))
    done = report(results, args.json, _summary)
    if done and not args.json:
        print(f"detections: {sum(s['detections'] for s in done)}")
    return exit_code(results)
