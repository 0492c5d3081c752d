"""Quality control: flags computed from the stored data and shown to the study owner, never applied on their own
(only a review decision accepts or rejects).

Annotation flags
  too_fast              server-side time on task under ``qc.min_seconds``
  too_short             fewer than ``qc.min_words`` words
  not_english           English score under ``qc.english_min_score`` (share of Latin-letter words, scaled down
                        when few are English function words: a cheap check, meant to catch other languages and
                        keyboard mashing, not to judge grammar)
  duplicate_own         the same normalised text as another annotation of the same annotator
  near_duplicate_own    character 4-gram Jaccard >= ``qc.near_duplicate`` with another of the same annotator
  duplicate_study       the same normalised text as an annotation of another annotator in the study
  near_duplicate_study  near-duplicate of another annotator's annotation
  gold_failed           a gold task whose expected boxes or words were not given
  beyond_k              imported (SoSci) when its pair had no free slot left
  bidi_control          contains a right-to-left / left-to-right control character (U+202A..U+202E,
                        U+2066..U+2069, U+200E, U+200F, U+061C), which can make the text display in another
                        order than it was typed (the admin page isolates each text, so it can't reorder the page)
Annotator flags (with at least ``qc.annotator_min_annotations`` annotations, except gold_failed)
  repeats               ``qc.annotator_repeat_fraction`` of their annotations are own (near-)duplicates
  too_fast              ``qc.annotator_fast_fraction`` of their annotations are too fast
  not_english           ``qc.annotator_not_english_fraction`` of their annotations are flagged not_english
  gold_failed           failed at least one gold task
"""
from __future__ import annotations

import hashlib
import re
import unicodedata
from collections import Counter, defaultdict
from dataclasses import dataclass
from typing import Iterable, Optional

import numpy as np

ANNOTATION_FLAGS = ("too_fast", "too_short", "not_english", "duplicate_own", "near_duplicate_own",
                    "duplicate_study", "near_duplicate_study", "gold_failed", "beyond_k", "bidi_control")
STICKY_FLAGS = ("gold_failed", "beyond_k")  # decided when the annotation was stored, kept by recomputation

ENGLISH_FUNCTION_WORDS = frozenset("""
a an the to of in on at by for from with into onto off over under above below behind beside between near next
and or but it its this that these those there here is are was be please could would can will you me my your i
up down left right front back top side inside out
""".split())

_WORD = re.compile(r"[^\W\d_]+", re.UNICODE)
_SPACE = re.compile(r"\s+")
_PUNCT = re.compile(r"[^\w\s]", re.UNICODE)


def normalize(text: str) -> str:
    t = unicodedata.normalize("NFKC", text).casefold()
    t = _PUNCT.sub(" ", t)
    return _SPACE.sub(" ", t).strip()


def norm_hash(text: str) -> str:
    return hashlib.sha1(normalize(text).encode("utf-8")).hexdigest()


def words(text: str) -> list[str]:
    return _WORD.findall(text.casefold())


def english_score(text: str) -> float:
    """Share of words in Latin letters, scaled down when fewer than a fifth are English function words (about
    a third of the words of an English sentence are)."""
    ws = words(text)
    if not ws:
        return 0.0
    latin = sum(all("a" <= c <= "z" for c in w) for w in ws) / len(ws)
    function = sum(w in ENGLISH_FUNCTION_WORDS for w in ws) / len(ws)
    return latin * min(1.0, function / 0.2)


def shingles(text: str, n: int = 4) -> set[str]:
    t = normalize(text)
    if len(t) <= n:
        return {t} if t else set()
    return {t[i:i + n] for i in range(len(t) - n + 1)}


def jaccard(a: set, b: set) -> float:
    if not a and not b:
        return 1.0
    return len(a & b) / len(a | b)


BIDI_CONTROLS = re.compile("[\u202a-\u202e\u2066-\u2069\u200e\u200f\u061c]")


def local_flags(text: str, seconds: Optional[float], qc: dict) -> list[str]:
    """The flags that need only the annotation itself."""
    flags = []
    if seconds is not None and seconds < float(qc["min_seconds"]):
        flags.append("too_fast")
    if len(words(text)) < int(qc["min_words"]):
        flags.append("too_short")
    if english_score(text) < float(qc["english_min_score"]):
        flags.append("not_english")
    if BIDI_CONTROLS.search(text):
        flags.append("bidi_control")
    return flags


def gold_failed(expect: Optional[dict], text: str, target_instance_id, receptacle_instance_id) -> bool:
    if not expect:
        return False
    for key, got in (("target_instance_id", target_instance_id), ("receptacle_instance_id", receptacle_instance_id)):
        if expect.get(key) is not None and got != expect[key]:
            return True
    toks = set(words(text))
    norm = " " + normalize(text) + " "
    for group in expect.get("words") or []:
        if not any((w in toks) or (" " + w.casefold() + " " in norm) for w in group):
            return True
    return False


