from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("filter", help="drop tiny, clipped, occluded and artifact boxes with reasons: writes "
                       "scenes/<env>/candidates.jsonl and dropped.jsonl")
    p.add_argument("build", help="the BUILD folder")
    p.add_argument("--env", nargs="*", default=None, metavar="E", help="only these environments")
    p.add_argument("--config", default=None, help="a YAML/JSON file with the filter options (the config's "
                   "`filter:` section, or a whole build config)")
    p.add_argument("--set", nargs="*", default=[], metavar="FILTER.KEY=VALUE",
                   help="override one option, e.g. tiny.min_width=30 artifact.enabled=false")
    p.add_argument("--json", action="store_true", help="print the per-environment results as JSON lines")
    p.set_defaults(func=run)


def load_options(config: str | None, overrides: list[str]):
    from pathlib import Path

    import yaml
    from pydantic import ValidationError

    from ltrrie.core.errors import InputError, LtrrieError
    from ltrrie.stages.filters import FilterOptions

    section: dict = {}
    if config:
        data = yaml.safe_load(Path(config).read_text()) or {}
        section = data.get("filter", data) if isinstance(data, dict) else {}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or "." not in key:
            raise LtrrieError(f"--set expects FILTER.KEY=VALUE, got '{item}'")
        name, opt = key.split(".", 1)
        section.setdefault(name, {})[opt] = yaml.safe_load(value)
    try:
        return FilterOptions.model_validate(section)
    except ValidationError as e:
        msgs = "; ".join(f"{'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors())
        raise InputError(config or "--set", f"bad filter options: {msgs}") from None


def run(args) -> int:
    from ltrrie.core import layout
    from ltrrie.stages.filters import filter_env, summary_lines
    from ltrrie.cli._per_env import exit_code, for_each_env

    opts = load_options(args.config, args.set)
    done, failed = for_each_env(layout.select_envs(args.build, args.env),
                                lambda env_id: filter_env(args.build, env_id, opts), "filter")
    for env_id, r in done:
        if args.json:
            print(json.dumps(r))
        else:
            print(f"{env_id}: kept {r['kept']} of {r['detections']}  dropped {r['reasons']}")
    if not args.json:
        print("\n".join(summary_lines([r for _, r in done])))
    return exit_code(failed)
