import json
import re
import random
import time

import pytest

from dataset_fixtures import make_build, many_envs, synthetic_samples
from ltrrie.bench.split import synthetic_environments
from ltrrie.cli import main
from ltrrie.core.errors import InputError
from ltrrie.core.io import read_jsonl
from ltrrie.dataset.samples import build_samples
from ltrrie.dataset.split import (PAPER_TARGETS, Env, assign, choose_subset, environments_of, load_targets, naive_assign,
                          parse_targets)


def _planted(groups: dict, seed: int, extra: list[int] = ()):
    """Environments whose sizes make the targets reachable: ``groups`` maps (split, source) -> (samples, envs)."""
    rng = random.Random(seed)
    envs = []
    n = 0
    for (split, src), (samples, k) in groups.items():
        cuts = sorted(rng.sample(range(1, samples), k - 1))
        sizes = [b - a for a, b in zip([0, *cuts], [*cuts, samples])]
        for s in sizes:
            envs.append(Env(f"{src}-{n:05d}", src, s))
            n += 1
    for s in extra:
        envs.append(Env(f"hm3d-x{n:05d}", "hm3d", s))
        n += 1
    rng.shuffle(envs)
    return envs


PAPER_GROUPS = {("test", "hm3d"): (182, 40), ("test", "mp3d"): (231, 2), ("val", "hm3d"): (183, 40),
                ("val", "mp3d"): (171, 2), ("train", "hm3d"): (2935, 630), ("train", "mp3d"): (2879, 60)}


def _check_exact(a, targets):
    assert a.exact, a.report
    for split, t in targets.totals.items():
        assert a.report[split]["samples"] == t.samples
        assert a.report[split]["environments"] == t.environments
    for split, per in targets.by_source.items():
        for src, t in per.items():
            assert a.report[split]["sources"][src]["samples"] == t.samples
            assert a.report[split]["sources"][src]["environments"] == t.environments


def test_paper_targets_sum_and_breakdown():
    t = load_targets("paper")
    assert {s: (t.totals[s].samples, t.totals[s].environments) for s in t.totals} == {
        "train": (5814, 690), "val": (354, 42), "test": (413, 42)}
    for split in ("val", "test"):
        per = t.by_source[split]
        assert sum(x.samples for x in per.values()) == t.totals[split].samples
        assert sum(x.environments for x in per.values()) == t.totals[split].environments
        assert set(per) == {"hm3d", "mp3d"}
    # the lab's code: 40 HM3D scenes in 9 galleries plus 2 MP3D scans in each of val and test
    for split in ("val", "test"):
        assert PAPER_TARGETS[split]["sources"]["hm3d"]["environments"] == 40
        assert PAPER_TARGETS[split]["sources"]["hm3d"]["groups"] == 9 == t.by_source[split]["hm3d"].groups
        assert PAPER_TARGETS[split]["sources"]["mp3d"]["environments"] == 2


@pytest.mark.parametrize("bad, msg", [
    ({"val": {"samples": 3}, "test": {"samples": 2}, "dev": {}}, "unknown split"),
    ({"val": {"samples": 3}}, "no target for 'test'"),
    ({"val": {"samples": 3, "sources": {"hm3d": {"samples": 1}, "mp3d": {"samples": 1}}}, "test": {}}, "sum to 2"),
    ({"val": {"samples": -1}, "test": {}}, "non-negative"),
])
def test_bad_targets_are_errors(bad, msg):
    with pytest.raises(InputError, match=msg):
        parse_targets(bad)


def test_choose_subset_exact_on_reachable_cases():
    for trial in range(400):
        rng = random.Random(trial)
        items = [(f"e{i}", rng.randint(1, 30)) for i in range(rng.randint(1, 80))]
        planted = [it for it in items if rng.random() < rng.choice([0.1, 0.3, 0.7, 0.95])]
        n, k = sum(w for _, w in planted), len(planted)
        got = choose_subset(items, n, k, random.Random(trial))
        w = dict(items)
        assert len(got) == k and sum(w[g] for g in got) == n, (trial, n, k)
        assert len(set(got)) == len(got)
        # one dimension free
        got = choose_subset(items, n, None, random.Random(trial))
        assert sum(w[g] for g in got) == n
        got = choose_subset(items, None, k, random.Random(trial))
        assert len(got) == k