# -- near-duplicates over a whole study: an exact similarity join (prefix filtering), no pair missed ---------------
def similar_sets(sets: list, threshold: float) -> list[tuple[int, int]]:
    """Index pairs (i < j) of the sets whose Jaccard is >= ``threshold`` (> 0), all of them: the AllPairs join.
    Tokens are ordered rarest first; a set of n tokens is indexed by its first n - ceil(threshold * n) + 1 (two sets
    that similar share at least ceil(threshold * max size) tokens, so one of those), sets are taken smallest first
    and only partners of at least threshold * n tokens are checked exactly. Instructions written from one template
    share their common 4-grams, which then sit at the end of the order and are never indexed: their candidates are
    the few sets that share a rare 4-gram, where comparing every pair (or MinHash banding, which makes candidates of
    Jaccard 0.6-0.7 pairs) is quadratic. The join itself is compiled (:func:`annotation_site.qc_kernels.all_pairs`:
    a candidate's overlap by merging the two sets' sorted token ranks); the pairs come back sorted."""
    t = float(threshold)
    if t <= 0:
        raise ValueError("threshold must be > 0")
    freq: dict = defaultdict(int)
    for st in sets:
        for tok in st:
            freq[tok] += 1
    from annotation_site.qc_kernels import all_pairs

    rank = {tok: r for r, tok in enumerate(sorted(freq, key=lambda x: (freq[x], x)))}  # rarest first
    sizes = np.array([len(st) for st in sets], np.int64)
    rows = np.repeat(np.arange(len(sets), dtype=np.int64), sizes)
    cols = np.fromiter((rank[tok] for st in sets for tok in st), np.int64, count=int(sizes.sum()))
    cols = cols[np.argsort(rows * max(1, len(rank)) + cols, kind="stable")]  # each set's ranks ascending
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    prefix = np.minimum(sizes - np.ceil(t * sizes - 1e-9).astype(np.int64) + 1, sizes)
    a, b = all_pairs(cols, starts, prefix, np.argsort(sizes, kind="stable").astype(np.int64), t)
    keep = np.lexsort((b, a))
    return list(zip(a[keep].tolist(), b[keep].tolist()))


def near_duplicate_pairs(texts: dict[str, str], threshold: float) -> list[tuple[str, str]]:
    """Pairs of ids whose texts have 4-gram Jaccard >= threshold (exact duplicates included)."""
    groups: dict[frozenset, list[str]] = defaultdict(list)
    for k, t in texts.items():
        groups[frozenset(shingles(t))].append(k)
    keys = list(groups)
    out = set()
    for members in groups.values():  # the same shingles: Jaccard 1
        out.update((a, b) if a < b else (b, a) for x, a in enumerate(members) for b in members[x + 1:])
    for i, j in similar_sets(keys, threshold):
        out.update((a, b) if a < b else (b, a) for a in groups[keys[i]] for b in groups[keys[j]])
    return sorted(out)


@dataclass
class Item:
    id: str
    annotator: int
    text: str
    seconds: Optional[float]
    stored_flags: tuple = ()

    @property
    def gold_failed(self) -> bool:
        return "gold_failed" in self.stored_flags


@dataclass
class StudyQC:
    annotation_flags: dict[str, list[str]]
    annotator_flags: dict[int, list[str]]
    annotator_stats: dict[int, dict]


def compute(items: Iterable[Item], qc: dict) -> StudyQC:
    items = list(items)
    flags: dict[str, set[str]] = {it.id: set(local_flags(it.text, it.seconds, qc)) for it in items}
    for it in items:
        flags[it.id].update(f for f in it.stored_flags if f in STICKY_FLAGS)
    by_hash: dict[str, list[Item]] = defaultdict(list)
    for it in items:
        by_hash[norm_hash(it.text)].append(it)
    for group in by_hash.values():
        if len(group) < 2:
            continue
        per = Counter(it.annotator for it in group)
        for it in group:
            if per[it.annotator] > 1:
                flags[it.id].add("duplicate_own")
            if len(per) > 1:
                flags[it.id].add("duplicate_study")
    # near-duplicates between different texts, group by group (a group: one normalised text, so one set of
    # shingles): an item is near_duplicate_own when a similar group has its annotator, _study when another's
    groups = list(by_hash.values())
    annotators_of = [{it.annotator for it in g} for g in groups]
    for gi, gj in similar_sets([frozenset(shingles(g[0].text)) for g in groups], float(qc["near_duplicate"])):
        for mine, other in ((gi, gj), (gj, gi)):
            theirs = annotators_of[other]
            for it in groups[mine]:
                if it.annotator in theirs:
                    flags[it.id].add("near_duplicate_own")
                if len(theirs) > 1 or it.annotator not in theirs:
                    flags[it.id].add("near_duplicate_study")

    per_annotator: dict[int, list[Item]] = defaultdict(list)
    for it in items:
        per_annotator[it.annotator].append(it)
    annotator_flags, stats = {}, {}
    min_n = int(qc["annotator_min_annotations"])
    for a, its in per_annotator.items():
        n = len(its)
        share = lambda names: sum(1 for it in its if flags[it.id] & set(names)) / n  # noqa: E731
        secs = [it.seconds for it in its if it.seconds is not None]
        st = {"annotations": n, "median_seconds": float(np.median(secs)) if secs else None,
              "repeat_share": share(("duplicate_own", "near_duplicate_own")), "fast_share": share(("too_fast",)),
              "not_english_share": share(("not_english",)), "gold_failed": sum(it.gold_failed for it in its)}
        f = []
        if n >= min_n:
            if st["repeat_share"] >= float(qc["annotator_repeat_fraction"]):
                f.append("repeats")
            if st["fast_share"] >= float(qc["annotator_fast_fraction"]):
                f.append("too_fast")
            if st["not_english_share"] >= float(qc["annotator_not_english_fraction"]):
                f.append("not_english")
        if st["gold_failed"]:
            f.append("gold_failed")
        annotator_flags[a] = f
        stats[a] = st
    order = {name: i for i, name in enumerate(ANNOTATION_FLAGS)}
    return StudyQC({k: sorted(v, key=order.get) for k, v in flags.items()}, annotator_flags, stats)
