from __future__ import annotations


def register(sub) -> None:
    from ltrrie.cli._command import add_assignments, add_json_flag
    from ltrrie.cli._per_env import stage_command

    p = stage_command(sub, "filter", run, "drop tiny, clipped, occluded and artifact boxes with reasons: writes "
                      "scenes/<env>/candidates.jsonl and dropped.jsonl")
    p.add_argument("--config", default=None, help="a YAML/JSON file with the filter options (the config's "
                   "`filter:` section, or a whole build config)")
    add_assignments(p, "--set", "override an option (a key of the config's `filter:` section), e.g. "
                    "tiny.min_width=30 artifact.enabled=false", metavar="FILTER.KEY=VALUE")
    add_json_flag(p, "the per-environment results as JSON lines")


def load_options(config: str | None, overrides: list[str]):
    """The filter options: the config file's ``filter:`` section (or the whole file), then the ``--set`` items."""
    from ltrrie.core.errors import InputError
    from ltrrie.core.io import read_yaml
    from ltrrie.core.options import apply_overrides, validate
    from ltrrie.stages.filters import FilterOptions

    section: dict = {}
    if config:
        data = read_yaml(config, "--config file") or {}
        if not isinstance(data, dict):
            raise InputError(config, "expected a mapping: the `filter:` section's keys, or a build config")
        section = data.get("filter", data)
    apply_overrides(section, overrides, "--set", model=FilterOptions)
    return validate(FilterOptions, section, config or "--set", what="bad filter options")


def run(args) -> int:
    from ltrrie.cli._per_env import exit_code, report, run_stage
    from ltrrie.stages.filters import summary_lines

    opts = load_options(args.config, args.set)
    results = run_stage(args, "filter", "ltrrie.stages.filters:filter_env", lambda env_id: (args.build, env_id, opts))
    done = report(results, args.json, lambda r: f"{r['env_id']}: kept {r['kept']} of {r['detections']}  dropped "
                  f"{r['reasons']}")
    if not args.json:
        print("\n".join(summary_lines(done)))
    return exit_code(results)
