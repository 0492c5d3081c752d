import json
import random

import pytest

from dataset_fixtures import make_build, many_envs
from ltrrie.cli import main
from ltrrie.dataset.evaluate import METRICS, Query, aggregate, query_metrics
from ltrrie.core.io import read_jsonl


def test_query_metrics_by_hand():
    m = query_metrics(["a", "b", "c", "d", "e", "f"], {"c", "f", "z"})
    assert m["mrr"] == pytest.approx(1 / 3)
    assert m["recall@5"] == pytest.approx(1 / 3) and m["recall@10"] == pytest.approx(2 / 3)
    far = [f"x{i}" for i in range(14)] + ["hit"]
    m = query_metrics(far, {"hit"})
    assert m["mrr"] == pytest.approx(1 / 15) and m["mrr@10"] == 0.0 and m["recall@20"] == 1.0
    assert query_metrics(["a"], {"b"})["mrr"] == 0.0


# ranx's first evaluate compiles its numba kernels (35 s here on a fresh install, and CI installs fresh): more
# than the suite's 300 s per test on a machine a few times slower
@pytest.mark.timeout(1200)
def test_metrics_match_ranx_on_random_rankings():
    ranx = pytest.importorskip("ranx")
    rng = random.Random(0)
    queries, rankings = {}, {}
    qrels, run = {}, {}
    for q in range(300):
        gallery = [f"img{i}" for i in range(rng.randint(2, 60))]
        rel = set(rng.sample(gallery, rng.randint(1, min(4, len(gallery)))))
        ranking = gallery[:]
        rng.shuffle(ranking)
        if rng.random() < 0.3:
            ranking = ranking[:rng.randint(1, len(ranking))]  # partial rankings
        for mode in ("target", "receptacle"):
            key = (f"q{q}", mode)
            queries[key] = Query(key[0], mode, "env", frozenset(rel))
            rankings[key] = ranking if mode == "target" else list(reversed(ranking))
            qid = f"{key[0]}|{mode}"
            qrels[qid] = {d: 1 for d in rel}
            run[qid] = {d: float(len(rankings[key]) - i) for i, d in enumerate(rankings[key])}
    ours = aggregate(queries, rankings)
    for mode in ("target", "receptacle"):
        ids = [k for k in qrels if k.endswith("|" + mode)]
        theirs = ranx.evaluate(ranx.Qrels({k: qrels[k] for k in ids}), ranx.Run({k: run[k] for k in ids}),
                               list(METRICS))
        for m in METRICS:
            assert ours[mode][m] == pytest.approx(theirs[m], abs=1e-9), (mode, m)
    for m in METRICS:
        assert ours["mean"][m] == pytest.approx((ours["target"][m] + ours["receptacle"][m]) / 2)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    fb = make_build(root, envs=many_envs(5, 3, seed=8), views_per_env=6, per_pair=2)
    t = root / "t.json"
    t.write_text(json.dumps({"val": {"environments": 1}, "test": {"environments": 4, "sources": {
        "hm3d": {"environments": 2}, "mp3d": {"environments": 2}}}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(t)]) == 0
    assert main(["export", str(fb.build), "--out", str(root / "ds")]) == 0
    return root / "ds"


def _gallery(ds, split="test"):
    g = json.loads((ds / "galleries" / f"{split}.json").read_text())["images"]
    per = {}
    for i, v in sorted(g.items()):
        per.setdefault(v["env_id"], []).append(i)
    return per


def _write(path, lines):
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    return path


def _perfect(ds, worst=False, split="test"):
    per = _gallery(ds, split)
    lines = []
    for r in read_jsonl(ds / f"{split}.jsonl"):
        for mode in ("target", "receptacle"):
            rel = set(r[mode]["relevant_image_ids"])
            others = [i for i in per[r["env_id"]] if i not in rel]
            ranking = (others + sorted(rel)) if worst else (sorted(rel) + others)
            lines.append({"instruction_id": r["instruction_id"], "mode": mode, "ranking": ranking})
    return lines


def _eval_json(capsys, *args):
    assert main(["eval", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_perfect_and_worst_predictions(dataset, tmp_path, capsys):
    res = _eval_json(capsys, dataset, _write(tmp_path / "p.jsonl", _perfect(dataset)))
    assert set(res) == {"target", "receptacle", "mean"}
    for mode in res:
        assert set(res[mode]) == set(METRICS)
        assert all(v == 1.0 for v in res[mode].values())
    res = _eval_json(capsys, dataset, _write(tmp_path / "w.jsonl", _perfect(dataset, worst=True)))
    assert res["mean"]["mrr"] < 1.0


def test_subsets_and_other_splits_are_ignored_not_errors(dataset, tmp_path, capsys):
    lines = _perfect(dataset) + _perfect(dataset, split="val")
    p = _write(tmp_path / "p.jsonl", lines)
    for sub in ("hm3d", "mp3d"):
        res = _eval_json(capsys, dataset, p, "--subset", sub)
        assert res["mean"]["mrr"] == 1.0
    assert _eval_json(capsys, dataset, p, "--split", "val")["target"]["recall@5"] == 1.0


@pytest.mark.parametrize("edit, msg", [
    (lambda ls: ls[:-1], r"p.jsonl: 1 of \d+ queries have no prediction"),
    (lambda ls: ls[:1] + [{**ls[1], "ranking": ["nowhere_img"] + ls[1]["ranking"]}] + ls[2:],
     r"p.jsonl:2: image id 'nowhere_img' is not in the gallery .* of this query"),
    (lambda ls: ls + [ls[0]], r"p.jsonl:\d+: .* already on line 1"),
    (lambda ls: [{**ls[0], "instruction_id": "made-up"}] + ls[1:], r"p.jsonl:1: unknown instruction_id 'made-up'"),
    (lambda ls: [{**ls[0], "mode": "destination"}] + ls[1:], r"p.jsonl:1: mode must be one of"),
    (lambda ls: ls[:2] + [{**ls[2], "ranking": ls[2]["ranking"][:1] * 2}] + ls[3:],
     r"p.jsonl:3: ranking names an image twice"),
])
def test_bad_predictions_name_file_and_line(dataset, tmp_path, capsys, edit, msg):
    import re

    p = _write(tmp_path / "p.jsonl", edit(_perfect(dataset)))
    assert main(["eval", str(dataset), str(p), "--json"]) == 2
    err = capsys.readouterr().err
    assert re.search(msg, err), err


def test_bad_json_line(dataset, tmp_path, capsys):
    p = tmp_path / "p.jsonl"
    p.write_text(json.dumps(_perfect(dataset)[0]) + "\n{not json\n")
    assert main(["eval", str(dataset), str(p)]) == 2
    assert "p.jsonl:2: not valid JSON" in capsys.readouterr().err


def test_random_baseline_is_seeded_and_round_trips(dataset, tmp_path, capsys):
    pred = tmp_path / "rand.jsonl"
    a = _eval_json(capsys, dataset, "--baseline", "random", "--seed", "3", "--save-predictions", pred)
    b = _eval_json(capsys, dataset, "--baseline", "random", "--seed", "3")
    assert a == b
    assert _eval_json(capsys, dataset, pred) == a
    c = _eval_json(capsys, dataset, "--baseline", "random", "--seed", "4")
    assert 0.0 < a["mean"]["mrr"] < 1.0
    assert c != a
    assert main(["eval", str(dataset), "--baseline", "random"]) == 0
    assert "mrr@10" in capsys.readouterr().out
