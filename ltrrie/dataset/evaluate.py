"""Retrieval metrics of the DM2RM paper over an exported dataset.

A query is an instruction in one mode (``target`` or ``receptacle``). Its gallery is every image of its environment
in that split (DATASET/galleries/<split>.json); its relevant images are the side's ``relevant_image_ids``.
With r the rank (1-based) of the highest-ranked relevant image:

- MRR: mean of 1/r (0 when no relevant image is ranked);
- ``mrr@10``: the physical-experiment variant, 1/r counted as 0 when r > 10;
- Recall@K (K = 5, 10, 20): mean over queries of |relevant within the top K| / |relevant|.

Each is given per mode and as the mean of the two modes, as fractions (0..1).

PREDICTIONS is JSONL, one line per instruction and mode: ``{"instruction_id", "mode", "ranking": [image_id, ...]}``.
A ranking may be shorter than the gallery (relevant images left out count as not retrieved), but it may not name an
image outside the query's gallery or the same image twice. Lines for instructions of other splits or subsets are
ignored; a missing query, an unknown instruction, an unknown image id or a repeated line is an error naming the
file and line.
"""
from __future__ import annotations

import json
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from ltrrie.core.errors import InputError
from ltrrie.dataset.export.dataset import read_gallery, read_records
from ltrrie.core.io import iter_jsonl_numbered
from ltrrie.core.seeds import derive_seed
from ltrrie.dataset.split import SPLITS

MODES = ("target", "receptacle")
KS = (5, 10, 20)
METRICS = ("mrr", "mrr@10", *(f"recall@{k}" for k in KS))


@dataclass(frozen=True)
class Query:
    instruction_id: str
    mode: str
    env_id: str
    relevant: frozenset


def load_queries(dataset, split: str = "test", subset: Optional[str] = None):
    """(queries keyed by (instruction_id, mode), gallery per environment, every instruction id of the dataset)."""
    if split not in SPLITS:
        raise InputError("--split", f"unknown split {split!r}; known: {list(SPLITS)}")
    records = read_records(dataset, split, subset)
    if subset is not None and not records:
        raise InputError(dataset, f"no {split} instructions of source {subset!r}")
    gallery = read_gallery(dataset, split)
    per_env: dict[str, list[str]] = {}
    for image_id, g in sorted(gallery.items()):
        per_env.setdefault(g["env_id"], []).append(image_id)
    queries = {}
    for r in records:
        for mode in MODES:
            rel = frozenset(r[mode]["relevant_image_ids"])
            if r[mode]["image_id"] not in rel:
                raise InputError(Path(dataset) / f"{split}.jsonl", f"{r['instruction_id']}: {mode} relevant_image_ids "
                                 "lacks its own image_id (re-export the dataset)")
            queries[(r["instruction_id"], mode)] = Query(r["instruction_id"], mode, r["env_id"], rel)
    all_ids = {r["instruction_id"] for r in read_records(dataset)}
    return queries, per_env, all_ids


def read_predictions(path, queries: dict, per_env: dict, all_ids: set) -> dict[tuple, list[str]]:
    path = Path(path)
    env_sets = {e: set(ids) for e, ids in per_env.items()}
    out: dict[tuple, list[str]] = {}
    seen_line: dict[tuple, int] = {}
    for lineno, obj in iter_jsonl_numbered(path):
        if not isinstance(obj, dict) or not {"instruction_id", "mode", "ranking"} <= set(obj):
            raise InputError(path, 'expected {"instruction_id", "mode", "ranking"}', lineno)
        iid, mode, ranking = obj["instruction_id"], obj["mode"], obj["ranking"]
        if mode not in MODES:
            raise InputError(path, f"mode must be one of {list(MODES)}, got {mode!r}", lineno)
        if iid not in all_ids:
            raise InputError(path, f"unknown instruction_id {iid!r}", lineno)
        key = (iid, mode)
        if key not in queries:
            continue  # another split or subset
        if key in seen_line:
            raise InputError(path, f"{iid} {mode} already on line {seen_line[key]}", lineno)
        seen_line[key] = lineno
        if not isinstance(ranking, list) or not all(isinstance(x, str) for x in ranking):
            raise InputError(path, "ranking must be a list of image ids (strings)", lineno)
        q = queries[key]
        gal = env_sets.get(q.env_id, set())
        bad = [x for x in ranking if x not in gal]
        if bad:
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise InputError(path, f"image id {bad[0]!r} is not in the gallery of environment {q.env_id} "
                             f"({len(gal)} images; see galleries/){more}", lineno)
        if len(set(ranking)) != len(ranking):
            raise InputError(path, "ranking names an image twice", lineno)
        out[key] = ranking
    missing = sorted(set(queries) - set(out))
    if missing:
        shown = ", ".join(f"{i} {m}" for i, m in missing[:5])
        raise InputError(path, f"{len(missing)} of {len(queries)} queries have no prediction, e.g. {shown}")
    return out


def query_metrics(ranking: list[str], relevant) -> dict:
    first = next((i for i, x in enumerate(ranking, 1) if x in relevant), None)
    rr = 0.0 if first is None else 1.0 / first
    out = {"mrr": rr, "mrr@10": rr if first is not None and first <= 10 else 0.0}
    for k in KS:
        out[f"recall@{k}"] = sum(1 for x in ranking[:k] if x in relevant) / len(relevant)
    return out


def aggregate(queries: dict, rankings: dict) -> dict:
    result = {}
    for mode in MODES:
        rows = [query_metrics(rankings[key], q.relevant) for key, q in sorted(queries.items()) if key[1] == mode]
        result[mode] = {m: (sum(r[m] for r in rows) / len(rows) if rows else 0.0) for m in METRICS}
    result["mean"] = {m: (result["target"][m] + result["receptacle"][m]) / 2 for m in METRICS}
    return result


def evaluate(dataset, predictions, split: str = "test", subset: Optional[str] = None) -> dict:
    queries, per_env, all_ids = load_queries(dataset, split, subset)
    rankings = read_predictions(predictions, queries, per_env, all_ids)
    return aggregate(queries, rankings)


def random_rankings(queries: dict, per_env: dict, seed: int = 0) -> dict[tuple, list[str]]:
    out = {}
    for key, q in sorted(queries.items()):
        ranking = list(per_env[q.env_id])
        random.Random(derive_seed(seed, "random-baseline", *key)).shuffle(ranking)
        out[key] = ranking
    return out


def random_baseline(dataset, split: str = "test", subset: Optional[str] = None, seed: int = 0,
                    save: Optional[str] = None) -> dict:
    """The chance level: every query's gallery in a seeded random order (optionally saved as PREDICTIONS)."""
    queries, per_env, _ = load_queries(dataset, split, subset)
    rankings = random_rankings(queries, per_env, seed)
    if save:
        from ltrrie.core.io import atomic_write_text

        atomic_write_text(save, "".join(json.dumps({"instruction_id": i, "mode": m, "ranking": r}) + "\n"
                                        for (i, m), r in rankings.items()))
    return aggregate(queries, rankings)


def format_table(result: dict, title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'':<12}" + "".join(f"{m:>11}" for m in METRICS))
    for mode in (*MODES, "mean"):
        lines.append(f"{mode:<12}" + "".join(f"{100 * result[mode][m]:>10.1f}%" for m in METRICS))
    return "\n".join(lines)
