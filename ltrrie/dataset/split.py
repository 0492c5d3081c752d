"""Split whole environments into train / val / test with exact sample and environment counts.

No environment is ever in two splits: the unit of assignment is the environment, and :func:`assign` asserts it.

Targets give, per split, a number of samples and a number of environments, and optionally a per-source breakdown
(e.g. the HM3D-FC and MP3D-FC test subsets) with galleries (``groups``). They rank in three tiers:

(a) the split totals (samples and environments of train, val, test): hard, exact whenever reachable;
(b) the structure: environments per source and the groups (their number, and their sizes within ``group_size``):
    met whenever reachable together with (a);
(c) the per-source sample counts: a preference, as close as (a) and (b) allow.

A split is solved as one problem. First the totals: dynamic programming over the free environments, one bitset
of reachable sample sums per environment count (Python integers as bitsets: a row update is one shift and one or),
gives the reachable (environments, samples) nearest the split's totals (exact when reachable; else the closest by
the sum of relative differences |dn|/n + |dk|/k, then the absolute ones, within a window of up to about twice the
target). Then the same tables per source (one per source that has a target, one for all other sources) give every
(environments, samples) each source can hold; a min-plus combination over the sources picks the shares that sum to
those totals at the least cost, structure misses first (distance of a source's environment count from its target
and from the range its groups allow), then the preference (|samples - wanted| per source). Last a seeded walk back
through each source's tables picks one of the exact subsets: environments are visited in a seeded order and, where
both keeping and leaving an environment still reach the share, it is kept with the probability (environments still
to pick) / (environments still to visit), so every environment has the same chance to land in the small splits.
A large target (train) is solved through its complement (the few environments it leaves out).

The splits are solved in turn, test and val first, then train, on the environments still free; when the result
misses a hard tier the sequence is retried with other seeded tie-breaks (a few attempts) and the best kept, by
(a), then (b), then (c). When (a) or (b) is still missed and few environments are free (``SEARCH_MAX_FREE``), a
backtracking search over every assignment (bounded) decides whether the totals are reachable at all, and takes the
best assignment that meets them (by (b), then (c)); the report's ``search`` says what it found. A split without a
target (train, by default) takes every environment left; with a train target, environments that fit no split are
reported and written as unused (split null).

Galleries (groups): the gallery of a query is the images of its group of environments. A per-source target may ask
for ``groups``: a number (the source's environments of that split are partitioned into that many groups, each of
``group_size: [min, max]`` environments when given, of near-equal gallery size counted in images: seeded, largest
first into the lightest group that keeps the sizes reachable, then moves and swaps between groups while they make
the sizes more even) or the groups themselves (a list of groups, each a list of env ids or lab environment ids, or
a lab group id, lab ids joined by ``-``); listed environments are put in that split and source as given. Without
``groups`` every environment is its own gallery. split.json records every split's groups with their
``gallery_id`` (the lab's group id: its members' lab environment ids joined by ``-``, see
:mod:`ltrrie.dataset.lab_ids`); the report gives, per tier, whether it held and by how much it missed.
"""
from __future__ import annotations

import json
import random
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core.errors import InputError
from ltrrie.core.records import Source
from ltrrie.core.seeds import derive_seed

SPLITS = ("train", "val", "test")
SOURCES = tuple(sorted(get_args(Source)))
SPLIT_JSON = "split.json"
MAX_ATTEMPTS = 8
SEARCH_MAX_FREE = 16  # the exhaustive fallback runs on at most this many free environments ...
SEARCH_BUDGET = 100_000  # ... and visits at most this many partial assignments,
LEAF_VISITS = 20  # a complete one counting as this many (make_report judges it)


class SplitOptions(BaseModel):
    """The options of ``ltrrie split`` (its flags)."""

    model_config = ConfigDict(extra="forbid")
    targets: str = Field("paper", description="`paper`, `scaled` or a JSON/YAML targets file (see below)")
    seed: int = Field(0, description="seed of the assignment (ties, and the galleries' grouping)")

# The paper's split (DM2RM, LTRRIE-FC): 5,814 / 354 / 413 samples in 690 / 42 / 42 environments (published). The
# lab's code (RelaX-Former) holds val and test each as 40 HM3D scenes in 9 groups of 2-6 scenes (one gallery each)
# plus 2 MP3D scans. The per-source sample counts are not published; these are assumed (a preference, tier (c)):
# HM3D val 183 / test 182 from the group sizes in the lab's merge_env.py (366 and 364 records, two per
# instruction), MP3D the rest of the paper's totals.
LAB_GROUP_SIZE = [2, 6]
PAPER_TARGETS = {
    "train": {"samples": 5814, "environments": 690},
    "val": {"samples": 354, "environments": 42, "sources": {
        "hm3d": {"samples": 183, "environments": 40, "groups": 9, "group_size": LAB_GROUP_SIZE},
        "mp3d": {"samples": 171, "environments": 2}}},
    "test": {"samples": 413, "environments": 42, "sources": {
        "hm3d": {"samples": 182, "environments": 40, "groups": 9, "group_size": LAB_GROUP_SIZE},
        "mp3d": {"samples": 231, "environments": 2}}},
}


@dataclass(frozen=True)
class Env:
    env_id: str
    source: str
    samples: int
    images: int = 0  # distinct images its samples use (the gallery size): the weight of group balancing


@dataclass(frozen=True)
class Target:
    """One split's (``source`` None) or one source's target: ``samples`` in ``environments``; None = free.
    ``groups``: None (each environment its own gallery), a number of groups, or the groups as tuples of ids;
    ``group_size``: (min, max or None) environments per group, or None (no bounds)."""
    split: str
    source: Optional[str]
    samples: Optional[int]
    environments: Optional[int]
    groups: "int | tuple[tuple[str, ...], ...] | None" = None
    group_size: "tuple[int, Optional[int]] | None" = None

    @property
    def pinned(self) -> list[str]:
        """Environments the explicit groups put here."""
        return [e for g in self.groups for e in g] if isinstance(self.groups, tuple) else []


