from __future__ import annotations

import collections


def register(sub) -> None:
    from ltrrie.cli._command import add_json_flag
    from ltrrie.cli._per_env import stage_command
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import BuildConfig
    from ltrrie.stages.pairing import PairOptions

    p = stage_command(sub, "pair", run, "pair target-object images with receptacle images per environment: writes "
                      "scenes/<env>/pairs.jsonl and BUILD/pairs.jsonl", section="pair")
    add_flags(p, PairOptions)
    add_flags(p, BuildConfig, ["seed"], help_extra={"seed": "(per environment: derive_seed(seed, env id))"})
    add_json_flag(p, "the per-environment results as JSON lines")


def run(args) -> int:
    from pathlib import Path

    from ltrrie.cli._per_env import exit_code, report, run_stage
    from ltrrie.core import layout
    from ltrrie.core.options import from_args
    from ltrrie.core.seeds import derive_seed
    from ltrrie.run.config import BuildConfig
    from ltrrie.run.runner import merge_pairs
    from ltrrie.stages.pairing import PairOptions

    opts = from_args(args, PairOptions)
    seed = from_args(args, BuildConfig).seed
    targets, receptacles = collections.Counter(), collections.Counter()
    results = run_stage(args, "pair", "ltrrie.stages.pairing:pair_env",
                        lambda env_id: (args.build, env_id, opts, derive_seed(seed, env_id)))
    done = report(results, args.json, lambda r: f"{r['env_id']}: {r['pairs']} pairs")
    for r in done:
        targets.update(r["target_classes"])
        receptacles.update(r["receptacle_classes"])
    if not done:  # nothing was paired: BUILD/pairs.jsonl stays as it was
        return exit_code(results)
    all_envs = layout.env_ids(args.build)
    n = merge_pairs(Path(args.build), all_envs)
    if not args.json:
        made = sum(r["pairs"] for r in done)
        these = "" if len(done) == len(all_envs) else f"; {layout.PAIRS} has {n} from all {len(all_envs)} environments"
        print(f"pairs: {made} from {len(done)} environment(s){these}" if these else
              f"{layout.PAIRS}: {n} pairs from all {len(all_envs)} environment(s)")
        for name, counter in (("target", targets), ("receptacle", receptacles)):
            total = sum(counter.values())
            top = ", ".join(f"{c} {100.0 * k / total:.0f}%" for c, k in counter.most_common(5)) if total else "-"
            print(f"  {name} classes: {len(counter)}; most used: {top}")
    return exit_code(results)
