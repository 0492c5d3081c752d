"""Split whole environments into train / val / test with exact sample and environment counts.

No environment is ever in two splits: the unit of assignment is the environment, and :func:`assign` asserts it.

Targets give, per split, a number of samples and a number of environments, and optionally a per-source breakdown
(e.g. the HM3D-FC and MP3D-FC test subsets). Each (split, source) target is a two-dimensional subset-sum problem:
choose k environments of that source holding exactly n samples. It is solved exactly by dynamic programming over
the environments, one bitset of reachable sample sums per environment count (Python integers as bitsets: a row
update is one shift and one or), then a seeded walk back through the stored tables picks one of the exact
solutions: environments are visited in a seeded order and, where both keeping and leaving an environment still
reach the target, it is kept with the probability (environments still to pick) / (environments still to visit),
so every environment has the same chance to land in the small splits. The most constrained targets are solved
first (per-source val/test, then whole val/test, then train) on the environments still free; when a later one
misses, the whole sequence is retried with other seeded tie-breaks (a few attempts) and the closest is kept.

When the counts are not reachable, the closest reachable (k, n) is chosen, by the sum of relative differences
|dn|/n + |dk|/k (then the absolute ones), within a window of up to about twice the target; the report gives the
difference. A large target (train) is solved through its complement (the few environments it leaves out).
A split without a target (train, by default) takes every environment left; with a train target, environments that
fit no split are reported and written as unused (split null).

Galleries (groups): the gallery of a query is the images of its group of environments. A per-source target may ask
for ``groups``: a number (the source's environments of that split are partitioned into that many groups of
near-equal gallery size, counted in images: seeded, largest first, each into the lightest group) or the groups
themselves (a list of groups, each a list of env ids or lab environment ids, or a lab group id, lab ids joined by
``-``); listed environments are put in that split and source as given. Without ``groups`` every environment is its
own group. split.json records every split's groups with their ``gallery_id`` (the lab's group id: its members' lab
environment ids joined by ``-``, see :mod:`ltrrie.dataset.lab_ids`).
"""
from __future__ import annotations

import json
import random
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core.errors import InputError
from ltrrie.core.seeds import derive_seed

SPLITS = ("train", "val", "test")
SPLIT_JSON = "split.json"
MAX_ATTEMPTS = 8


class SplitOptions(BaseModel):
    """The options of ``ltrrie split`` (its flags)."""

    model_config = ConfigDict(extra="forbid")
    targets: str = Field("paper", description="`paper`, `scaled` or a JSON/YAML targets file (see below)")
    seed: int = Field(0, description="seed of the assignment (ties, and the galleries' grouping)")

# The paper's split (DM2RM, LTRRIE-FC): 5,814 / 354 / 413 samples in 690 / 42 / 42 environments. The lab's code
# (RelaX-Former) holds val and test each as 40 HM3D scenes in 9 groups (one gallery each) plus 2 MP3D scans. The
# per-source sample counts are not published; these are assumed: HM3D val 183 / test 182 from the group sizes in the
# lab's merge_env.py (366 and 364 records, two per instruction), MP3D the rest of the paper's totals.
PAPER_TARGETS = {
    "train": {"samples": 5814, "environments": 690},
    "val": {"samples": 354, "environments": 42, "sources": {
        "hm3d": {"samples": 183, "environments": 40, "groups": 9}, "mp3d": {"samples": 171, "environments": 2}}},
    "test": {"samples": 413, "environments": 42, "sources": {
        "hm3d": {"samples": 182, "environments": 40, "groups": 9}, "mp3d": {"samples": 231, "environments": 2}}},
}


@dataclass(frozen=True)
class Env:
    env_id: str
    source: str
    samples: int
    images: int = 0  # distinct images its samples use (the gallery size): the weight of group balancing


