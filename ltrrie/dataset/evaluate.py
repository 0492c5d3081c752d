"""Retrieval metrics of the DM2RM paper over an exported dataset.

A query is an instruction in one mode (``target`` or ``receptacle``). Its gallery is every image of its group of
environments in that split (``gallery_id``: DATASET/galleries/<split>.json; in val and test the lab's groups of
several HM3D scenes, else one environment); its relevant images are the side's ``relevant_image_ids``.

Protocol ``query`` (the default). With r the rank (1-based) of the highest-ranked relevant image:

- MRR: mean of 1/r (0 when no relevant image is ranked);
- ``mrr@10``: the physical-experiment variant, 1/r counted as 0 when r > 10;
- Recall@K (K = 5, 10, 20): mean over queries of |relevant within the top K| / |relevant|.

Each is given per mode and as the mean of the two modes, as fractions (0..1).

Protocol ``lab``: the lab's scorer (RelaX-Former ``calc_score`` and ``evaluate``). Each relevant image gets a
0-based place: the number of gallery images scored higher (so the best place among equal scores), then one place
lower while that place is already taken by an earlier relevant image. Per query MRR = 100 / (first place + 1) and
Recall@K = 100 x (relevant images placed under K) / (relevant images), K = 1, 5, 10, 20; the mean over the queries
of one gallery (both modes pooled), then the mean over the galleries of the subset, a gallery without queries
counted as 0; HM3D-FC and MP3D-FC (each source) separately; percentages. Its rankings must name the whole gallery.
The means are computed exactly and rounded once (the lab's float sums differ from them by rounding only).

PREDICTIONS is JSONL, one line per instruction and mode: ``{"instruction_id", "mode", "ranking": [image_id, ...]}``,
optionally ``"scores"``: one number per ranked image, not increasing (equal scores are ties, which only the lab
protocol looks at; without scores there are none). A ranking may be shorter than the gallery under the query
protocol (relevant images left out count as not retrieved), but it may not name an image outside the query's
gallery or the same image twice. Lines for instructions of other splits or subsets are ignored; a missing query, an
unknown instruction, an unknown image id or a repeated line is an error naming the file and line.
"""
from __future__ import annotations

import json
import random
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core.errors import InputError
from ltrrie.dataset.export.dataset import SUBSET_SOURCES, read_gallery, read_groups, read_records
from ltrrie.core.io import iter_jsonl_numbered
from ltrrie.core.seeds import derive_seed
from ltrrie.dataset.split import SPLITS

MODES = ("target", "receptacle")
KS = (5, 10, 20)
METRICS = ("mrr", "mrr@10", *(f"recall@{k}" for k in KS))
PROTOCOLS = ("query", "lab")
LAB_KS = (1, 5, 10, 20)
LAB_METRICS = ("mrr", *(f"recall@{k}" for k in LAB_KS))


class EvalOptions(BaseModel):
    """The options of ``ltrrie eval`` (its flags)."""

    model_config = ConfigDict(extra="forbid")
    split: Literal["train", "val", "test"] = Field("test", description="the split whose queries are ranked")
    subset: Optional[str] = Field(None, description="one source only, e.g. hm3d or mp3d (HM3D-FC / MP3D-FC)")
    protocol: Literal["query", "lab"] = Field(
        "query", description="query: per-query means per mode, fractions; lab: the lab's calc_score, mean per "
        "gallery then over galleries, HM3D-FC and MP3D-FC separately, percent")
    seed: int = Field(0, description="seed of the random baseline")


@dataclass(frozen=True)
class Query:
    instruction_id: str
    mode: str
    env_id: str
    relevant: frozenset
    gallery_id: Optional[str] = None  # None: the environment
    source: Optional[str] = None
    order: tuple = ()  # the relevant images in the record's order (the lab's gt_bbox_id: own image first)

    @property
    def gallery(self) -> str:
        return self.gallery_id or self.env_id


@dataclass(frozen=True)
class Ranked:
    ranking: list
    scores: Optional[list] = None