@dataclass
class Targets:
    """Parsed targets: per split totals and optional per-source breakdowns. A split absent from ``totals`` takes
    what is left (only train may be absent)."""
    totals: dict[str, Target] = field(default_factory=dict)
    by_source: dict[str, dict[str, Target]] = field(default_factory=dict)

    def order(self) -> list[str]:
        """The splits with a target, in solving order: test, val, train."""
        return [s for s in ("test", "val", "train") if s in self.totals]

    def subproblems(self) -> list[Target]:
        """Per-source val/test targets, then whole-split targets, then train (the order a greedy fill uses)."""
        order = {"test": 0, "val": 1, "train": 2}
        out = []
        for split in sorted(self.totals, key=order.get):
            if self.by_source.get(split):
                out.extend(self.by_source[split][s] for s in sorted(self.by_source[split]))
            else:
                out.append(self.totals[split])
        return sorted(out, key=lambda t: (t.split == "train", t.source is None, order[t.split], t.source or ""))

    def to_dict(self) -> dict:
        out = {}
        for split, t in self.totals.items():
            d = {"samples": t.samples, "environments": t.environments}
            if self.by_source.get(split):
                d["sources"] = {}
                for s, st in sorted(self.by_source[split].items()):
                    d["sources"][s] = {"samples": st.samples, "environments": st.environments}
                    if st.groups is not None:
                        d["sources"][s]["groups"] = st.groups if isinstance(st.groups, int) else \
                            [list(g) for g in st.groups]
                    if st.group_size is not None:
                        d["sources"][s]["group_size"] = list(st.group_size)
            out[split] = d
        return out


def parse_targets(obj, where="targets") -> Targets:
    if not isinstance(obj, dict):
        raise InputError(where, "targets must be an object {split: {samples, environments, sources?}}")
    unknown = set(obj) - set(SPLITS)
    if unknown:
        raise InputError(where, f"unknown split(s) {sorted(unknown)}; known: {list(SPLITS)}")
    for split in ("val", "test"):
        if split not in obj:
            raise InputError(where, f"no target for {split!r} (only train may be left out: it then takes the rest)")
    t = Targets()

    def count(d, key, ctx):
        v = d.get(key)
        if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
            raise InputError(where, f"{ctx}.{key} must be a non-negative integer, got {v!r}")
        return v

    for split, d in obj.items():
        if not isinstance(d, dict):
            raise InputError(where, f"{split} must be an object with samples / environments")
        bad = set(d) - {"samples", "environments", "sources"}
        if bad:
            raise InputError(where, f"{split}: unknown key(s) {sorted(bad)}")
        total = Target(split, None, count(d, "samples", split), count(d, "environments", split))
        sources = d.get("sources") or {}
        if not isinstance(sources, dict):
            raise InputError(where, f"{split}.sources must be an object {{source: {{samples, environments}}}}")
        srcs = {}
        for src, sd in sources.items():
            if src not in SOURCES:
                raise InputError(where, f"{split}.sources: unknown source {src!r}; known: {list(SOURCES)}")
            keys = {"samples", "environments", "groups", "group_size"}
            if not isinstance(sd, dict) or set(sd) - keys:
                raise InputError(where, f"{split}.sources.{src} must be an object with samples / environments "
                                 "(and optionally groups, group_size)")
            ctx = f"{split}.{src}"
            groups = _parse_groups(sd.get("groups"), where, ctx)
            size = _parse_group_size(sd.get("group_size"), groups, where, ctx)
            envs = count(sd, "environments", ctx)
            if isinstance(groups, tuple):
                n = sum(len(g) for g in groups)
                if envs is not None and envs != n:
                    raise InputError(where, f"{ctx}: {n} environments in its groups but environments is {envs}")
                envs = n
            srcs[src] = Target(split, src, count(sd, "samples", ctx), envs, groups, size)
        for key in ("samples", "environments"):
            given = [getattr(s, key) for s in srcs.values()]
            if srcs and None not in given and getattr(total, key) is not None and sum(given) != getattr(total, key):
                raise InputError(where, f"{split}: the sources' {key} sum to {sum(given)}, not {getattr(total, key)}")
            if srcs and getattr(total, key) is None and None not in given:
                total = replace(total, **{key: sum(given)})
        t.totals[split] = total
        if srcs:
            t.by_source[split] = srcs
    return t


def _parse_groups(v, where, ctx):
    """None, a number of groups (>= 1), or a list of groups (each a list of ids or a lab group id ``a-b-c``)."""
    if v is None:
        return None
    if isinstance(v, int) and not isinstance(v, bool):
        if v < 1:
            raise InputError(where, f"{ctx}.groups must be at least 1, got {v}")
        return v
    if not isinstance(v, list) or not v:
        raise InputError(where, f"{ctx}.groups must be a number or a non-empty list of groups, got {v!r}")
    out, seen = [], set()
    for i, g in enumerate(v):
        ids = g.split("-") if isinstance(g, str) else g
        if not isinstance(ids, list) or not ids or not all(isinstance(x, str) and x for x in ids):
            raise InputError(where, f"{ctx}.groups[{i}] must be a list of environment ids or a lab group id "
                             f"(ids joined by '-'), got {g!r}")
        for x in ids:
            if x in seen:
                raise InputError(where, f"{ctx}.groups: {x!r} is in two groups")
            seen.add(x)
        out.append(tuple(ids))
    return tuple(out)


def _parse_group_size(v, groups, where, ctx):
    """None, or [min, max] environments per group (max may be null: no upper bound); only beside groups."""
    if v is None:
        return None
    if groups is None:
        raise InputError(where, f"{ctx}.group_size needs groups (a number of groups or the groups themselves)")
    ok = isinstance(v, list) and len(v) == 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v[:1]) \
        and (v[1] is None or (isinstance(v[1], int) and not isinstance(v[1], bool)))
    if not ok or v[0] < 1 or (v[1] is not None and v[1] < v[0]):
        raise InputError(where, f"{ctx}.group_size must be [min, max] environments per group with "
                         f"1 <= min <= max (max may be null), got {v!r}")
    return (v[0], v[1])


def resolve_groups(targets: Targets, envs: list[Env], lab_env: dict[str, str], where="targets") -> Targets:
    """Explicit groups name environments by env id or by lab environment id: map them to env ids and check that
    each exists, is of the group's source and is listed once in all."""
    by_lab = {v: k for k, v in lab_env.items()}
    source_of = {e.env_id: e.source for e in envs}
    seen: dict[str, str] = {}
    t = Targets(dict(targets.totals), {s: dict(v) for s, v in targets.by_source.items()})
    for split, per in t.by_source.items():
        for src, st in per.items():
            if not isinstance(st.groups, tuple):
                continue
            groups = []
            for g in st.groups:
                ids = []
                for x in g:
                    env_id = x if x in source_of else by_lab.get(x)
                    ctx = f"{split}.sources.{src}.groups"
                    if env_id is None:
                        raise InputError(where, f"{ctx}: {x!r} is no environment of this build (an env id or a lab "
                                         "environment id such as the HM3D scene hash)")
                    if source_of[env_id] != src:
                        raise InputError(where, f"{ctx}: {x!r} is a {source_of[env_id]} environment, not {src}")
                    if env_id in seen:
                        raise InputError(where, f"{ctx}: {x!r} is also listed in {seen[env_id]}")
                    seen[env_id] = f"{split}.{src}"
                    ids.append(env_id)
                groups.append(tuple(sorted(ids)))
            per[src] = replace(st, groups=tuple(groups))
    return t


