from __future__ import annotations

import json


def register(sub) -> None:
    import argparse

    from ltrrie.dataset.evaluate import __doc__ as doc

    p = sub.add_parser(
        "eval", help="MRR, MRR@10 and Recall@5/10/20 of predicted rankings (or of a random baseline)",
        description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", help="DATASET folder (`ltrrie export`)")
    p.add_argument("predictions", nargs="?", help="PREDICTIONS JSONL (not with --baseline)")
    p.add_argument("--split", default="test", choices=["train", "val", "test"])
    p.add_argument("--subset", help="one source only, e.g. hm3d or mp3d (HM3D-FC / MP3D-FC)")
    p.add_argument("--baseline", choices=["random"], help="evaluate a baseline instead of PREDICTIONS")
    p.add_argument("--seed", type=int, default=0, help="seed of the random baseline")
    p.add_argument("--save-predictions", metavar="FILE", help="with --baseline: write its rankings as PREDICTIONS")
    p.add_argument("--protocol", default="query", choices=["query", "lab"],
                   help="query (default): per-query means per mode, fractions; lab: the lab's calc_score, mean per "
                   "gallery then over galleries, HM3D-FC and MP3D-FC separately, percent")
    p.add_argument("--json", action="store_true",
                   help='print {"target": {...}, "receptacle": {...}, "mean": {...}} as fractions (query), or '
                   '{"protocol": "lab", "split": ..., "hm3d": {"mrr", "recall@1", ...}, "mp3d": {...}} in percent '
                   '(lab)')
    p.set_defaults(func=run)


def run(args) -> int:
    from ltrrie.core.errors import InputError
    from ltrrie.dataset.evaluate import evaluate, format_lab_table, format_table, random_baseline

    if args.baseline and args.predictions:
        raise InputError("eval", "give PREDICTIONS or --baseline, not both")
    if args.baseline == "random":
        result = random_baseline(args.dataset, args.split, args.subset, args.seed, args.save_predictions,
                                 args.protocol)
        title = f"random baseline (seed {args.seed})"
    elif args.predictions:
        result = evaluate(args.dataset, args.predictions, args.split, args.subset, args.protocol)
        title = args.predictions
    else:
        raise InputError("eval", "give PREDICTIONS or --baseline random")
    if args.json:
        print(json.dumps(result))
    else:
        title = f"{title}: {args.split}{' / ' + args.subset if args.subset else ''}"
        print(format_lab_table(result, title + " (lab protocol)") if args.protocol == "lab"
              else format_table(result, title))
    return 0
