from __future__ import annotations

import sys


def register(sub) -> None:
    from ltrrie.cli._command import add_assignments, command
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import ExecutorConfig

    p = command(sub, "build", run, "run the whole build (scan, viewpoints, render, detect, filter, pair) from a config",
                ("config", "pipeline YAML (e.g. pipelines/demo.yaml)"),
                description="Run scan -> floors and viewpoints -> render -> detect -> filter -> pair for every "
                "environment of a pipeline config and leave BUILD/pairs.jsonl for the annotation site. Each finished "
                "environment is moved into place atomically with a marker; a rerun skips environments whose marker "
                "matches and reruns only the stages a config change affects.")
    p.add_argument("--out", required=True, help="BUILD folder")
    add_assignments(p, "--set", "override a config key (dotted, list items by index: scenes.0.root=/data/hm3d/val)",
                    dest="overrides")
    add_flags(p, ExecutorConfig, ["kind", "workers", "ray_address"], flags={"kind": "--executor"},
              help_extra={k: "(overrides the config's executor." + k + ")" for k in ("kind", "workers", "ray_address")})
    p.add_argument("--env", nargs="+", action="extend", default=[], metavar="ID", help="only these environment ids "
                   "(several after one flag, or the flag repeated)")
    p.add_argument("--force", action="store_true", help="rebuild every environment even when up to date")
    p.add_argument("--quiet", action="store_true", help="no live display")
    p.add_argument("--log-json", metavar="FILE", help="append JSON-lines progress events to FILE")


def run(args) -> int:
    from pathlib import Path

    from ltrrie.core.options import from_args, given
    from ltrrie.run.config import ExecutorConfig, load_config
    from ltrrie.run.display import BuildDisplay, label, print_summary
    from ltrrie.run.runner import run_build

    cfg = load_config(args.config, args.overrides)
    from_args(args, ExecutorConfig)  # the flags' values are checked; they override the config's executor section
    ex = given(args, ExecutorConfig)
    display = BuildDisplay(quiet=args.quiet, log_json=args.log_json)
    log = (lambda *a, **k: None) if args.quiet else (lambda msg: display.console.print(msg))
    try:
        rr = run_build(cfg, Path(args.out), executor=ex.get("kind"), workers=ex.get("workers"),
                       ray_address=ex.get("ray_address"), only=args.env or None, force=args.force, display=display,
                       log=log)
    except BaseException:
        display.stop()
        raise
    display.finish(rr)  # its last state with what failed outside the environments too, then stopped
    if not args.quiet:
        print_summary(rr)
    else:  # no table: each failure on a line of its own
        for r in rr.failed:
            print(f"{label(r)}: error in {r.get('stage')}: {r.get('error')}", file=sys.stderr)
    out = Path(args.out)
    print(f"{sum(r.get('status') == 'ok' for r in rr.results)} environments ok, {len(rr.failed)} failed; "
          f"pairs: {out / 'pairs.jsonl'}; report: {out / 'report.html'}")
    for note in rr.notes:  # a full disk: where, and how to resume
        print(note, file=sys.stderr)
    if not rr.results and not rr.failed:
        print(f"{args.config}: no environments: the config has no `scenes:`, `robot:` or `demo:` entry (e.g. --set "
              f"scenes.0.root=DIR)" if not (cfg.scenes or cfg.robot or cfg.demo) else
              "no environments: --env matched none" if args.env else "no environments", file=sys.stderr)
    return 1 if rr.failed else 0