def test_choose_subset_closest_when_unreachable():
    items = [(f"e{i}", 10) for i in range(50)]
    got = choose_subset(items, 413, 42, random.Random(0))
    assert (len(got), 10 * len(got)) == (42, 420)  # |dn| = 7 in 42 envs beats 410 in 41 envs
    got = choose_subset([("a", 25), ("b", 25)], 10, 1, random.Random(0))
    assert len(got) == 1  # one too-big environment is closer than none
    assert choose_subset(items, 1000, 60, random.Random(0)) == [i for i, _ in items]  # ask too much: take all


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_assign_hits_paper_targets_exactly(seed):
    envs = _planted(PAPER_GROUPS, seed)
    assert sum(e.samples for e in envs) == 6581 and len(envs) == 774
    targets = load_targets("paper")
    a = assign(envs, targets, seed=seed)
    _check_exact(a, targets)
    assert a.report["unused"] == {"samples": 0, "environments": 0}
    by_split = {}
    for env_id, split in a.split_of.items():
        by_split.setdefault(split, set()).add(env_id)
    assert not (by_split["train"] & by_split["val"]) and not (by_split["val"] & by_split["test"])
    assert sum(len(v) for v in by_split.values()) == len(envs)


def test_assign_with_more_environments_than_targets_leaves_the_rest_unused():
    envs = _planted(PAPER_GROUPS, 5, extra=[3, 9, 17, 1, 4] * 5)
    targets = load_targets("paper")
    a = assign(envs, targets, seed=5)
    _check_exact(a, targets)
    assert a.report["unused"]["environments"] == 25
    assert a.report["unused"]["samples"] == (3 + 9 + 17 + 1 + 4) * 5


def test_assign_is_seeded_and_deterministic():
    envs = synthetic_environments(300, 2600, 40, seed=3, mp3d_samples=None)
    targets = parse_targets({"val": {"samples": 120, "environments": 14}, "test": {"samples": 150, "environments": 16}})
    a1, a2, b = assign(envs, targets, 7), assign(list(reversed(envs)), targets, 7), assign(envs, targets, 8)
    assert a1.split_of == a2.split_of
    assert a1.split_of != b.split_of
    assert a1.exact and b.exact
    assert a1.report["train"]["environments"] == 300 - 30  # no train target: train takes the rest


def test_small_splits_are_not_biased_towards_small_or_large_environments():
    envs = synthetic_environments(400, 3500, 0, seed=1, mp3d_samples=None)
    mean_size = sum(e.samples for e in envs) / len(envs)
    targets = parse_targets({"val": {"samples": round(30 * mean_size), "environments": 30},
                             "test": {"environments": 30, "samples": round(30 * mean_size)}})
    picked = {e.env_id: 0 for e in envs}
    for seed in range(30):
        a = assign(envs, targets, seed)
        assert a.exact
        for env_id, s in a.split_of.items():
            picked[env_id] += s == "test"
    assert sum(1 for v in picked.values() if v) > 200  # spread over many environments, not a fixed few


def test_unreachable_targets_report_the_difference():
    envs = [Env(f"hm3d-{i}", "hm3d", 10) for i in range(30)] + [Env(f"mp3d-{i}", "mp3d", 10) for i in range(5)]
    targets = load_targets("paper")
    a = assign(envs, targets, 0)
    assert not a.exact
    r = a.report
    assert r["test"]["sources"]["hm3d"]["environments"] == 30
    assert r["test"]["sources"]["hm3d"]["environments_diff"] == 30 - 40
    assert r["test"]["sources"]["hm3d"]["samples_diff"] == r["test"]["sources"]["hm3d"]["samples"] - 182


def test_split_is_fast_and_exact_on_800_envs_7000_samples():
    targets = load_targets("paper")
    for seed in range(3):
        envs = environments_of(synthetic_samples(seed))
        assert (len(envs), sum(e.samples for e in envs)) == (800, 7000)
        t0 = time.perf_counter()
        a = assign(envs, targets, seed)
        dt = time.perf_counter() - t0
        assert dt < 2.0, dt
        _check_exact(a, targets)
        naive = naive_assign(envs, targets, seed)
        assert naive.loss >= a.loss