def scaled_targets(envs: list[Env]) -> Targets:
    """The paper's environment shares (42 of 774 for val and for test) scaled to this build, at least one
    environment each when there are three or more; each split's environments shared among the sources in
    proportion to their environment counts (largest remainder); sample counts free; train takes the rest. HM3D
    environments are grouped into galleries as in the lab's code (9 groups per 40 scenes, at least 1, of 2-6
    scenes each)."""
    n = len(envs)
    per_source: dict[str, int] = {}
    for e in envs:
        per_source[e.source] = per_source.get(e.source, 0) + 1
    obj: dict = {}
    for split in ("val", "test"):
        k = max(1, round(n * PAPER_TARGETS[split]["environments"] / 774)) if n >= 3 else 0
        shares = {s: k * c / n for s, c in per_source.items()} if n else {}
        alloc = {s: int(v) for s, v in shares.items()}
        for s in sorted(shares, key=lambda s: (-(shares[s] - alloc[s]), s))[:k - sum(alloc.values())]:
            alloc[s] += 1
        obj[split] = {"environments": k,
                      "sources": {s: {"environments": v} for s, v in sorted(alloc.items())}}
        hm = PAPER_TARGETS[split]["sources"]["hm3d"]
        if alloc.get("hm3d", 0) >= hm["group_size"][0]:  # the lab's HM3D galleries: 40 scenes in 9 groups
            obj[split]["sources"]["hm3d"]["groups"] = max(1, round(alloc["hm3d"] * hm["groups"] / hm["environments"]))
            obj[split]["sources"]["hm3d"]["group_size"] = hm["group_size"]
    return parse_targets(obj, "scaled")


def load_targets(spec: Optional[str], envs: Optional[list[Env]] = None) -> Targets:
    """``None`` or ``paper`` -> the paper's split; ``scaled`` -> :func:`scaled_targets` of ``envs``; else a JSON or
    YAML file."""
    if spec is None or spec == "paper":
        return parse_targets(PAPER_TARGETS, "paper")
    if spec == "scaled":
        if envs is None:
            raise InputError("--targets", "scaled targets need the build's environments")
        return scaled_targets(envs)
    path = Path(spec)
    if not path.exists():
        raise InputError(path, "targets file not found (or use --targets paper or --targets scaled)")
    text = path.read_text(encoding="utf-8")
    try:
        if path.suffix in (".yaml", ".yml"):
            import yaml

            obj = yaml.safe_load(text)
        else:
            obj = json.loads(text)
    except Exception as e:  # noqa: BLE001 - any parse error is the user's file
        raise InputError(path, f"cannot parse targets: {e}") from None
    return parse_targets(obj, str(path))


# ---------------------------------------------------------------------------------------------------------------
# the exact solver

BIG = 10 ** 7  # one structure miss outweighs any preference miss
INF = 1 << 60


def _loss(n, k, n_t, k_t):
    dn = abs(n - n_t) if n_t is not None else 0
    dk = abs(k - k_t) if k_t is not None else 0
    return (dn / max(n_t or 0, 1) + dk / max(k_t or 0, 1), dn + dk, n, k)


def _tables(weights: list[int], ncap: int, kcap: int, track_k: bool) -> tuple[list, list]:
    """Reachability DP: ``table[k]`` has bit n set <=> some subset of the items so far has k items of weight n
    (k and n capped). Returns the final table and the table before each item (for the walk back)."""
    mask = (1 << (ncap + 1)) - 1
    table = [1] + [0] * kcap
    tables = []
    for w in weights:
        tables.append(table)
        if track_k:
            new = [table[0]]
            for k in range(1, kcap + 1):
                prev = table[k - 1]
                new.append((table[k] | (prev << w)) & mask if prev else table[k])
        else:
            new = [(table[0] | (table[0] << w)) & mask]
        table = new
    return table, tables


def _closest(table: list, n_t: int, loss, track_n: bool) -> tuple[int, int]:
    """The best reachable (n, k) by ``loss(n, k)``: per environment count, the reachable sums nearest ``n_t``."""
    best = None
    for k, row in enumerate(table):
        if not row:
            continue
        cands = [0]
        if track_n:
            below = row & ((1 << (n_t + 1)) - 1)
            above = row >> n_t
            cands = ([below.bit_length() - 1] if below else []) + \
                    ([n_t + (above & -above).bit_length() - 1] if above else [])
        for n in cands:
            key = loss(n, k)
            if best is None or key < best[0]:
                best = (key, n, k)
    return best[1], best[2]


