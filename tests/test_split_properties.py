"""Property tests of the split (issue 19): over many seeds and environment-size distributions (tiny and large MP3D
scans, skewed HM3D, fewer environments than the targets), no environment is in two splits, every group keeps its
size bounds whenever its environment count allows, the totals (and the structure) are met whenever an exhaustive
search over every assignment of a small instance says they are reachable, and the report's tiers and ``exact`` are
true only when they hold. Seeded random loops (deterministic, a few seconds in all)."""
import itertools
import random

import numpy as np
import pytest

from ltrrie.dataset.split import (PAPER_TARGETS, SPLITS, Env, assign, check_disjoint, load_targets, make_groups,
                                  parse_targets)

SIZES = {  # name -> (hm3d size, mp3d size) draws
    "uniform": (lambda r: r.randint(1, 12), lambda r: r.randint(1, 12)),
    "tiny-mp3d": (lambda r: r.randint(1, 15), lambda r: r.randint(1, 2)),
    "large-mp3d": (lambda r: r.randint(1, 6), lambda r: r.randint(40, 250)),
    "skewed-hm3d": (lambda r: max(1, int(r.lognormvariate(0.5, 1.3))), lambda r: r.randint(5, 30)),
}


def _envs(rng, n_hm3d, n_mp3d, dist):
    hm, mp = SIZES[dist]
    envs = [Env(f"hm3d-{i:04d}", "hm3d", hm(rng), 0) for i in range(n_hm3d)]
    envs += [Env(f"mp3d-{i:04d}", "mp3d", mp(rng), 0) for i in range(n_mp3d)]
    return [Env(e.env_id, e.source, e.samples, e.samples + rng.randint(0, 2)) for e in envs]


def _counts(envs, split_of, split, src=None):
    sel = [e for e in envs if split_of[e.env_id] == split and (src is None or e.source == src)]
    return sum(e.samples for e in sel), len(sel)


def _held(envs, split_of, targets):
    """(totals met, structure met), computed here from the assignment alone."""
    totals = structure = True
    for split, t in targets.totals.items():
        n, k = _counts(envs, split_of, split)
        totals &= (t.samples is None or n == t.samples) and (t.environments is None or k == t.environments)
        for src, st in targets.by_source.get(split, {}).items():
            _, ks = _counts(envs, split_of, split, src)
            structure &= st.environments is None or ks == st.environments
            if isinstance(st.groups, int):
                lo, hi = st.group_size or (1, None)
                structure &= st.groups * lo <= ks and (hi is None or ks <= st.groups * hi)
    return totals, structure