def load_queries(dataset, split: str = "test", subset: Optional[str] = None):
    """(queries keyed by (instruction_id, mode), gallery image ids per gallery_id, every instruction id of the
    dataset)."""
    if split not in SPLITS:
        raise InputError("--split", f"unknown split {split!r}; known: {list(SPLITS)}")
    records = read_records(dataset, split, subset)
    if subset is not None and not records:
        raise InputError(dataset, f"no {split} instructions of source {subset!r}")
    gallery = read_gallery(dataset, split)
    per_gallery: dict[str, list[str]] = {}
    for image_id, g in sorted(gallery.items()):
        per_gallery.setdefault(g["gallery_id"], []).append(image_id)
    queries = {}
    for r in records:
        for mode in MODES:
            side = r[mode]
            rel = frozenset(side["relevant_image_ids"])
            if side["image_id"] not in rel:
                raise InputError(Path(dataset) / f"{split}.jsonl", f"{r['instruction_id']}: {mode} relevant_image_ids "
                                 "lacks its own image_id (re-export the dataset)")
            order = (side["image_id"], *[i for i in side["relevant_image_ids"] if i != side["image_id"]])
            queries[(r["instruction_id"], mode)] = Query(r["instruction_id"], mode, r["env_id"], rel,
                                                         r.get("gallery_id", r["env_id"]), r["source"], order)
    all_ids = {r["instruction_id"] for r in read_records(dataset)}
    return queries, per_gallery, all_ids


def read_predictions(path, queries: dict, per_gallery: dict, all_ids: set, full: bool = False) -> dict[tuple, Ranked]:
    """The rankings of PREDICTIONS for ``queries``; ``full``: each must name its whole gallery (lab protocol)."""
    path = Path(path)
    gallery_sets = {g: set(ids) for g, ids in per_gallery.items()}
    out: dict[tuple, Ranked] = {}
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
        gal = gallery_sets.get(q.gallery, set())
        bad = [x for x in ranking if x not in gal]
        if bad:
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            raise InputError(path, f"image id {bad[0]!r} is not in the gallery {q.gallery} of this query "
                             f"({len(gal)} images; see galleries/){more}", lineno)
        if len(set(ranking)) != len(ranking):
            raise InputError(path, "ranking names an image twice", lineno)
        if full and len(ranking) != len(gal):
            raise InputError(path, f"the lab protocol scores every gallery image: this ranking names {len(ranking)} "
                             f"of the {len(gal)} images of gallery {q.gallery}", lineno)
        scores = obj.get("scores")
        if scores is not None:
            if not isinstance(scores, list) or len(scores) != len(ranking) or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and x == x for x in scores):
                raise InputError(path, "scores must be one number per ranked image", lineno)
            if any(b > a for a, b in zip(scores, scores[1:])):
                raise InputError(path, "scores must not increase along the ranking (best first)", lineno)
        out[key] = Ranked(ranking, scores)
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


def _ranking(r) -> list:
    return r.ranking if isinstance(r, Ranked) else r


def aggregate(queries: dict, rankings: dict) -> dict:
    result = {}
    for mode in MODES:
        rows = [query_metrics(_ranking(rankings[key]), q.relevant) for key, q in sorted(queries.items())
                if key[1] == mode]
        result[mode] = {m: (sum(r[m] for r in rows) / len(rows) if rows else 0.0) for m in METRICS}
    result["mean"] = {m: (result["target"][m] + result["receptacle"][m]) / 2 for m in METRICS}
    return result


def lab_places(ranked: Ranked, relevant_in_order) -> list[int]:
    """The lab's 0-based place of each relevant image (see the module docstring)."""
    ranking = ranked.ranking
    if ranked.scores is None:
        place_of = {x: i for i, x in enumerate(ranking)}
    else:
        place_of, first = {}, 0
        for i, (x, sc) in enumerate(zip(ranking, ranked.scores)):
            if i and sc != ranked.scores[i - 1]:
                first = i
            place_of[x] = first  # images scored higher: those before the first of its equal scores
    places: list[int] = []
    for x in relevant_in_order:
        p = place_of[x]
        while p in places:
            p += 1
        places.append(p)
    return places


def lab_query_metrics(places: list[int]) -> dict:
    """Exact values (fractions): the means below are then exact too, and rounded once at the end."""
    out = {"mrr": Fraction(100, min(places) + 1)}
    for k in LAB_KS:
        out[f"recall@{k}"] = Fraction(100 * sum(1 for p in places if p < k), len(places))
    return out