def test_split_command_writes_samples_and_split_json(tmp_path, capsys):
    fb = make_build(tmp_path, envs=many_envs(10, 4, seed=1), per_pair=2)
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps({"val": {"environments": 2, "sources": {"hm3d": {"environments": 1},
                                                                       "mp3d": {"environments": 1}}},
                                   "test": {"environments": 4, "sources": {"hm3d": {"environments": 2},
                                                                        "mp3d": {"environments": 2}}}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(targets),
                 "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "all targets hit exactly" in out
    doc = json.loads((fb.build / "split.json").read_text())
    samples = read_jsonl(fb.build / "samples.jsonl")
    assert len(samples) == fb.n_annotations
    env_split = {}
    for s in samples:
        assert env_split.setdefault(s["env_id"], s["split"]) == s["split"]
    for split, d in doc["splits"].items():
        assert sorted(e for e, s in env_split.items() if s == split) == d["environments"]
        assert sorted(x for v in d["sources"].values() for x in v) == d["environments"]
    assert doc["report"]["test"]["sources"]["mp3d"]["environments"] == 2
    assert doc["exact"] is True
    # same input, same seed: byte-identical files
    before = (fb.build / "split.json").read_bytes(), (fb.build / "samples.jsonl").read_bytes()
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(targets),
                 "--seed", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["exact"] is True
    assert before == ((fb.build / "split.json").read_bytes(), (fb.build / "samples.jsonl").read_bytes())


def test_samples_join_annotations_with_pairs(tmp_path):
    fb = make_build(tmp_path, per_pair=2, reselect_every=3)
    samples = build_samples(fb.build, fb.annotations)
    pairs = {p["pair_id"]: p for p in read_jsonl(fb.build / "pairs.jsonl")}
    anns = {a["annotation_id"]: a for a in read_jsonl(fb.annotations)}
    assert len(samples) == len(anns)
    reselected = 0
    for s in samples:
        a, p = anns[s.annotation_id], pairs[s.pair_id]
        assert s.instruction == a["instruction"].strip()
        assert s.env_id == p["env_id"] and s.source == p["source"]
        assert s.annotator_hash == a["annotator"] and s.time_on_task_s == a["seconds"]
        assert s.target.bbox == a["target_bbox"] and s.receptacle.bbox == a["receptacle_bbox"]
        assert s.target.image == p["target"]["image"]
        if a["target_reselected"]:
            reselected += 1
            assert s.target.reselected and s.target.instance_id == a["target_instance_id"]
            assert s.target.instance_id != p["target"]["instance_id"]
    assert reselected > 0


def _rewrite(path, fn):
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    lines = fn(lines)
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))


@pytest.mark.parametrize("edit, msg", [
    (lambda ls: ls[:2] + [{**ls[2], "pair_id": "nope"}] + ls[3:], r"annotations.jsonl:3: pair_id 'nope'"),
    (lambda ls: ls + [ls[0]], "already on line 1"),
    (lambda ls: [{k: v for k, v in ls[0].items() if k != "instruction"}] + ls[1:], ":1: missing field"),
    (lambda ls: ls[:1] + [{**ls[1], "status": "rejected"}] + ls[2:], ":2: .*status 'rejected'"),
    (lambda ls: ls[:1] + [{**ls[1], "target_bbox": [5, 5, 2, 9]}] + ls[2:], ":2: target_bbox .* is empty"),
])
def test_bad_annotations_name_file_and_line(tmp_path, edit, msg):
    fb = make_build(tmp_path)
    _rewrite(fb.annotations, edit)
    with pytest.raises(InputError, match=msg):
        build_samples(fb.build, fb.annotations)
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations)]) == 2


def test_bench_split_json(capsys):
    assert main(["bench", "split", "--json"]) == 0  # the defaults: paper targets, 800 envs, 5 seeds
    r = json.loads(capsys.readouterr().out)
    assert (r["targets"], r["environments"], r["samples"], r["mp3d_environments"]) == ("paper", 800, 7000, 40)
    assert r["dp_exact"]["runs"] == 5 and r["dp_exact"]["exact_runs"] == 5 and r["dp_exact"]["max_abs_diff"] == 0
    assert r["dp_exact"]["seconds_max"] < 2.0
    assert r["dp_exact"]["held_runs"] == {"totals": 5, "structure": 5, "source_samples": 5}
    assert r["shuffle_greedy"]["held_runs"]["totals"] < 5
    assert r["shuffle_greedy"]["runs"] == 5 and r["shuffle_greedy"]["sum_abs_diff_mean"] > 0


