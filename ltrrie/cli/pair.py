from __future__ import annotations

import collections
import json


def register(sub) -> None:
    from ltrrie.cli._per_env import add_env_flags
    from ltrrie.core.options import add_flags
    from ltrrie.run.config import BuildConfig
    from ltrrie.stages.pairing import PairOptions

    p = sub.add_parser("pair", help="pair target-object images with receptacle images per environment: writes "
                       "scenes/<env>/pairs.jsonl and BUILD/pairs.jsonl",
                       description="Each flag is the key of the config's `pair:` section of that name.")
    p.add_argument("build", help="the BUILD folder")
    add_flags(p, PairOptions)
    add_flags(p, BuildConfig, ["seed"], help_extra={"seed": "(per environment: derive_seed(seed, env id))"})
    p.add_argument("--json", action="store_true", help="print the per-environment results as JSON lines")
    add_env_flags(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ltrrie.cli._per_env import exit_code, run_stage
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
    for res in results:
        if res["status"] != "ok":
            continue
        r = res["counts"]
        targets.update(r["target_classes"])
        receptacles.update(r["receptacle_classes"])
        print(json.dumps(r) if args.json else f"{res['env_id']}: {r['pairs']} pairs")
    n = merge_pairs(Path(args.build), layout.env_ids(args.build))
    if not args.json:
        print(f"{layout.PAIRS}: {n} pairs from all environments")
        for name, counter in (("target", targets), ("receptacle", receptacles)):
            total = sum(counter.values())
            top = ", ".join(f"{c} {100.0 * k / total:.0f}%" for c, k in counter.most_common(5)) if total else "-"
            print(f"  {name} classes: {len(counter)}; most used: {top}")
    return exit_code(results)