def lab_aggregate(queries: dict, rankings: dict, groups: dict, sources) -> dict:
    """source -> the lab's metrics over that source's galleries (``groups``: gallery_id -> {"source", ...}), in
    percent; None values where the source has no gallery in the split."""
    per_gallery: dict[str, list[dict]] = {}
    for key, q in sorted(queries.items()):
        per_gallery.setdefault(q.gallery, []).append(lab_query_metrics(lab_places(rankings[key], q.order)))
    out = {}
    for src in sources:
        galleries = [g for g, d in groups.items() if d["source"] == src]
        if not galleries:
            out[src] = {m: None for m in LAB_METRICS}
            continue
        total = {m: Fraction(0) for m in LAB_METRICS}
        for g in galleries:
            rows = per_gallery.get(g, [])
            if rows:  # the lab skips a gallery without queries but still divides by every gallery
                for m in LAB_METRICS:
                    total[m] += sum((r[m] for r in rows), Fraction(0)) / len(rows)
        out[src] = {m: float(total[m] / len(galleries)) for m in LAB_METRICS}
    return out


def lab_sources(groups: dict, subset: Optional[str]) -> list[str]:
    if subset is not None:
        return [subset]
    return sorted(set(SUBSET_SOURCES) | {d["source"] for d in groups.values()})


def evaluate(dataset, predictions, split: str = "test", subset: Optional[str] = None, protocol: str = "query") -> dict:
    if protocol not in PROTOCOLS:
        raise InputError("--protocol", f"unknown protocol {protocol!r}; known: {list(PROTOCOLS)}")
    queries, per_gallery, all_ids = load_queries(dataset, split, subset)
    rankings = read_predictions(predictions, queries, per_gallery, all_ids, full=protocol == "lab")
    if protocol == "query":
        return aggregate(queries, rankings)
    groups = read_groups(dataset, split)
    return {"protocol": "lab", "split": split,
            **lab_aggregate(queries, rankings, groups, lab_sources(groups, subset))}


def random_rankings(queries: dict, per_gallery: dict, seed: int = 0) -> dict[tuple, list[str]]:
    out = {}
    for key, q in sorted(queries.items()):
        ranking = list(per_gallery[q.gallery])
        random.Random(derive_seed(seed, "random-baseline", *key)).shuffle(ranking)
        out[key] = ranking
    return out


def random_baseline(dataset, split: str = "test", subset: Optional[str] = None, seed: int = 0,
                    save: Optional[str] = None, protocol: str = "query") -> dict:
    """The chance level: every query's gallery in a seeded random order (optionally saved as PREDICTIONS)."""
    queries, per_gallery, _ = load_queries(dataset, split, subset)
    rankings = random_rankings(queries, per_gallery, seed)
    if save:
        from ltrrie.core.io import atomic_write_text

        atomic_write_text(save, "".join(json.dumps({"instruction_id": i, "mode": m, "ranking": r}) + "\n"
                                        for (i, m), r in rankings.items()))
    if protocol == "lab":
        groups = read_groups(dataset, split)
        return {"protocol": "lab", "split": split, **lab_aggregate(
            queries, {k: Ranked(r) for k, r in rankings.items()}, groups, lab_sources(groups, subset))}
    return aggregate(queries, rankings)


def format_table(result: dict, title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'':<12}" + "".join(f"{m:>11}" for m in METRICS))
    for mode in (*MODES, "mean"):
        lines.append(f"{mode:<12}" + "".join(f"{100 * result[mode][m]:>10.1f}%" for m in METRICS))
    return "\n".join(lines)


def format_lab_table(result: dict, title: str = "") -> str:
    lines = [title] if title else []
    lines.append(f"{'[%]':<10}" + "".join(f"{m:>11}" for m in LAB_METRICS))
    for src, d in result.items():
        if src in ("protocol", "split"):
            continue
        name = {"hm3d": "HM3D-FC", "mp3d": "MP3D-FC"}.get(src, src)
        lines.append(f"{name:<10}" + "".join(f"{'-':>11}" if d[m] is None else f"{d[m]:>11.2f}" for m in LAB_METRICS))
    return "\n".join(lines)