@dataclass(frozen=True)
class Target:
    """One subproblem: ``split`` (and ``source``, None = any) wants ``samples`` in ``environments``; None = free.
    ``groups``: None (each environment its own gallery), a number of groups, or the groups as tuples of ids."""
    split: str
    source: Optional[str]
    samples: Optional[int]
    environments: Optional[int]
    groups: "int | tuple[tuple[str, ...], ...] | None" = None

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

    def subproblems(self) -> list[Target]:
        """In solving order: per-source val/test, then whole-split targets, then train."""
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
        srcs = {}
        for src, sd in (d.get("sources") or {}).items():
            if not isinstance(sd, dict) or set(sd) - {"samples", "environments", "groups"}:
                raise InputError(where, f"{split}.sources.{src} must be an object with samples / environments "
                                 "(and optionally groups)")
            ctx = f"{split}.{src}"
            groups = _parse_groups(sd.get("groups"), where, ctx)
            envs = count(sd, "environments", ctx)
            if isinstance(groups, tuple):
                n = sum(len(g) for g in groups)
                if envs is not None and envs != n:
                    raise InputError(where, f"{ctx}: {n} environments in its groups but environments is {envs}")
                envs = n
            srcs[src] = Target(split, src, count(sd, "samples", ctx), envs, groups)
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
    environments are grouped into galleries as in the paper (9 groups per 40 scenes, at least 1)."""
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
        if alloc.get("hm3d", 0) >= 2:  # the paper's HM3D galleries: 40 scenes in 9 groups
            obj[split]["sources"]["hm3d"]["groups"] = max(1, round(alloc["hm3d"] * hm["groups"] / hm["environments"]))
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
        raise InputError(path, "targets file not found (or use --targets paper)")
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


def _loss(n, k, n_t, k_t):
    dn = abs(n - n_t) if n_t is not None else 0
    dk = abs(k - k_t) if k_t is not None else 0
    return (dn / max(n_t or 0, 1) + dk / max(k_t or 0, 1), dn + dk, n, k)


def choose_subset(items: list[tuple[str, int]], n_target: Optional[int], k_target: Optional[int],
                  rng: random.Random) -> list[str]:
    """Ids of a subset of ``items`` ((id, weight), in the order given) with exactly ``k_target`` items of total weight
    ``n_target`` when one exists, else the closest (see module docstring). None for a target = not constrained."""
    m = len(items)
    total = sum(w for _, w in items)
    if m == 0 or (n_target is None and k_target is None):
        return [i for i, _ in items] if (n_target is None and k_target is None) else []
    # a large target is the complement of a small one: solve the smaller side
    small_k = k_target is not None and k_target > m - k_target
    small_n = k_target is None and n_target is not None and n_target > total - n_target
    if small_k or small_n:
        comp_n = None if n_target is None else max(total - n_target, 0)
        comp_k = None if k_target is None else max(m - k_target, 0)
        left_out = set(_choose(items, comp_n, comp_k, rng, total))
        return [i for i, _ in items if i not in left_out]
    return _choose(items, n_target, k_target, rng, total)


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


def _closest(table: list, n_t, k_t, track_n: bool) -> tuple[int, int]:
    """The best reachable (n, k): per environment count, the reachable sums nearest the target, by :func:`_loss`."""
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
            key = _loss(n, k, n_t, k_t)
            if best is None or key < best[0]:
                best = (key, n, k)
    return best[1], best[2]


def _choose(items, n_t, k_t, rng, total) -> list[str]:
    m = len(items)
    track_n = n_t is not None
    track_k = k_t is not None
    weights = [w if track_n else 0 for _, w in items]
    # the exact window first (the smallest tables); a wider one for the closest only when the target is unreachable
    exact_n, exact_k = (n_t if track_n else 0), (min(m, k_t) if track_k else 0)
    table, tables = _tables(weights, exact_n, exact_k, track_k)
    if (not track_k or k_t <= m) and (table[exact_k] >> exact_n) & 1:
        n, k = exact_n, exact_k
    else:
        max_w = max(weights) if weights else 0
        ncap = min(total, 2 * n_t + 2 * max_w) if track_n else 0
        kcap = min(m, 2 * k_t + 2) if track_k else 0
        if (ncap, kcap) != (exact_n, exact_k):
            table, tables = _tables(weights, ncap, kcap, track_k)
        n, k = _closest(table, n_t, k_t, track_n)
    # walk back: keep item i when needed, or with the probability that spreads picks evenly
    chosen = []
    w_left = sum(weights)
    for i in range(m - 1, -1, -1):
        w = weights[i]
        prev = tables[i]
        kk = k - 1 if track_k else k
        take_ok = kk >= 0 and n >= w and (prev[kk] >> (n - w)) & 1
        skip_ok = (prev[k] >> n) & 1
        if take_ok and skip_ok:
            if track_k:
                p = k / (i + 1)
            else:
                p = n / w_left if w_left else 0.0
            take = rng.random() < p
        else:
            take = bool(take_ok)
        if take:
            chosen.append(items[i][0])
            n -= w
            k = kk
        w_left -= w
    assert n == 0 and (k == 0), "walk-back did not reach the empty state"
    return chosen[::-1]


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


def make_report(envs: list[Env], split_of: dict, targets: Targets) -> tuple[dict, bool, tuple]:
    report: dict = {}
    exact = True
    loss_rel = 0.0
    loss_abs = 0
    sources = sorted({e.source for e in envs})

    def entry(n, k, t: Optional[Target]):
        nonlocal exact, loss_rel, loss_abs
        d = {"samples": n, "environments": k}
        if t is not None:
            for key, got in (("samples", n), ("environments", k)):
                want = getattr(t, key)
                if want is not None:
                    d[f"{key}_target"] = want
                    d[f"{key}_diff"] = got - want
                    if got != want:
                        exact = False
                        loss_rel += abs(got - want) / max(want, 1)
                        loss_abs += abs(got - want)
        return d

    for split in SPLITS:
        n, k = _count(envs, split_of, split)
        d = entry(n, k, targets.totals.get(split))
        per = {}
        for src in sorted(set(sources) | set(targets.by_source.get(split, {}))):
            sn, sk = _count(envs, split_of, split, src)
            per[src] = entry(sn, sk, targets.by_source.get(split, {}).get(src))
        d["sources"] = per
        report[split] = d
    unused = [e for e in envs if split_of.get(e.env_id) is None]
    report["unused"] = {"samples": sum(e.samples for e in unused), "environments": len(unused)}
    report["exact"] = exact
    return report, exact, (round(loss_rel, 12), loss_abs)


def check_disjoint(split_of: dict[str, Optional[str]], envs: list[Env]) -> None:
    ids = [e.env_id for e in envs]
    assert len(ids) == len(set(ids)), "an environment id appears twice"
    assert set(split_of) == set(ids), "every environment gets exactly one split (or unused)"
    assert all(v in (None, *SPLITS) for v in split_of.values())


def _solve_once(envs: list[Env], targets: Targets, seed: int, attempt: int) -> dict[str, Optional[str]]:
    split_of: dict[str, Optional[str]] = {e.env_id: None for e in envs}
    subproblems = targets.subproblems()
    for t in subproblems:  # environments of explicit groups first: they are given, not chosen
        for env_id in t.pinned:
            assert split_of[env_id] is None, f"environment {env_id} would be in two splits"
            split_of[env_id] = t.split
    for t in subproblems:
        if t.pinned:
            continue
        pool = [e for e in envs if split_of[e.env_id] is None and (t.source is None or e.source == t.source)]
        rng = random.Random(derive_seed(seed, "split", t.split, t.source or "*", str(attempt)))
        rng.shuffle(pool)
        for env_id in choose_subset([(e.env_id, e.samples) for e in pool], t.samples, t.environments, rng):
            assert split_of[env_id] is None, f"environment {env_id} would be in two splits"
            split_of[env_id] = t.split
    if "train" not in targets.totals:
        for env_id, s in split_of.items():
            if s is None:
                split_of[env_id] = "train"
    return split_of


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
        report, exact, loss = make_report(envs, split_of, targets)
        if best is None or loss < best.loss:
            best = Assignment(split_of, report, exact, loss)
        if exact:
            break
    check_disjoint(best.split_of, envs)
    best.report["attempts"] = attempt + 1
    return best


def naive_assign(envs: list[Env], targets: Targets, seed: int = 0) -> Assignment:
    """The alternative a user would write: shuffle the environments, then fill each target greedily with every
    environment that still fits. Used by ``ltrrie bench split`` for comparison."""
    envs = _sorted_envs(envs)
    rng = random.Random(derive_seed(seed, "naive-split"))
    order = envs[:]
    rng.shuffle(order)
    split_of: dict[str, Optional[str]] = {e.env_id: None for e in envs}
    for t in targets.subproblems():
        for env_id in t.pinned:
            split_of[env_id] = t.split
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
    if "train" not in targets.totals:
        for env_id, s in split_of.items():
            if s is None:
                split_of[env_id] = "train"
    report, exact, loss = make_report(envs, split_of, targets)
    return Assignment(split_of, report, exact, loss)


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


def partition(envs: list[Env], n_groups: int, rng: random.Random) -> list[list[Env]]:
    """``n_groups`` groups of near-equal gallery size: largest environment first (ties in a seeded order), each into
    the group with the fewest images so far (then the fewest environments). Weight = images, else samples."""
    order = envs[:]
    rng.shuffle(order)
    order.sort(key=lambda e: -(e.images or e.samples))
    groups: list[list[Env]] = [[] for _ in range(min(n_groups, len(envs)))]
    totals = [0] * len(groups)
    for e in order:
        i = min(range(len(groups)), key=lambda j: (totals[j], len(groups[j]), j))
        groups[i].append(e)
        totals[i] += e.images or e.samples
    return [sorted(g, key=lambda e: e.env_id) for g in groups]


def make_groups(envs: list[Env], split_of: dict, targets: Targets, seed: int) -> dict[str, list[list[Env]]]:
    """split -> its groups (galleries), each a list of environments of one source; see the module docstring."""
    out: dict[str, list[list[Env]]] = {}
    for split in SPLITS:
        groups: list[list[Env]] = []
        members = sorted((e for e in envs if split_of.get(e.env_id) == split), key=lambda e: e.env_id)
        for src in sorted({e.source for e in members}):
            mine = [e for e in members if e.source == src]
            spec = targets.by_source.get(split, {}).get(src)
            spec = spec.groups if spec is not None else None
            if isinstance(spec, tuple):
                by_id = {e.env_id: e for e in mine}
                listed = [[by_id[x] for x in g if x in by_id] for g in spec]
                rest = [e for e in mine if e.env_id not in {x for g in spec for x in g}]
                groups += [g for g in listed if g] + [[e] for e in rest]
            elif isinstance(spec, int):
                groups += partition(mine, spec, random.Random(derive_seed(seed, "groups", split, src)))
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
    targets = resolve_groups(targets, envs, lab_env, where)
    a = assign(envs, targets, seed)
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
    """A small table of the counts reached beside the targets."""
    lines = [f"{'split':<8}{'source':<10}{'samples':>9}{'target':>8}{'diff':>6}{'envs':>7}{'target':>8}{'diff':>6}"]

    def row(split, src, d):
        def cell(key):
            t = d.get(f"{key}_target")
            return ("-" if t is None else str(t)), ("" if t is None else f"{d[f'{key}_diff']:+d}")
        st, sd = cell("samples")
        et, ed = cell("environments")
        lines.append(f"{split:<8}{src:<10}{d['samples']:>9}{st:>8}{sd:>6}{d['environments']:>7}{et:>8}{ed:>6}")

    for split in SPLITS:
        d = report[split]
        row(split, "all", d)
        for src, sd in d["sources"].items():
            if sd["samples"] or "samples_target" in sd or "environments_target" in sd:
                row("", src, sd)
    u = report["unused"]
    lines.append(f"{'unused':<8}{'':<10}{u['samples']:>9}{'':>8}{'':>6}{u['environments']:>7}")
    lines.append("all targets hit exactly" if report["exact"] else
                 "targets not all reachable: see the diff columns (for a build smaller than the paper's, "
                 "--targets scaled keeps the paper's environment shares)")
    return "\n".join(lines)