def test_bench_split_synthetic_environments_are_sized_like_ltrrie_fc():
    envs = synthetic_environments()
    mp3d = sorted(e.samples for e in envs if e.source == "mp3d")
    hm3d = [e.samples for e in envs if e.source == "hm3d"]
    assert (len(mp3d), sum(mp3d), len(hm3d), sum(hm3d)) == (40, 4000, 760, 3000)
    assert mp3d[4] >= 40 and mp3d[-1] <= 300 and 80 <= mp3d[20] <= 120  # about 100 a scan
    assert max(hm3d) < mp3d[0] and min(hm3d) >= 1
    assert synthetic_environments(seed=1) != envs and synthetic_environments() == envs
    same_mean = synthetic_environments(300, 2600, 40, mp3d_samples=None)
    assert sum(e.samples for e in same_mean if e.source == "mp3d") == round(2600 * 40 / 300)
    with pytest.raises(ValueError, match="at least one sample each"):
        synthetic_environments(300, 2600, 40)  # 4,000 samples do not fit in 2,600
    assert main(["bench", "split", "--samples", "3000"]) == 2


def test_scaled_targets_keep_the_paper_shares():
    from ltrrie.dataset.split import scaled_targets

    envs = [Env(f"hm3d-{i}", "hm3d", 3) for i in range(70)] + [Env(f"mp3d-{i}", "mp3d", 3) for i in range(10)]
    t = scaled_targets(envs)
    assert t.totals["test"].environments == round(80 * 42 / 774) == 4
    assert t.totals["val"].samples is None and "train" not in t.totals
    per = t.by_source["test"]
    assert per["hm3d"].environments + per["mp3d"].environments == 4 and per["mp3d"].environments >= 0
    a = assign(envs, t, 0)
    assert a.exact and a.report["train"]["environments"] == 80 - 8
    big = scaled_targets([Env(f"hm3d-{i}", "hm3d", 3) for i in range(774)])
    assert big.by_source["val"]["hm3d"].environments == 42 and big.by_source["val"]["hm3d"].groups == 9
    tiny = scaled_targets([Env("a", "hm3d", 1), Env("b", "hm3d", 2), Env("c", "mp3d", 1)])
    a = assign([Env("a", "hm3d", 1), Env("b", "hm3d", 2), Env("c", "mp3d", 1)], tiny, 0)
    assert a.exact and [a.report[s]["environments"] for s in ("train", "val", "test")] == [1, 1, 1]


def test_split_command_scaled_targets(tmp_path, capsys):
    fb = make_build(tmp_path, envs=many_envs(8, 2, seed=2))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", "scaled"]) == 0
    assert "all targets hit exactly" in capsys.readouterr().out
    doc = json.loads((fb.build / "split.json").read_text())
    assert [len(doc["splits"][s]["environments"]) for s in ("train", "val", "test")] == [8, 1, 1]


def test_line_numbers_count_blank_lines(tmp_path):
    fb = make_build(tmp_path)
    lines = fb.annotations.read_text().splitlines()
    fb.annotations.write_text("\n".join([lines[0], "", lines[1], "{broken"]) + "\n")
    with pytest.raises(InputError, match=r"annotations.jsonl:4: not valid JSON"):
        build_samples(fb.build, fb.annotations)


def _planted_with_images(seed):
    rng = random.Random(seed)
    return [Env(e.env_id, e.source, e.samples, e.samples + rng.randint(0, 3)) for e in _planted(PAPER_GROUPS, seed)]


@pytest.mark.parametrize("seed", [0, 1])
def test_paper_targets_make_nine_hm3d_galleries_of_near_equal_size(seed):
    from ltrrie.dataset.split import make_groups, split_document

    envs = _planted_with_images(seed)
    targets = load_targets("paper")
    a = assign(envs, targets, seed=seed)
    _check_exact(a, targets)
    groups = make_groups(envs, a.split_of, targets, seed)
    for split in ("val", "test"):
        hm = [g for g in groups[split] if g[0].source == "hm3d"]
        mp = [g for g in groups[split] if g[0].source == "mp3d"]
        assert len(hm) == 9 and len(mp) == 2 and all(len(g) == 1 for g in mp)
        members = [e.env_id for g in hm for e in g]
        assert sorted(members) == sorted(e for e, s in a.split_of.items() if s == split and e.startswith("hm3d"))
        sizes = [sum(e.images for e in g) for g in hm]
        heaviest = max(e.images for g in hm for e in g)
        assert max(sizes) - min(sizes) <= heaviest  # largest-first into the lightest group
        assert all(len({e.source for e in g}) == 1 for g in groups[split])
    assert all(len(g) == 1 for g in groups["train"])  # no groups asked: each environment its own gallery
    doc = split_document(envs, a, targets, seed)
    assert doc["splits"]["val"]["groups"] == split_document(envs, a, targets, seed)["splits"]["val"]["groups"]
    other = make_groups(envs, a.split_of, targets, seed + 1)
    assert [[e.env_id for e in g] for g in other["val"]] != [[e.env_id for e in g] for g in groups["val"]]
    for g in doc["splits"]["test"]["groups"]:
        assert g["gallery_id"] == "-".join(doc["lab_environments"][e] for e in g["environments"])
        assert "_" not in g["gallery_id"]