def _check_invariants(envs, a, targets, seed):
    check_disjoint(a.split_of, envs)
    r = a.report
    for split in SPLITS:  # the report counts what was assigned
        assert (r[split]["samples"], r[split]["environments"]) == _counts(envs, a.split_of, split)
    totals, structure = _held(envs, a.split_of, targets)
    assert r["priorities"]["totals"]["held"] == totals
    assert r["priorities"]["structure"]["held"] == structure
    assert a.exact == r["exact"] == (totals and structure)
    groups = make_groups(envs, a.split_of, targets, seed)
    for split in SPLITS:
        flat = [e.env_id for g in groups[split] for e in g]
        assert sorted(flat) == sorted(e for e, s in a.split_of.items() if s == split)  # a partition of the split
        assert all(len({e.source for e in g}) == 1 for g in groups[split])
        for src, st in targets.by_source.get(split, {}).items():
            if not isinstance(st.groups, int):
                continue
            mine = [g for g in groups[split] if g[0].source == src]
            k = sum(len(g) for g in mine)
            lo, hi = st.group_size or (1, None)
            hi = hi or k
            if k and -(-k // hi) <= k // lo:  # some count of groups keeps every group within its size
                assert all(lo <= len(g) <= hi for g in mine), (split, src, [len(g) for g in mine])
                if st.groups * lo <= k <= st.groups * hi:
                    assert len(mine) == st.groups
            entry = r[split]["sources"][src]
            assert entry["groups"] == len(mine) and entry["group_sizes"] == [len(g) for g in mine]


def _exhaustive(envs, targets):
    """Over every assignment (each environment to train, val, test or, with a train target, unused): are the
    totals reachable, and the totals with the structure?"""
    options = [*SPLITS, None] if "train" in targets.totals else list(SPLITS)
    m = len(envs)
    grid = np.array(list(itertools.product(range(len(options)), repeat=m)), dtype=np.int64).reshape(-1, m)
    size = np.array([e.samples for e in envs])
    totals = np.ones(len(grid), bool)
    structure = np.ones(len(grid), bool)
    for split, t in targets.totals.items():
        mask = grid == options.index(split)
        if t.samples is not None:
            totals &= mask @ size == t.samples
        if t.environments is not None:
            totals &= mask.sum(1) == t.environments
        for src, st in targets.by_source.get(split, {}).items():
            ks = (mask & np.array([e.source == src for e in envs])).sum(1)
            if st.environments is not None:
                structure &= ks == st.environments
            if isinstance(st.groups, int):
                lo, hi = st.group_size or (1, None)
                structure &= ks >= st.groups * lo
                if hi is not None:
                    structure &= ks <= st.groups * hi
    return bool(totals.any()), bool((totals & structure).any())


def _random_targets(rng, envs):
    """Targets planted from a random assignment (so often reachable), then sometimes nudged (so sometimes not)."""
    plant = {e.env_id: rng.choice(SPLITS) for e in envs}
    obj = {}
    for split in ("train", "val", "test") if rng.random() < 0.5 else ("val", "test"):
        n, k = _counts(envs, plant, split)
        d = {}
        if rng.random() < 0.3:  # per source
            d["sources"] = {}
            for src in ("hm3d", "mp3d"):
                sn, sk = _counts(envs, plant, split, src)
                sd = {"environments": sk if rng.random() < 0.8 else sk + rng.choice([-1, 1, 2])}
                sd["environments"] = max(sd["environments"], 0)
                if rng.random() < 0.6:
                    sd["samples"] = sn
                if src == "hm3d" and sk >= 2 and rng.random() < 0.6:
                    g = rng.randint(1, max(1, sk // 2))
                    sd["groups"] = g
                    if rng.random() < 0.7:
                        sd["group_size"] = [rng.randint(1, 2), rng.choice([None, 2, 3])]
                        if sd["group_size"][1] is not None and sd["group_size"][1] < sd["group_size"][0]:
                            sd["group_size"][1] = sd["group_size"][0]
                d["sources"][src] = sd
            if all("samples" in sd for sd in d["sources"].values()):
                d["samples"] = sum(sd["samples"] for sd in d["sources"].values())  # the sources' sum
            elif rng.random() < 0.5:
                d["samples"] = max(n + (rng.choice([-3, -1, 1, 4]) if rng.random() < 0.2 else 0), 0)
        else:
            if rng.random() < 0.85:
                d["samples"] = n + (rng.choice([-3, -1, 1, 4]) if rng.random() < 0.2 else 0)
            if rng.random() < 0.85:
                d["environments"] = k + (rng.choice([-1, 1, 3]) if rng.random() < 0.2 else 0)
            d = {key: max(v, 0) for key, v in d.items()}
        obj[split] = d
    return parse_targets(obj, "random")


def test_small_instances_match_an_exhaustive_search():
    seen = {"totals reachable": 0, "totals unreachable": 0, "structure too": 0, "fewer environments": 0}
    for trial in range(500):
        rng = random.Random(trial)
        dist = rng.choice(sorted(SIZES))
        envs = _envs(rng, rng.randint(0, 5), rng.randint(0, 3), dist)
        if not envs:
            continue
        targets = _random_targets(rng, envs)
        seed = rng.randrange(1000)
        a = assign(envs, targets, seed)
        _check_invariants(envs, a, targets, seed)
        reach_a, reach_ab = _exhaustive(envs, targets)
        totals, _ = _held(envs, a.split_of, targets)
        ctx = (trial, dist, [(e.source, e.samples) for e in envs], targets.to_dict(), a.report["priorities"])
        assert totals == reach_a, ctx  # met whenever reachable (and never claimed otherwise)
        assert a.exact == reach_ab, ctx
        seen["totals reachable" if reach_a else "totals unreachable"] += 1
        seen["structure too"] += reach_ab
        seen["fewer environments"] += any((t.environments or 0) > len(envs) for t in targets.totals.values())
    assert min(seen.values()) >= 10, seen  # every kind of case came up


@pytest.mark.parametrize("dist", sorted(SIZES))
def test_paper_structure_on_paper_sized_builds_meets_planted_totals(dist):
    """774 environments sized by ``dist``; val and test planted as 40 HM3D + 2 MP3D environments, so that totals and
    structure are reachable: the split meets both; the per-source sample counts (the paper's, a preference) are as
    close as the MP3D scans allow."""
    for seed in range(3):
        rng = random.Random(f"{dist}-{seed}")
        envs = _envs(rng, 684, 90, dist)
        hm = [e for e in envs if e.source == "hm3d"]
        mp = [e for e in envs if e.source == "mp3d"]
        rng.shuffle(hm)
        rng.shuffle(mp)
        obj = {}
        for i, split in enumerate(("val", "test")):
            chosen = hm[40 * i:40 * (i + 1)] + mp[2 * i:2 * (i + 1)]
            n = sum(e.samples for e in chosen)
            paper = PAPER_TARGETS[split]
            hm_pref = round(n * paper["sources"]["hm3d"]["samples"] / paper["samples"])  # the paper's shares
            obj[split] = {"samples": n, "environments": 42, "sources": {
                "hm3d": {**paper["sources"]["hm3d"], "samples": hm_pref},
                "mp3d": {**paper["sources"]["mp3d"], "samples": n - hm_pref}}}
        obj["train"] = {"samples": sum(e.samples for e in envs) - obj["val"]["samples"] - obj["test"]["samples"],
                        "environments": 690}
        targets = parse_targets(obj, "planted")
        a = assign(envs, targets, seed)
        _check_invariants(envs, a, targets, seed)
        assert a.exact, (dist, seed, a.report["priorities"])
        for split in ("val", "test"):
            assert [len(g) for g in make_groups(envs, a.split_of, targets, seed)[split] if g[0].source == "hm3d"] \
                and a.report[split]["sources"]["hm3d"]["groups"] == 9


@pytest.mark.parametrize("n_hm3d, n_mp3d", [(0, 3), (5, 1), (30, 4), (120, 2), (300, 0)])
def test_fewer_environments_than_the_paper_targets(n_hm3d, n_mp3d):
    """The paper's targets on builds too small for them: never two splits for an environment, groups within their
    sizes where the counts allow, the misses reported, exact false."""
    targets = load_targets("paper")
    for seed in range(3):
        rng = random.Random(seed * 1000 + n_hm3d)
        envs = _envs(rng, n_hm3d, n_mp3d, rng.choice(sorted(SIZES)))
        a = assign(envs, targets, seed)
        _check_invariants(envs, a, targets, seed)
        assert not a.exact and not a.report["priorities"]["totals"]["held"]
        assert a.report["priorities"]["totals"]["environments_missed"] > 0
