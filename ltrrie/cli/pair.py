from __future__ import annotations

import collections
import json


def register(sub) -> None:
    p = sub.add_parser("pair", help="pair target-object images with receptacle images per environment: writes "
                       "scenes/<env>/pairs.jsonl and BUILD/pairs.jsonl")
    p.add_argument("build", help="the BUILD folder")
    p.add_argument("--per-env", type=int, default=None, help="pairs per environment at most (default 20)")
    p.add_argument("--max-image-uses", type=int, default=None, help="pairs one image may appear in (default 3)")
    p.add_argument("--seed", type=int, default=0, help="run seed (per environment: derive_seed(seed, env id))")
    p.add_argument("--env", nargs="*", default=None, metavar="E", help="only these environments")
    p.add_argument("--json", action="store_true", help="print the per-environment results as JSON lines")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ltrrie.core import layout
    from ltrrie.stages.pairing import PairOptions, pair_env
    from ltrrie.run.runner import merge_pairs
    from ltrrie.core.seeds import derive_seed
    from ltrrie.cli._per_env import exit_code, for_each_env

    given = {"per_env": args.per_env, "max_image_uses": args.max_image_uses}
    opts = PairOptions(**{k: v for k, v in given.items() if v is not None})
    targets, receptacles = collections.Counter(), collections.Counter()
    done, failed = for_each_env(layout.select_envs(args.build, args.env),
                                lambda env_id: pair_env(args.build, env_id, opts, derive_seed(args.seed, env_id)),
                                "pair")
    for env_id, r in done:
        targets.update(r["target_classes"])
        receptacles.update(r["receptacle_classes"])
        print(json.dumps(r) if args.json else f"{env_id}: {r['pairs']} pairs")
    n = merge_pairs(Path(args.build), layout.env_ids(args.build))
    if not args.json:
        print(f"{layout.PAIRS}: {n} pairs from all environments")
        for name, counter in (("target", targets), ("receptacle", receptacles)):
            total = sum(counter.values())
            top = ", ".join(f"{c} {100.0 * k / total:.0f}%" for c, k in counter.most_common(5)) if total else "-"
            print(f"  {name} classes: {len(counter)}; most used: {top}")
    return exit_code(failed)