def test_split_command_records_groups_and_lab_ids(tmp_path):
    fb = make_build(tmp_path, envs=many_envs(8, 2, seed=4), per_pair=1)
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps({"val": {"sources": {"hm3d": {"environments": 4, "groups": 2},
                                                       "mp3d": {"environments": 1}}},
                                   "test": {"sources": {"hm3d": {"groups": ["00002-00003", ["hm3d-00004"]]},
                                                        "mp3d": {"environments": 1}}}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(targets)]) == 0
    doc = json.loads((fb.build / "split.json").read_text())
    # the fixture's scene.json scene_id is the number after the dash: hm3d-00002 -> 00002
    assert doc["lab_environments"]["hm3d-00002"] == "00002" and doc["lab_environments"]["mp3d-00001"] == "00001x2"
    test_groups = {g["gallery_id"]: g for g in doc["splits"]["test"]["groups"]}
    assert test_groups["00002-00003"]["environments"] == ["hm3d-00002", "hm3d-00003"]
    assert test_groups["00004"]["environments"] == ["hm3d-00004"]
    assert doc["splits"]["test"]["sources"]["hm3d"] == ["hm3d-00002", "hm3d-00003", "hm3d-00004"]
    seen = set()
    for split, d in doc["splits"].items():
        in_groups = [e for g in d["groups"] for e in g["environments"]]
        assert sorted(in_groups) == d["environments"] and not (seen & set(in_groups))
        seen |= set(in_groups)
    val_hm3d = [g for g in doc["splits"]["val"]["groups"] if g["source"] == "hm3d"]
    assert len(val_hm3d) == 2 and sum(len(g["environments"]) for g in val_hm3d) == 4
    assert all(g["images"] > 0 and g["samples"] > 0 for g in val_hm3d)


@pytest.mark.parametrize("groups, msg", [
    (["00002-nosuch"], "'nosuch' is no environment"),
    ([["hm3d-00002"], ["hm3d-00002"]], "in two groups"),
    ([["mp3d-00001"]], "is a mp3d environment, not hm3d"),
    (0, "at least 1"),
    ([[]], "must be a list of environment ids"),
])
def test_bad_groups_are_errors_naming_the_targets_file(tmp_path, capsys, groups, msg):
    fb = make_build(tmp_path, envs=many_envs(5, 2, seed=4), per_pair=1)
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps({"val": {"sources": {"hm3d": {"groups": groups}}},
                                   "test": {"environments": 1}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(targets)]) == 2
    err = capsys.readouterr().err
    assert msg in err and "targets.json" in err


def test_groups_and_environment_count_must_agree():
    with pytest.raises(InputError, match="2 environments in its groups but environments is 3"):
        parse_targets({"val": {"sources": {"hm3d": {"environments": 3, "groups": [["a", "b"]]}}}, "test": {}})


