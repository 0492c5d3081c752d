from __future__ import annotations

import json


def register(sub) -> None:
    import argparse

    from ltrrie.cli._command import add_json_flag, command
    from ltrrie.core.options import add_flags
    from ltrrie.dataset.evaluate import EvalOptions
    from ltrrie.dataset.evaluate import __doc__ as doc

    p = command(sub, "eval", run, "MRR, MRR@10 and Recall@5/10/20 of predicted rankings (or of a random baseline)",
                ("dataset", "DATASET folder (`ltrrie export`)"),
                ("predictions", "PREDICTIONS JSONL (not with --baseline)", "?"),
                description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_flags(p, EvalOptions)
    p.add_argument("--baseline", choices=["random"], help="evaluate a baseline instead of PREDICTIONS")
    p.add_argument("--save-predictions", metavar="FILE", help="with --baseline: write its rankings as PREDICTIONS")
    add_json_flag(p, '{"target": {...}, "receptacle": {...}, "mean": {...}} as fractions (query), or {"protocol": '
                  '"lab", "split": ..., "hm3d": {"mrr", "recall@1", ...}, "mp3d": {...}} in percent (lab)')


def run(args) -> int:
    from ltrrie.core.errors import InputError
    from ltrrie.core.options import from_args
    from ltrrie.dataset.evaluate import EvalOptions, evaluate, format_lab_table, format_table, random_baseline

    o = from_args(args, EvalOptions)
    if args.baseline and args.predictions:
        raise InputError("eval", "give PREDICTIONS or --baseline, not both")
    if args.baseline == "random":
        result = random_baseline(args.dataset, o.split, o.subset, o.seed, args.save_predictions, o.protocol)
        title = f"random baseline (seed {o.seed})"
    elif args.predictions:
        result = evaluate(args.dataset, args.predictions, o.split, o.subset, o.protocol)
        title = args.predictions
    else:
        raise InputError("eval", "give PREDICTIONS or --baseline random")
    if args.json:
        print(json.dumps(result))
    else:
        title = f"{title}: {o.split}{' / ' + o.subset if o.subset else ''}"
        print(format_lab_table(result, title + " (lab protocol)") if o.protocol == "lab"
              else format_table(result, title))
    return 0
