from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("detect", help="run a detector over the views: writes scenes/<env>/detections.jsonl")
    p.add_argument("build", nargs="?", help="the BUILD folder")
    p.add_argument("--detector", default="auto",
                   help="detector name (semantic, owlv2, coco-json, or a plug-in); auto = semantic when the scene "
                   "has labels, else owlv2")
    p.add_argument("--options", nargs="*", default=[], metavar="KEY=VALUE", help="the detector's options")
    p.add_argument("--env", nargs="*", default=None, metavar="E", help="only these environments")
    p.add_argument("--list", action="store_true", help="list the known detectors and exit")
    p.add_argument("--json", action="store_true", help="print the summaries as JSON lines")
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.core import layout
    from ltrrie.stages.detect import DETECTORS, DetectOptions, detect_env, parse_key_values
    from ltrrie.cli._per_env import exit_code, for_each_env

    if args.list:
        for name in DETECTORS.names():
            print(name)
        return 0
    if not args.build:
        print("ltrrie detect: error: BUILD is required")
        return 2
    opts = DetectOptions(detector=args.detector, options=parse_key_values(args.options))
    detector = None if opts.detector == "auto" else DETECTORS.create(opts.detector, opts.options)
    done, failed = for_each_env(layout.select_envs(args.build, args.env),
                                lambda env_id: detect_env(args.build, env_id, opts, detector=detector), "detect")
    for env_id, s in done:
        if args.json:
            print(json.dumps(s))
        else:
            note = f"  ({s['note']})" if s.get("note") else ""
            print(f"{env_id}: {s['detector']}: {s['views']} views -> {s['detections']} detections "
                  f"{s['by_role']} visible fraction by {s['visible_method']}{note}")
    if not args.json:
        print(f"detections: {sum(s['detections'] for _, s in done)}")
    return exit_code(failed)
