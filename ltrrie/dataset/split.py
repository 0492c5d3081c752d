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
"""
from __future__ import annotations

import json
import random
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Optional

from ltrrie.core.errors import InputError
from ltrrie.core.seeds import derive_seed

SPLITS = ("train", "val", "test")
SPLIT_JSON = "split.json"
MAX_ATTEMPTS = 8

# The paper's split (DM2RM, LTRRIE-FC): 5,814 / 354 / 413 samples in 690 / 42 / 42 environments. The paper does not
# publish the per-source breakdown of val and test; this one takes the environment counts of the standard
# Matterport3D split for the MP3D part (11 val / 18 test scans of 61 / 11 / 18) and gives HM3D the rest, with sample
# counts proportional to the environment counts (354 * 11/42 = 93, 413 * 18/42 = 177).
PAPER_TARGETS = {
    "train": {"samples": 5814, "environments": 690},
    "val": {"samples": 354, "environments": 42, "sources": {
        "hm3d": {"samples": 261, "environments": 31}, "mp3d": {"samples": 93, "environments": 11}}},
    "test": {"samples": 413, "environments": 42, "sources": {
        "hm3d": {"samples": 236, "environments": 24}, "mp3d": {"samples": 177, "environments": 18}}},
}


@dataclass(frozen=True)
class Env:
    env_id: str
    source: str
    samples: int


@dataclass(frozen=True)
class Target:
    """One subproblem: ``split`` (and ``source``, None = any) wants ``samples`` in ``environments``; None = free."""
    split: str
    source: Optional[str]
    samples: Optional[int]
    environments: Optional[int]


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
                d["sources"] = {s: {"samples": st.samples, "environments": st.environments}
                                for s, st in sorted(self.by_source[split].items())}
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
            if not isinstance(sd, dict) or set(sd) - {"samples", "environments"}:
                raise InputError(where, f"{split}.sources.{src} must be an object with samples / environments")
            ctx = f"{split}.{src}"
            srcs[src] = Target(split, src, count(sd, "samples", ctx), count(sd, "environments", ctx))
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


def scaled_targets(envs: list[Env]) -> Targets:
    """The paper's environment shares (42 of 774 for val and for test) scaled to this build, at least one
    environment each when there are three or more; each split's environments shared among the sources in
    proportion to their environment counts (largest remainder); sample counts free; train takes the rest."""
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
    for t in targets.subproblems():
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
        c = counts.setdefault(s.env_id, [s.source, 0])
        if c[0] != s.source:
            raise InputError("samples", f"environment {s.env_id!r} has samples of two sources ({c[0]!r}, {s.source!r})")
        c[1] += 1
    return [Env(env_id, src, n) for env_id, (src, n) in sorted(counts.items())]


def split_document(envs: list[Env], a: Assignment, targets: Targets, seed: int) -> dict:
    splits = {}
    for split in SPLITS:
        members = [e for e in envs if a.split_of[e.env_id] == split]
        by_src: dict[str, list[str]] = {}
        for e in members:
            by_src.setdefault(e.source, []).append(e.env_id)
        splits[split] = {"environments": sorted(e.env_id for e in members),
                         "sources": {s: sorted(v) for s, v in sorted(by_src.items())}}
    return {
        "seed": seed,
        "targets": targets.to_dict(),
        "exact": a.exact,
        "splits": splits,
        "unused": {"environments": sorted(e.env_id for e in envs if a.split_of[e.env_id] is None)},
        "report": a.report,
    }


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
        targets = load_targets(targets, envs)
    a = assign(envs, targets, seed)
    doc = split_document(envs, a, targets, seed)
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