def test_paper_targets_on_data_like_the_issue_hit_the_published_totals_and_the_lab_groups(tmp_path, capsys):
    """Issue 19: 684 HM3D + 90 small MP3D scans, 6,581 samples (MP3D scans of 1-23 samples): the assumed per-source
    counts (MP3D val 171 / test 231 in 2 scans) are out of reach, and they are a preference: the published totals
    5,814 / 354 / 413 samples in 690 / 42 / 42 environments and the lab's 40 HM3D scenes in 9 groups of 2-6 plus 2
    MP3D scans hold; the report says which tier missed and by how much."""
    envs = synthetic_environments(774, 6581, 90, seed=3, mp3d_samples=None)
    mp3d = [e.samples for e in envs if e.source == "mp3d"]
    assert (len(mp3d), sum(e.samples for e in envs), max(mp3d)) == (90, 6581, 23)
    fb = make_build(tmp_path, envs={e.env_id: (e.source, e.samples) for e in envs}, views_per_env=3,
                    reselect_every=0, scene_files=False)
    t0 = time.perf_counter()
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", "paper",
                 "--seed", "3"]) == 0
    assert time.perf_counter() - t0 < 10
    out = capsys.readouterr().out
    doc = json.loads((fb.build / "split.json").read_text())
    r = doc["report"]
    assert [(r[s]["samples"], r[s]["environments"]) for s in ("train", "val", "test")] == \
        [(5814, 690), (354, 42), (413, 42)]
    for split in ("val", "test"):
        assert (r[split]["sources"]["hm3d"]["environments"], r[split]["sources"]["mp3d"]["environments"]) == (40, 2)
        hm = [g for g in doc["splits"][split]["groups"] if g["source"] == "hm3d"]
        assert len(hm) == 9 and all(2 <= len(g["environments"]) <= 6 for g in hm), [len(g["environments"]) for g in hm]
        assert sum(len(g["environments"]) for g in hm) == 40
        assert r[split]["sources"]["hm3d"]["group_sizes"] == [len(g["environments"]) for g in hm]
        # the MP3D preference is as close as two scans allow: val and test hold the four largest
        assert r[split]["sources"]["mp3d"]["samples_diff"] < 0
    assert r["val"]["sources"]["mp3d"]["samples"] + r["test"]["sources"]["mp3d"]["samples"] == \
        sum(sorted(mp3d, reverse=True)[:4])
    p = r["priorities"]
    assert p["totals"]["held"] and p["structure"]["held"] and not p["source_samples"]["held"]
    missed = sum(abs(r[s]["sources"][src]["samples_diff"]) for s in ("val", "test") for src in ("hm3d", "mp3d"))
    assert p["source_samples"]["samples_missed"] == missed > 0
    assert doc["exact"] is True and r["exact"] is True
    assert "(a) split totals: exact" in out and "(b) structure" in out and "held" in out
    assert f"(c) per-source samples (a preference): missed by {missed} samples" in out
    assert "groups  val hm3d: 9 (target 9, 2-6 environments each)" in out
    assert "all targets hit exactly" not in out
    assert doc["targets"]["val"]["sources"]["hm3d"]["group_size"] == [2, 6]
    from ltrrie.dataset.export.dataset_card import _split_held  # the dataset card says the same

    assert _split_held(doc) == ("hit exactly for the split totals and structure; the per-source sample counts "
                                f"(a preference) missed by {missed} samples")


def test_partition_keeps_group_sizes_and_balances_images():
    from ltrrie.dataset.split import partition

    for seed in range(30):
        rng = random.Random(seed)
        k = rng.randint(18, 54)
        # skewed gallery sizes: a few scenes with many images, many with few (largest-first alone made 1-scene groups)
        envs = [Env(f"hm3d-{i:03d}", "hm3d", 1, max(1, int(rng.lognormvariate(1.5, 1.0)))) for i in range(k)]
        groups = partition(envs, 9, random.Random(seed), (2, 6))
        assert len(groups) == 9 and sorted(e.env_id for g in groups for e in g) == [e.env_id for e in envs]
        assert all(2 <= len(g) <= 6 for g in groups), [len(g) for g in groups]
        sizes = [sum(e.images for e in g) for g in groups]
        # no move or swap of one scene between two groups makes them more even (within the size bounds)
        for a in range(9):
            for b in range(9):
                gap = sizes[a] - sizes[b]
                for x in groups[a]:
                    if len(groups[a]) > 2 and len(groups[b]) < 6:
                        assert not 0 < x.images < gap, (seed, sizes)
                    for y in groups[b]:
                        assert not 0 < x.images - y.images < gap, (seed, sizes)
    # counts that no number of groups can keep within the sizes: the nearest count of groups that can
    assert [len(g) for g in partition([Env(f"e{i}", "hm3d", 1, 1) for i in range(10)], 9, random.Random(0), (2, 6))] \
        == [2] * 5
    assert sorted(len(g) for g in partition([Env(f"e{i}", "hm3d", 1, 1) for i in range(60)], 9, random.Random(0),
                                            (2, 6))) == [6] * 10
    assert [len(g) for g in partition([Env("e", "hm3d", 1, 1)], 5, random.Random(0), None)] == [1]