def _bits(row: int, cap: int) -> np.ndarray:
    """The set bits of ``row`` (< 2**(cap+1)) as an array of ints."""
    raw = np.frombuffer(row.to_bytes(cap // 8 + 1, "little"), np.uint8)
    return np.flatnonzero(np.unpackbits(raw, bitorder="little"))


def _walk(items: list[tuple[str, int]], tables: list, n: int, k: int, track_k: bool, rng: random.Random) -> list[str]:
    """A seeded walk back through ``tables`` from the reachable (n, k): keep item i when needed, or with the
    probability that spreads picks evenly."""
    chosen = []
    w_left = sum(w for _, w in items)
    for i in range(len(items) - 1, -1, -1):
        w = items[i][1]
        prev = tables[i]
        kk = k - 1 if track_k else k
        take_ok = kk >= 0 and n >= w and (prev[kk] >> (n - w)) & 1
        skip_ok = (prev[k] >> n) & 1
        if take_ok and skip_ok:
            p = k / (i + 1) if track_k else (n / w_left if w_left else 0.0)
            take = rng.random() < p
        else:
            take = bool(take_ok)
        if take:
            chosen.append(items[i][0])
            n -= w
            k = kk
        w_left -= w
    assert n == 0 and k == 0, "walk-back did not reach the empty state"
    return chosen[::-1]


@dataclass
class _Share:
    """What one split wants of one source (or, source None, of every source without a target), for the solver:
    ``k_ranges`` its environment count should lie in (the structure: the miss is the distance), ``n_pref`` the
    samples it should hold (the preference)."""
    k_ranges: tuple = ()
    n_pref: Optional[int] = None


@dataclass
class _Bucket:
    share: _Share
    items: list  # (env_id, samples) in the seeded order
    comp: bool  # solved through the complement: (k, n) here are what the split leaves out
    track_k: bool = False
    track_n: bool = False
    tables: list = field(default_factory=list)
    cost: Optional[np.ndarray] = None  # [kc, nc] -> least cost of a share at that coordinate
    at: Optional[np.ndarray] = None  # [kc, nc, 2] -> the bucket's (k, n) there

    def costs(self, k: int, ns: np.ndarray) -> np.ndarray:
        """Cost of holding k environments of ``ns`` samples (in the solved space): structure * BIG + preference."""
        m, t = len(self.items), sum(w for _, w in self.items)
        if self.comp:
            k, ns = m - k, t - ns
        b = sum(max(lo - k, 0, k - hi) for lo, hi in self.share.k_ranges)
        c = np.abs(ns - self.share.n_pref) if self.share.n_pref is not None else np.zeros_like(ns)
        return b * BIG + c


def _solve_split(pool: list[Env], n_target: Optional[int], k_target: Optional[int], shares: dict[str, _Share],
                 rng: random.Random) -> list[str]:
    """Ids of the environments of ``pool`` (in its order) that one split takes (see the module docstring):
    totals (n_target samples in k_target environments) exact when reachable, else the closest; then the shares of
    the sources with a ``_Share`` (others share one bucket), least structure miss first, then preference."""
    m, total = len(pool), sum(e.samples for e in pool)
    if m == 0:
        return []
    comp = (k_target is not None and k_target > m - k_target) or \
        (k_target is None and n_target is not None and n_target > total - n_target)
    n_s = None if n_target is None else (total - n_target if comp else n_target)
    k_s = None if k_target is None else (m - k_target if comp else k_target)
    track_n, track_k = n_s is not None, k_s is not None

    def loss(n, k):  # in the solved space, judged in the split's
        return _loss(total - n, m - k, n_target, k_target) if comp else _loss(n, k, n_target, k_target)

    # (a) the totals: the reachable (k, n) nearest the target, over every free environment
    weights = [e.samples if track_n else 0 for e in pool]
    if track_n or track_k:
        exact_n, exact_k = (n_s if track_n else 0), (k_s if track_k else 0)
        table = None
        if exact_n >= 0 and 0 <= exact_k <= m:
            table, _ = _tables(weights, exact_n, exact_k, track_k)
        if table is not None and (table[exact_k] >> exact_n) & 1:
            n_star, k_star = exact_n, exact_k
        else:
            ncap = min(total, 2 * max(n_s, 0) + 2 * max(weights)) if track_n else 0
            kcap = min(m, 2 * max(k_s, 0) + 2) if track_k else 0
            table, _ = _tables(weights, ncap, kcap, track_k)
            n_star, k_star = _closest(table, min(max(n_s or 0, 0), ncap), loss, track_n)
    else:
        n_star = k_star = 0
    kc_max, nc_max = (k_star if track_k else 0), (n_star if track_n else 0)

    # (b), (c): the sources' shares of those totals
    groups: dict[Optional[str], list[Env]] = {}
    for e in pool:
        groups.setdefault(e.source if e.source in shares else None, []).append(e)
    buckets = []
    for key, envs in groups.items():
        b = _Bucket(shares.get(key, _Share()), [(e.env_id, e.samples) for e in envs], comp)
        bm, bt = len(b.items), sum(w for _, w in b.items)
        pref = b.share.n_pref
        pref_s = None if pref is None else (bt - pref if comp else pref)
        b.track_k = track_k or bool(b.share.k_ranges)
        b.track_n = track_n or pref is not None
        kcap = min(bm, k_star) if track_k else (bm if b.track_k else 0)
        ws = [w if b.track_n else 0 for _, w in b.items]
        ncap = min(bt, n_star) if track_n else (min(bt, 2 * max(pref_s, 0) + 2 * max(ws)) if b.track_n else 0)
        table, b.tables = _tables(ws, ncap, kcap, b.track_k)
        b.cost = np.full((kc_max + 1, nc_max + 1), INF, dtype=np.int64)
        b.at = np.zeros((kc_max + 1, nc_max + 1, 2), dtype=np.int64)
        for k, row in enumerate(table):
            if not row:
                continue
            ns = _bits(row, ncap)
            cs = b.costs(k, ns)
            kc = k if track_k else 0
            if track_n:
                better = cs < b.cost[kc, ns]
                b.cost[kc, ns[better]] = cs[better]
                b.at[kc, ns[better]] = np.stack([np.full(better.sum(), k), ns[better]], axis=1)
            else:
                j = int(np.argmin(cs))
                if cs[j] < b.cost[kc, 0]:
                    b.cost[kc, 0], b.at[kc, 0] = cs[j], (k, ns[j])
        buckets.append(b)
    # the largest first, the second largest last (evaluated only at the totals), the others combined between
    buckets.sort(key=lambda b: -int((b.cost < INF).sum()))
    order = [buckets[0], *buckets[2:], *buckets[1:2]]
    prefix = [order[0].cost]
    for b in order[1:-1]:
        prefix.append(_minplus(prefix[-1], b.cost))
    picks: list[tuple[int, int]] = []  # per bucket in ``order``: its (kc, nc)
    kc, nc = kc_max, nc_max
    if len(order) > 1:
        last = order[-1].cost
        q = prefix[-1][::-1, ::-1] + last  # q[a, b] = prefix[kc_max - a, nc_max - b] + last[a, b]
        best = int(q.min())
        assert best < INF, "the totals' point is not reachable by the sources"
        cells = np.argwhere(q == best)
        a, bb = (int(x) for x in cells[rng.randrange(len(cells))])
        picks.append((a, bb))
        kc, nc = kc - a, nc - bb
        for i in range(len(order) - 2, 0, -1):  # back through the combined buckets
            a, bb = _minplus_arg(prefix[i - 1], order[i].cost, kc, nc, prefix[i][kc, nc])
            picks.append((a, bb))
            kc, nc = kc - a, nc - bb
    picks.append((kc, nc))
    picks.reverse()
    chosen: set[str] = set()
    for b, (a, bb) in zip(order, picks):
        assert b.cost[a, bb] < INF
        k, n = (int(x) for x in b.at[a, bb])
        chosen.update(_walk(b.items if b.track_n else [(i, 0) for i, _ in b.items], b.tables, n, k, b.track_k, rng))
    ids = [e.env_id for e in pool]
    return [i for i in ids if (i in chosen) != comp]


def _minplus(p: np.ndarray, c: np.ndarray) -> np.ndarray:
    """out[k, n] = min over (a, b) of p[k - a, n - b] + c[a, b] (same shape, cells past it dropped)."""
    out = np.full_like(p, INF)
    K, N = p.shape
    for a, b in np.argwhere(c < INF):
        view = out[a:, b:]
        np.minimum(view, p[:K - a, :N - b] + c[a, b], out=view)
    return np.minimum(out, INF)


def _minplus_arg(p: np.ndarray, c: np.ndarray, k: int, n: int, value: int) -> tuple[int, int]:
    """A cell (a, b) of ``c`` with p[k - a, n - b] + c[a, b] == value."""
    sub = c[:k + 1, :n + 1] + p[:k + 1, :n + 1][::-1, ::-1]
    cells = np.argwhere(sub == value)
    assert len(cells), "min-plus walk back found no cell"
    return int(cells[0][0]), int(cells[0][1])


def choose_subset(items: list[tuple[str, int]], n_target: Optional[int], k_target: Optional[int],
                  rng: random.Random) -> list[str]:
    """Ids of a subset of ``items`` ((id, weight), in the order given) with exactly ``k_target`` items of total weight
    ``n_target`` when one exists, else the closest (see module docstring). None for a target = not constrained."""
    if n_target is None and k_target is None:
        return [i for i, _ in items]
    return _solve_split([Env(i, "", w) for i, w in items], n_target, k_target, {}, rng)


# ---------------------------------------------------------------------------------------------------------------
# assignment of environments to splits


@dataclass
class Assignment:
    split_of: dict[str, Optional[str]]  # env_id -> split (None = unused)
    report: dict
    exact: bool
    loss: tuple


def _count(envs: list[Env], split_of, split, source=None):
    sel = [e for e in envs if split_of.get(e.env_id) == split and (source is None or e.source == source)]
    return sum(e.samples for e in sel), len(sel)


def _group_range(t: Target) -> Optional[tuple[int, float]]:
    """The environment counts a number of groups allows: g * min .. g * max (at least one environment a group)."""
    if not isinstance(t.groups, int):
        return None
    lo, hi = t.group_size or (1, None)
    return t.groups * lo, (float("inf") if hi is None else t.groups * hi)


def _shares(targets: Targets, split: str, envs: list[Env], split_of: dict) -> tuple:
    """One split's remaining totals and per-source shares, less what its explicit groups already put there."""
    t = targets.totals[split]
    pn, pk = _count(envs, split_of, split)
    n = None if t.samples is None else max(t.samples - pn, 0)
    k = None if t.environments is None else max(t.environments - pk, 0)
    shares = {}
    for src, st in targets.by_source.get(split, {}).items():
        sn, sk = _count(envs, split_of, split, src)
        ranges = []
        if st.environments is not None:
            ranges.append((max(st.environments - sk, 0),) * 2)
        r = _group_range(st)
        if r is not None:
            ranges.append(r)
        pref = None if st.samples is None else max(st.samples - sn, 0)
        if ranges or pref is not None:
            shares[src] = _Share(tuple(ranges), pref)
    return n, k, shares


def _pin(envs: list[Env], targets: Targets) -> dict[str, Optional[str]]:
    split_of: dict[str, Optional[str]] = {e.env_id: None for e in envs}
    for t in targets.subproblems():  # environments of explicit groups first: they are given, not chosen
        for env_id in t.pinned:
            assert split_of[env_id] is None, f"environment {env_id} would be in two splits"
            split_of[env_id] = t.split
    return split_of


def _fill_train(targets: Targets, split_of: dict) -> dict:
    if "train" not in targets.totals:
        for env_id, s in split_of.items():
            if s is None:
                split_of[env_id] = "train"
    return split_of


def _solve_once(envs: list[Env], targets: Targets, seed: int, attempt: int) -> dict[str, Optional[str]]:
    split_of = _pin(envs, targets)
    for split in targets.order():
        n, k, shares = _shares(targets, split, envs, split_of)
        pool = [e for e in envs if split_of[e.env_id] is None]
        rng = random.Random(derive_seed(seed, "split", split, str(attempt)))
        rng.shuffle(pool)
        for env_id in _solve_split(pool, n, k, shares, rng):
            assert split_of[env_id] is None, f"environment {env_id} would be in two splits"
            split_of[env_id] = split
    return _fill_train(targets, split_of)


def _search(envs: list[Env], targets: Targets, seed: int, budget: int = SEARCH_BUDGET):
    """Backtracking over every assignment of the free environments (each to a split with a target, or left: to
    train when it has none, else unused) that meets every split's totals, within ``budget`` visited states: the
    best by :func:`make_report`'s loss, and whether the search was complete. None when no such assignment
    exists (complete) or none was found in the budget."""
    split_of = _pin(envs, targets)
    free = sorted((e for e in envs if split_of[e.env_id] is None), key=lambda e: (-e.samples, e.env_id))
    splits = targets.order()
    need = []
    for s in splits:
        n, k, _ = _shares(targets, s, envs, split_of)
        need.append((n, k))
    suffix = [0] * (len(free) + 1)
    for i in range(len(free) - 1, -1, -1):
        suffix[i] = suffix[i + 1] + free[i].samples
    failed: set = set()
    visits = 0
    best: list = []
    state = [[0, 0] for _ in splits]
    rest = "train" if "train" not in targets.totals else None

    def met() -> bool:
        return all((n is None or st[0] == n) and (k is None or st[1] == k) for (n, k), st in zip(need, state))

    def dfs(i: int) -> bool:
        nonlocal visits
        visits += 1
        if visits > budget:
            raise TimeoutError
        if i == len(free):
            if not met():
                return False
            visits += LEAF_VISITS
            a = dict(split_of)
            _, _, loss = make_report(envs, a, targets, seed)
            if not best or loss < best[0]:
                best[:] = [loss, a]
            if loss == (0, 0, 0, 0):
                raise StopIteration  # nothing better exists
            return True
        left_n, left_k = suffix[i], len(free) - i
        if sum((n or 0) - st[0] for (n, _), st in zip(need, state) if n is not None) > left_n or \
                sum(k - st[1] for (_, k), st in zip(need, state) if k is not None) > left_k:
            return False
        key = (i, tuple(map(tuple, state)))
        if key in failed:
            return False
        e, found = free[i], False
        for j, (n, k) in enumerate(need):
            st = state[j]
            if (n is None or st[0] + e.samples <= n) and (k is None or st[1] + 1 <= k):
                st[0] += e.samples
                st[1] += 1
                split_of[e.env_id] = splits[j]
                found |= dfs(i + 1)
                st[0] -= e.samples
                st[1] -= 1
        split_of[e.env_id] = rest
        found |= dfs(i + 1)
        split_of[e.env_id] = None
        if not found:
            failed.add(key)
        return found

    try:
        dfs(0)
        complete = True
    except StopIteration:
        complete = True
    except TimeoutError:
        complete = False
    return (best[1] if best else None), complete


def _sorted_envs(envs: list[Env]) -> list[Env]:
    envs = sorted(envs, key=lambda e: e.env_id)
    check_disjoint({e.env_id: None for e in envs}, envs)
    return envs


def assign(envs: list[Env], targets: Targets, seed: int = 0, attempts: int = MAX_ATTEMPTS) -> Assignment:
    """Seeded, deterministic assignment of whole environments to splits (see module docstring)."""
    envs = _sorted_envs(envs)
    known = {e.env_id for e in envs}
    for t in targets.subproblems():
        unknown = [e for e in t.pinned if e not in known]
        if unknown:
            raise InputError("targets", f"{t.split}.{t.source}.groups name unknown environment(s) {unknown[:5]}")
    best = None
    for attempt in range(attempts):
        split_of = _solve_once(envs, targets, seed, attempt)
        report, exact, loss = make_report(envs, split_of, targets, seed)
        if best is None or loss < best.loss:
            best = Assignment(split_of, report, exact, loss)
        if exact:
            break
    search = None
    n_free = sum(1 for v in _pin(envs, targets).values() if v is None)
    if not best.exact and n_free <= SEARCH_MAX_FREE:
        found, complete = _search(envs, targets, seed)
        search = {"environments": n_free, "complete": complete, "totals_reachable": found is not None or
                  (None if not complete else False)}
        if found is not None:
            report, exact, loss = make_report(envs, found, targets, seed)
            if loss < best.loss:
                best = Assignment(found, report, exact, loss)
    check_disjoint(best.split_of, envs)
    best.report["attempts"] = attempt + 1
    if search is not None:
        best.report["search"] = search
    return best


def naive_assign(envs: list[Env], targets: Targets, seed: int = 0) -> Assignment:
    """The alternative a user would write: shuffle the environments, then fill each target greedily with every
    environment that still fits. Used by ``ltrrie bench split`` for comparison."""
    envs = _sorted_envs(envs)
    rng = random.Random(derive_seed(seed, "naive-split"))
    order = envs[:]
    rng.shuffle(order)
    split_of = _pin(envs, targets)
    for t in targets.subproblems():
        if t.pinned:
            continue
        n = k = 0
        for e in order:
            if split_of[e.env_id] is not None or (t.source is not None and e.source != t.source):
                continue
            fits_n = t.samples is None or n + e.samples <= t.samples
            if fits_n and (t.environments is None or k + 1 <= t.environments):
                split_of[e.env_id] = t.split
                n += e.samples
                k += 1
    _fill_train(targets, split_of)
    report, exact, loss = make_report(envs, split_of, targets, seed)
    return Assignment(split_of, report, exact, loss)


def check_disjoint(split_of: dict[str, Optional[str]], envs: list[Env]) -> None:
    ids = [e.env_id for e in envs]
    assert len(ids) == len(set(ids)), "an environment id appears twice"
    assert set(split_of) == set(ids), "every environment gets exactly one split (or unused)"
    assert all(v in (None, *SPLITS) for v in split_of.values())


def make_report(envs: list[Env], split_of: dict, targets: Targets, seed: int = 0) -> tuple[dict, bool, tuple]:
    """The counts reached beside the targets, per split and source, the groups made, and per tier (totals,
    structure, source_samples) whether it held and by how much it missed. Returns (report, exact, loss): exact =
    the hard tiers (totals and structure) held; loss orders assignments by tier."""
    report: dict = {}
    miss = {"totals": [0.0, 0, 0], "structure": [0, 0, 0], "source_samples": [0]}  # see below
    sources = sorted({e.source for e in envs})
    groups = make_groups(envs, split_of, targets, seed)

    def entry(n, k, t: Optional[Target], tier_n, tier_k):
        d = {"samples": n, "environments": k}
        if t is not None:
            for key, got, tier in (("samples", n, tier_n), ("environments", k, tier_k)):
                want = getattr(t, key)
                if want is not None:
                    d[f"{key}_target"] = want
                    d[f"{key}_diff"] = got - want
                    if tier == "totals":
                        miss["totals"][0] += abs(got - want) / max(want, 1)
                        miss["totals"][1 if key == "samples" else 2] += abs(got - want)
                    elif tier == "structure":
                        miss["structure"][0] += abs(got - want)
                    else:
                        miss["source_samples"][0] += abs(got - want)
        return d

    for split in SPLITS:
        n, k = _count(envs, split_of, split)
        d = entry(n, k, targets.totals.get(split), "totals", "totals")
        per = {}
        for src in sorted(set(sources) | set(targets.by_source.get(split, {}))):
            sn, sk = _count(envs, split_of, split, src)
            st = targets.by_source.get(split, {}).get(src)
            per[src] = entry(sn, sk, st, "source_samples", "structure")
            if st is not None and st.groups is not None:
                mine = [g for g in groups[split] if g[0].source == src]
                sizes = [len(g) for g in mine]
                want = st.groups if isinstance(st.groups, int) else len(st.groups)
                lo, hi = st.group_size or (1, None)
                bad = sum(1 for s in sizes if s < lo or (hi is not None and s > hi))
                per[src].update({"groups": len(mine), "groups_target": want, "groups_diff": len(mine) - want,
                                 "group_sizes": sizes, "group_images": [sum(e.images for e in g) for g in mine],
                                 "group_samples": [sum(e.samples for e in g) for g in mine]})
                if st.group_size is not None:
                    per[src].update({"group_size_target": [lo, hi], "groups_out_of_size": bad})
                miss["structure"][1] += abs(len(mine) - want)
                miss["structure"][2] += bad
        d["sources"] = per
        report[split] = d
    unused = [e for e in envs if split_of.get(e.env_id) is None]
    report["unused"] = {"samples": sum(e.samples for e in unused), "environments": len(unused)}
    (rel, dn, dk), (denv, dgroups, dsize), (dsamp,) = miss["totals"], miss["structure"], miss["source_samples"]
    report["priorities"] = {
        "totals": {"held": dn == dk == 0, "samples_missed": dn, "environments_missed": dk},
        "structure": {"held": denv == dgroups == dsize == 0, "environments_missed": denv, "groups_missed": dgroups,
                      "groups_out_of_size": dsize},
        "source_samples": {"held": dsamp == 0, "samples_missed": dsamp},
    }
    exact = dn == dk == denv == dgroups == dsize == 0
    report["exact"] = exact
    return report, exact, (round(rel, 12), dn + dk, denv + dgroups + dsize, dsamp)


# ---------------------------------------------------------------------------------------------------------------
# the command's work: samples -> environments -> assignment -> files


def environments_of(samples) -> list[Env]:
    counts: dict[str, list] = {}
    for s in samples:
        c = counts.setdefault(s.env_id, [s.source, 0, set()])
        if c[0] != s.source:
            raise InputError("samples", f"environment {s.env_id!r} has samples of two sources ({c[0]!r}, {s.source!r})")
        c[1] += 1
        c[2].update((s.target.view_id, s.receptacle.view_id))
    return [Env(env_id, src, n, len(views)) for env_id, (src, n, views) in sorted(counts.items())]


def partition(envs: list[Env], n_groups: int, rng: random.Random,
              size: "tuple[int, Optional[int]] | None" = None) -> list[list[Env]]:
    """``n_groups`` groups of ``size`` = (min, max) environments each (None: at least one) with near-equal gallery
    sizes (weight = images, else samples): largest environment first (ties in a seeded order), each into the
    lightest group that still has room and leaves enough environments for the groups under their minimum; then
    moves and swaps between two groups while one makes the weights more even (sum of squares). When the count
    cannot be met (fewer than n_groups * min or more than n_groups * max environments), the nearest count of
    groups that can is made (one group when there are fewer than min)."""
    k = len(envs)
    if k == 0:
        return []
    lo, hi = size or (1, None)
    g = n_groups
    if k < g * lo:
        g = max(1, k // lo)
    elif hi is not None and k > g * hi:
        g = -(-k // hi)
    g = min(g, k)
    lo_eff = min(lo, k // g)
    hi_eff = k if hi is None else max(hi, -(-k // g))

    def weight(e):
        return e.images or e.samples

    order = envs[:]
    rng.shuffle(order)
    order.sort(key=lambda e: -weight(e))
    groups: list[list[Env]] = [[] for _ in range(g)]
    totals = [0] * g
    for i, e in enumerate(order):
        left = k - i - 1
        deficit = sum(max(lo_eff - len(x), 0) for x in groups)
        ok = [j for j in range(g) if len(groups[j]) < hi_eff and
              deficit - (1 if len(groups[j]) < lo_eff else 0) <= left]
        j = min(ok, key=lambda j: (totals[j], len(groups[j]), j))
        groups[j].append(e)
        totals[j] += weight(e)
    for _ in range(10 * k):  # local improvement: the best move or swap between two groups, while there is one
        best = None
        for a in range(g):
            for b in range(g):
                gap = totals[a] - totals[b]
                if gap <= 0:
                    continue
                for x in groups[a]:
                    d = weight(x)
                    if len(groups[a]) > lo_eff and len(groups[b]) < hi_eff and 0 < d < gap:
                        gain = 2 * d * (gap - d)
                        if best is None or gain > best[0]:
                            best = (gain, a, b, x, None)
                    for y in groups[b]:
                        d2 = d - weight(y)
                        if 0 < d2 < gap:
                            gain = 2 * d2 * (gap - d2)
                            if best is None or gain > best[0]:
                                best = (gain, a, b, x, y)
        if best is None:
            break
        _, a, b, x, y = best
        groups[a].remove(x)
        groups[b].append(x)
        totals[a] -= weight(x)
        totals[b] += weight(x)
        if y is not None:
            groups[b].remove(y)
            groups[a].append(y)
            totals[b] -= weight(y)
            totals[a] += weight(y)
    return [sorted(x, key=lambda e: e.env_id) for x in groups]


def make_groups(envs: list[Env], split_of: dict, targets: Targets, seed: int) -> dict[str, list[list[Env]]]:
    """split -> its groups (galleries), each a list of environments of one source; see the module docstring."""
    out: dict[str, list[list[Env]]] = {}
    for split in SPLITS:
        groups: list[list[Env]] = []
        members = sorted((e for e in envs if split_of.get(e.env_id) == split), key=lambda e: e.env_id)
        for src in sorted({e.source for e in members}):
            mine = [e for e in members if e.source == src]
            st = targets.by_source.get(split, {}).get(src)
            spec = st.groups if st is not None else None
            if isinstance(spec, tuple):
                by_id = {e.env_id: e for e in mine}
                listed = [[by_id[x] for x in g if x in by_id] for g in spec]
                rest = [e for e in mine if e.env_id not in {x for g in spec for x in g}]
                groups += [g for g in listed if g] + [[e] for e in rest]
            elif isinstance(spec, int):
                groups += partition(mine, spec, random.Random(derive_seed(seed, "groups", split, src)), st.group_size)
            else:
                groups += [[e] for e in mine]
        out[split] = groups
    return out


def split_document(envs: list[Env], a: Assignment, targets: Targets, seed: int,
                   lab_env: Optional[dict[str, str]] = None) -> dict:
    from ltrrie.dataset.lab_ids import environment_ids, group_id

    lab_env = lab_env or environment_ids(None, [e.env_id for e in envs])
    groups = make_groups(envs, a.split_of, targets, seed)
    splits = {}
    for split in SPLITS:
        members = [e for e in envs if a.split_of[e.env_id] == split]
        by_src: dict[str, list[str]] = {}
        for e in members:
            by_src.setdefault(e.source, []).append(e.env_id)
        splits[split] = {"environments": sorted(e.env_id for e in members),
                         "sources": {s: sorted(v) for s, v in sorted(by_src.items())},
                         "groups": [{"gallery_id": group_id([e.env_id for e in g], lab_env), "source": g[0].source,
                                     "environments": [e.env_id for e in g], "samples": sum(e.samples for e in g),
                                     "images": sum(e.images for e in g)} for g in groups[split]]}
    return {
        "seed": seed,
        "targets": targets.to_dict(),
        "exact": a.exact,
        "splits": splits,
        "lab_environments": {e.env_id: lab_env[e.env_id] for e in envs},
        "unused": {"environments": sorted(e.env_id for e in envs if a.split_of[e.env_id] is None)},
        "report": a.report,
    }


def gallery_of(split_doc: dict, lab_env: Optional[dict[str, str]] = None) -> dict[str, str]:
    """env_id -> gallery_id from split.json; an environment in no group (a split.json older than groups) is its own
    gallery, named by its lab environment id (``lab_env``, else split.json's, else derived from the env id)."""
    from ltrrie.dataset.lab_ids import environment_ids

    out = {}
    for d in split_doc["splits"].values():
        for g in d.get("groups", []):
            for e in g["environments"]:
                out[e] = g["gallery_id"]
    rest = [e for d in split_doc["splits"].values() for e in d["environments"] if e not in out]
    lab = lab_env or split_doc.get("lab_environments") or environment_ids(None, rest)
    out.update({e: lab[e] for e in rest})
    return out


def paper_fallback(targets: Targets, envs: list[Env]) -> tuple[Targets, Optional[dict]]:
    """The paper's split on a build smaller than it (fewer samples or environments than its three splits hold) has
    no assignment near its totals: every one misses by most of the paper's dataset, and the "closest" is a build
    with an empty train or val split. There the paper's shares are the closest meaningful split: the scaled targets
    (:func:`scaled_targets`), said in the report's ``fallback``. Other targets are returned as given."""
    paper = parse_targets(PAPER_TARGETS, "paper")
    if targets.to_dict() != paper.to_dict():
        return targets, None
    need_n = sum(t.samples for t in paper.totals.values())
    need_k = sum(t.environments for t in paper.totals.values())
    have_n, have_k = sum(e.samples for e in envs), len(envs)
    if have_n >= need_n and have_k >= need_k:
        return targets, None
    return scaled_targets(envs), {
        "requested": "paper", "used": "scaled", "samples": have_n, "environments": have_k,
        "paper_samples": need_n, "paper_environments": need_k,
        "reason": f"the build has {have_k} environments and {have_n} samples, the paper's split {need_k} and "
                  f"{need_n}: its totals are out of reach, so the split keeps the paper's shares (--targets scaled)"}


def run_split(build, annotations, targets: "Targets | str", seed: int = 0) -> dict:
    """Build samples, assign environments, write BUILD/samples.jsonl and BUILD/split.json; returns split.json.
    ``targets``: parsed targets, or a spec for :func:`load_targets` (paper, scaled or a file)."""
    from ltrrie.core.io import write_json, write_jsonl
    from ltrrie.dataset.samples import SAMPLES, build_samples

    t0 = time.perf_counter()
    samples = build_samples(build, annotations)
    if not samples:
        raise InputError(annotations, "no annotations: nothing to split")
    envs = environments_of(samples)
    if not isinstance(targets, Targets):
        where = targets if targets not in (None, "paper", "scaled") else "--targets"
        targets = load_targets(targets, envs)
    else:
        where = "targets"
    from ltrrie.dataset.lab_ids import environment_ids

    lab_env = environment_ids(build, [e.env_id for e in envs])
    targets, fallback = paper_fallback(targets, envs)
    targets = resolve_groups(targets, envs, lab_env, where)
    a = assign(envs, targets, seed)
    if fallback:
        a.report["fallback"] = fallback
    doc = split_document(envs, a, targets, seed, lab_env)
    out = [s.model_copy(update={"split": a.split_of[s.env_id]}) for s in samples]
    write_jsonl(Path(build) / SAMPLES, out)
    write_json(Path(build) / SPLIT_JSON, doc)
    doc["seconds"] = round(time.perf_counter() - t0, 4)
    return doc


def read_split(build) -> dict:
    from ltrrie.core.io import read_json

    path = Path(build) / SPLIT_JSON
    if not path.exists():
        raise InputError(path, "file not found: run `ltrrie split BUILD --annotations FILE` first")
    return read_json(path)


def format_report(report: dict) -> str:
    """A small table of the counts reached beside the targets, the groups made, and which tiers held."""
    lines = [f"{'split':<8}{'source':<10}{'samples':>9}{'target':>8}{'diff':>6}{'envs':>7}{'target':>8}{'diff':>6}"]
    if report.get("fallback"):
        lines.insert(0, "--targets paper: " + report["fallback"]["reason"])

    def row(split, src, d):
        def cell(key):
            t = d.get(f"{key}_target")
            return ("-" if t is None else str(t)), ("" if t is None else f"{d[f'{key}_diff']:+d}")
        st, sd = cell("samples")
        et, ed = cell("environments")
        lines.append(f"{split:<8}{src:<10}{d['samples']:>9}{st:>8}{sd:>6}{d['environments']:>7}{et:>8}{ed:>6}")

    groups = []
    for split in SPLITS:
        d = report[split]
        row(split, "all", d)
        for src, sd in d["sources"].items():
            if sd["samples"] or "samples_target" in sd or "environments_target" in sd:
                row("", src, sd)
            if "groups_target" in sd:
                size = sd.get("group_size_target")
                rule = "" if size is None else \
                    f", {size[0]}-{'' if size[1] is None else size[1]} environments each"
                weight = "images" if any(sd["group_images"]) else "samples"
                groups.append(f"groups  {split} {src}: {sd['groups']} (target {sd['groups_target']}{rule}); "
                              f"environments {sd['group_sizes']}, {weight} {sd['group_' + weight]}")
    u = report["unused"]
    lines.append(f"{'unused':<8}{'':<10}{u['samples']:>9}{'':>8}{'':>6}{u['environments']:>7}")
    lines += groups
    pr = report.get("priorities")
    if pr is not None:
        t, s, c = pr["totals"], pr["structure"], pr["source_samples"]
        lines.append("(a) split totals: " + ("exact" if t["held"] else
                     f"missed by {t['samples_missed']} samples, {t['environments_missed']} environments"))
        lines.append("(b) structure (environments per source, groups and their sizes): " + (
            "held" if s["held"] else f"missed by {s['environments_missed']} environments, {s['groups_missed']} "
            f"groups, {s['groups_out_of_size']} groups out of their size"))
        lines.append("(c) per-source samples (a preference): " + (
            "held" if c["held"] else f"missed by {c['samples_missed']} samples"))
        search = report.get("search")
        if search is not None and not t["held"]:
            lines.append({True: "the totals are reachable but were not reached",
                          False: f"an exhaustive search over the {search['environments']} free environments found "
                                 "no split that meets the totals",
                          None: "an exhaustive search ran out of its budget"}[search["totals_reachable"]])
    if pr is None or all(x["held"] for x in pr.values()):
        lines.append("all targets hit exactly" if report["exact"] else
                     "targets not all reachable: see the diff columns")
    elif not report["exact"]:
        lines.append("targets not all reachable: see the diff columns (for a build smaller than the paper's, "
                     "--targets scaled keeps the paper's environment shares)")
    else:
        lines.append("totals and structure hit exactly; the per-source sample counts are as close as they allow")
    return "\n".join(lines)