@pytest.mark.parametrize("bad, msg", [
    ({"val": {"sources": {"hm3dd": {"environments": 1}}}, "test": {}},
     "val.sources: unknown source 'hm3dd'; known: ['generic', 'hm3d', 'mp3d', 'robot']"),
    ({"val": {"sources": {"hm3d": {"groups": 2, "group_size": [3, 2]}}}, "test": {}}, "1 <= min <= max"),
    ({"val": {"sources": {"hm3d": {"groups": 2, "group_size": 4}}}, "test": {}}, "group_size must be"),
    ({"val": {"sources": {"hm3d": {"group_size": [2, 6]}}}, "test": {}}, "group_size needs groups"),
])
def test_bad_source_targets_are_errors(bad, msg):
    with pytest.raises(InputError, match=re.escape(msg)):
        parse_targets(bad)


def test_split_command_unknown_source_names_it_and_the_known_ones(tmp_path, capsys):
    fb = make_build(tmp_path, envs=many_envs(4, 1, seed=2), per_pair=1)
    targets = tmp_path / "targets.yaml"
    targets.write_text("val: {sources: {hm3dd: {environments: 1}}}\ntest: {environments: 1}\n")
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(targets)]) == 2
    err = capsys.readouterr().err
    assert "targets.yaml" in err and "unknown source 'hm3dd'" in err and "'hm3d', 'mp3d'" in err
    assert "Traceback" not in err and not (fb.build / "split.json").exists()


def test_groups_that_cannot_be_made_are_reported_not_hit(tmp_path, capsys):
    """``groups: 5`` over one environment: one group is made, the report shows the count beside its target."""
    fb = make_build(tmp_path, envs=many_envs(4, 1, seed=2), per_pair=1)
    targets = tmp_path / "targets.json"
    targets.write_text(json.dumps({"val": {"sources": {"hm3d": {"environments": 1, "groups": 5}}},
                                   "test": {"environments": 1}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(targets)]) == 0
    out = capsys.readouterr().out
    assert "all targets hit exactly" not in out and "targets not all reachable" in out
    assert "groups  val hm3d: 1 (target 5)" in out
    doc = json.loads((fb.build / "split.json").read_text())
    hm = doc["report"]["val"]["sources"]["hm3d"]
    assert (hm["environments"], hm["groups"], hm["groups_target"], hm["groups_diff"]) == (1, 1, 5, -4)
    assert doc["exact"] is False and doc["report"]["priorities"]["structure"] == {
        "held": False, "environments_missed": 0, "groups_missed": 4, "groups_out_of_size": 0}
    assert doc["report"]["priorities"]["totals"]["held"] is True
    # with sizes asked for, a group below its minimum is reported too
    targets.write_text(json.dumps({"val": {"sources": {"hm3d": {"environments": 1, "groups": 1,
                                                                "group_size": [2, 6]}}},
                                   "test": {"environments": 1}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(targets)]) == 0
    out = capsys.readouterr().out
    assert "groups  val hm3d: 1 (target 1, 2-6 environments each); environments [1]" in out
    doc = json.loads((fb.build / "split.json").read_text())
    assert doc["report"]["val"]["sources"]["hm3d"]["groups_out_of_size"] == 1 and doc["exact"] is False


def test_paper_targets_on_a_build_smaller_than_the_papers_fall_back_to_its_shares():
    from ltrrie.dataset.split import Env, load_targets, paper_fallback, parse_targets

    paper = load_targets("paper")
    small = [Env(f"hm3d-{i:05d}-x", "hm3d", 8, 10) for i in range(780)]  # 780 environments, 6,240 samples
    t, fb = paper_fallback(paper, small)
    assert fb is not None and fb["used"] == "scaled" and fb["samples"] == 6240 and fb["paper_samples"] == 6581
    assert t.totals["val"].environments == t.totals["test"].environments == 42 and t.totals["val"].samples is None
    big = [Env(f"hm3d-{i:05d}-x", "hm3d", 9, 10) for i in range(780)]  # 7,020 samples: the paper's own targets
    assert paper_fallback(paper, big) == (paper, None)
    other = parse_targets({"val": {"samples": 1000, "environments": 5}, "test": {"samples": 10, "environments": 1}})
    assert paper_fallback(other, small) == (other, None)  # a targets file is taken as given
