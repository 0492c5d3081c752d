"""The lab tree (DATASET/lab/) read back as the DM2RM lab's code reads it, and `ltrrie eval --protocol lab` against
their scorer's rule computed here from the lab files.

The rules below are written from their code as described in /work/notes/lab-contract.md (their code is not
imported or copied): dataloader.py reads data/{hm3d/hm3d_dataset,ltrpo_dataset}/{hm3d,ltrpo}_{split}_{env}.json and
data/{hm3d/,}eval_features/eval_features_{split}_{env}_bbox_list.json; create_dataset_per_env puts a record in the
file of env E when record["environment"] in E.split("-"), train = in no val/test group; ids split on "_";
calc_score places each relevant image at sorted(scores, reverse=True).index(its score), one lower while taken."""
import json
import random
import re
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from dataset_fixtures import make_build
from ltrrie.cli import main
from ltrrie.core.io import read_jsonl

HM3D = ["TEEsavR23oF", "W7k2QWzBrFY", "7UrtFsADwob", "bxsVRursffK", "66seV3BWPoX", "L53DsRRk4Ch", "HaxA7YrQdEC",
        "yr17PDCnDDW", "mma8eWq3nNQ"]
MP3D = ["17DRP5sb8fy", "1LXtFkjw3qL", "zsNo4HB9uLZ"]
TARGETS = {"val": {"sources": {"hm3d": {"environments": 3, "groups": 1}, "mp3d": {"environments": 1}}},
           "test": {"sources": {"hm3d": {"environments": 4, "groups": 2}, "mp3d": {"environments": 1}}}}
PARTS = {"hm3d": ("data/hm3d/hm3d_dataset", "data/hm3d/eval_features"),
         "ltrpo": ("data/ltrpo_dataset", "data/eval_features")}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("lab")
    envs = {f"hm3d-{800 + i:05d}-{h}": ("hm3d", 2 + i % 3) for i, h in enumerate(HM3D)}
    envs.update({f"mp3d-{s}": ("mp3d", 4) for s in MP3D})
    fb = make_build(root, envs=envs, views_per_env=7, per_pair=2, seed=3)
    (root / "t.json").write_text(json.dumps(TARGETS))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(root / "t.json"),
                 "--seed", "1"]) == 0
    out = root / "ds"
    assert main(["export", str(fb.build), "--out", str(out), "--formats", "jsonl,lab"]) == 0
    return out


def _load(path):
    return json.loads(Path(path).read_text())


def _jsonl(ds):
    return {r["instruction_id"]: r for s in ("train", "val", "test") for r in read_jsonl(ds / f"{s}.jsonl")}


def test_database_records_and_ids_survive_their_parsing(exported):
    lab = exported / "lab"
    ids = _load(lab / "ids.json")
    recs = _jsonl(exported)
    seen = set()
    for part, (ddir, _) in PARTS.items():
        db = _load(lab / ddir / f"{part}_database.json")
        assert len(db) == 2 * sum(1 for r in recs.values() if r["source"] == ("hm3d" if part == "hm3d" else "mp3d"))
        for t, d in zip(db[::2], db[1::2]):  # two records per instruction, target first
            assert t["instruction_id"] == d["instruction_id"]
            assert (t["mode"], d["mode"]) == ("<target>", "<destination>")
            assert t["instruction"] == d["instruction"] == recs[ids["instructions"][t["instruction_id"]]]["instruction"]
        for it in db:
            env, word_t, t_img, word_to, word_dest, d_img, serial = it["instruction_id"].split("_")
            assert (word_t, word_to, word_dest) == ("target", "to", "dest")
            # a serial (a count, or a SoSci RD01_01) with x2, x3, ... where one respondent wrote two of one image pair
            assert re.fullmatch(r"\d+(x\d+)?", serial), serial
            assert env == it["environment"] and "-" not in env
            r = recs[ids["instructions"][it["instruction_id"]]]
            assert it["environment"] == r["env_id"].split("-")[-1]  # the bare scene id (HM3D hash, MP3D scan)
            assert len(it["gt_bbox_id"]) == len(it["image_path"]) == len(it["full_image_feature_path"]) == 1
            img = t_img if it["mode"] == "<target>" else d_img
            assert it["gt_bbox_id"][0].split("_") == ["image", env, img]
            assert it["instruction_chatgpt"] == "NA" and it["llm_data"] == {"destination": "NA",
                                                                            "modified_instruction": "NA"}
            assert isinstance(it["gpt3_embeddings"], str) and it["gpt3_embeddings"].endswith(
                f"/{env}/target_{t_img}_to_dest_{d_img}_{serial}.npy")
            r = recs[ids["instructions"][it["instruction_id"]]]
            side = r["target"] if it["mode"] == "<target>" else r["receptacle"]
            assert ids["images"][it["gt_bbox_id"][0]] == side["image_id"]
            assert (lab / it["image_path"][0]).read_bytes() == (exported / side["image"]).read_bytes()
            assert it["other"]["split"] == r["split"] and it["other"]["targ"]["label"] == r["target"]["class"]
            assert it["other"]["dest"]["instance_id"] == r["receptacle"]["instance_id"]
            for word in ("npy", "features", "jpg"):
                assert word not in env and word not in img
            seen.add(it["instruction_id"])
    assert seen == set(ids["instructions"]) and len(ids["instructions"]) == len(recs)
    no_gpt = _load(lab / "data/hm3d/hm3d_dataset/hm3d_database_no_gpt.json")
    full = _load(lab / "data/hm3d/hm3d_dataset/hm3d_database.json")
    assert [{k: v for k, v in r.items() if k not in ("instruction_chatgpt", "llm_data")} for r in full] == no_gpt


def test_path_rules_of_their_code_hold(exported):
    lab = exported / "lab"
    for part, (ddir, _) in PARTS.items():
        id2path = {}
        for split in ("train", "val_unseen", "test"):
            id2path.update(_load(lab / ddir / f"{part}_{split}_id2path.json"))
        for gid, p in id2path.items():
            assert (lab / p["img_path"]).is_file()
            llava = p["full_image_feature_path"].replace("features", "llava_features_latent_full_bit")
            assert "/image_llava_features_latent_full_bit/" in llava
            if part == "ltrpo":  # their MP3D scripts derive the image from the feature path
                conv = p["full_image_feature_path"].replace("image_features", "EXTRACTED_IMGS_").replace("npy", "jpg")
                assert conv == p["img_path"] and p["img_path"].startswith("data/EXTRACTED_IMGS_/")
                assert p["gpt4v_embeddings"] == p["img_path"].replace("EXTRACTED_IMGS_", "gpt4v_embeddings") \
                    .replace(".jpg", ".npy")
                assert p["full_image_feature_path_2d"] == p["img_path"].replace(
                    "EXTRACTED_IMGS_", "image_features_2d").replace("jpg", "npy")
            else:
                assert p["img_path"].startswith("data/hm3d/") and "/raw/" in p["img_path"]
                assert p["gpt4v_embeddings"] == p["full_image_feature_path"].replace("image_features",
                                                                                     "gpt4v_embeddings")
            assert p["pseudo_gt"] == []


def test_per_split_files_are_what_create_dataset_per_env_makes_with_the_expansion(exported):
    lab = exported / "lab"
    ids = _load(lab / "ids.json")
    envs = _load(lab / "environments.json")
    recs = _jsonl(exported)
    split_doc_groups = {}
    for s in ("val", "test"):
        g = _load(exported / "galleries" / f"{s}.json")["groups"]
        split_doc_groups.update(g)
    for part, (ddir, edir) in PARTS.items():
        db = _load(lab / ddir / f"{part}_database.json")
        held_out = [e for s in ("val_unseen", "test") for e in envs[part][s]]
        source = "hm3d" if part == "hm3d" else "mp3d"
        for s, lab_s in (("val", "val_unseen"), ("test", "test")):
            groups = [g for g, d in _load(exported / "galleries" / f"{s}.json")["groups"].items() if d["source"] == source]
            assert envs[part][lab_s] == groups
        train = _load(lab / ddir / f"{part}_train_train.json")
        want = [r for r in db if all(r["environment"] not in e.split("-") for e in held_out)]
        assert train == sorted(want, key=lambda r: r["instruction_id"])  # unchanged records, one gt each
        for split in ("val_unseen", "test"):
            for env in envs[part][split]:
                items = _load(lab / ddir / f"{part}_{split}_{env}.json")
                base = [r for r in db if r["environment"] in env.split("-")]
                assert items, env
                assert [(r["instruction_id"], r["mode"]) for r in items] == \
                    [(r["instruction_id"], r["mode"]) for r in sorted(base, key=lambda r: r["instruction_id"])]
                gallery = _load(lab / edir / f"eval_features_{split}_{env}_bbox_list.json")["bboxId_list"]
                group_images = {i for i, g in _load(exported / "galleries" / f"{'val' if split == 'val_unseen' else 'test'}.json")["images"].items()
                                if g["gallery_id"] == env}
                assert gallery == sorted(gallery) and {ids["images"][g] for g in gallery} == group_images
                assert len(env.split("-")) == len(split_doc_groups[env]["environments"])
                id2path = _load(lab / ddir / f"{part}_{split}_id2path.json")
                for it, b in zip(items, sorted(base, key=lambda r: r["instruction_id"])):
                    r = recs[ids["instructions"][it["instruction_id"]]]
                    side = r["target"] if it["mode"] == "<target>" else r["receptacle"]
                    assert it["gt_bbox_id"][0] == b["gt_bbox_id"][0]  # the annotated image first
                    assert sorted(ids["images"][g] for g in it["gt_bbox_id"]) == sorted(side["relevant_image_ids"])
                    assert len(set(it["gt_bbox_id"])) == len(it["gt_bbox_id"])
                    assert set(it["gt_bbox_id"]) <= set(gallery)  # their calc_score finds every one
                    for i, g in enumerate(it["gt_bbox_id"]):
                        assert it["image_path"][i] == id2path[g]["img_path"]
                        assert it["full_image_feature_path"][i] == id2path[g]["full_image_feature_path"]
                        assert it["full_image_feature_path_2d"][i] == id2path[g]["full_image_feature_path_2d"]
    multi = [it for part, (ddir, _) in PARTS.items() for s in ("val_unseen", "test") for e in envs[part][s]
             for it in _load(lab / ddir / f"{part}_{s}_{e}.json") if len(it["gt_bbox_id"]) > 1]
    assert multi, "the fixture should have instances seen in several images of a group"
    multi_env = [e for e in envs["hm3d"]["val_unseen"] + envs["hm3d"]["test"] if "-" in e]
    assert multi_env, "HM3D groups of several scenes"


def _fake_their_steps(lab: Path, with_gpt3=False):
    """What their --np, feature and GPT-4V steps leave: noun-phrase databases and one .npy per image path."""
    rng = np.random.default_rng(0)
    values = {}
    for part, (ddir, _) in PARTS.items():
        db = _load(lab / ddir / f"{part}_database.json")
        for r in db:
            r["noun_phrases"] = [w for w in r["instruction"].split()[:3]]
        (lab / ddir / f"{part}_database_np.json").write_text(json.dumps(db))
        for split in ("train", "val_unseen", "test"):
            for gid, p in _load(lab / ddir / f"{part}_{split}_id2path.json").items():
                llava = p["full_image_feature_path"].replace("features", "llava_features_latent_full_bit")
                for key, path in (("full", p["full_image_feature_path"]), ("full_2d", p["full_image_feature_path_2d"]),
                                  ("llava", llava), ("gpt4v_embeddings", p["gpt4v_embeddings"])):
                    arr = rng.normal(size=(3, 4)).astype(np.float32)
                    (lab / path).parent.mkdir(parents=True, exist_ok=True)
                    np.save(lab / path, arr)
                    values[(gid, key)] = arr
        if with_gpt3:
            for r in db:
                (lab / r["gpt3_embeddings"]).parent.mkdir(parents=True, exist_ok=True)
                np.save(lab / r["gpt3_embeddings"], np.ones(1536, np.float32))
    return values


def test_finish_fills_the_files_and_stacks_the_eval_features(exported, tmp_path):
    import shutil

    lab = tmp_path / "lab"
    shutil.copytree(exported / "lab", lab)
    run = subprocess.run([sys.executable, str(lab / "finish.py"), "--root", str(lab)], capture_output=True, text=True)
    assert run.returncode == 1 and "hm3d_database_np.json not found" in run.stderr and "--np" in run.stderr
    values = _fake_their_steps(lab)
    run = subprocess.run([sys.executable, str(lab / "finish.py"), "--root", str(lab), "--no-gpt"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    envs = _load(lab / "environments.json")
    for part, (ddir, edir) in PARTS.items():
        files = [("train", "train")] + [(s, e) for s in ("val_unseen", "test") for e in envs[part][s]]
        for split, env in files:
            for it in _load(lab / ddir / f"{part}_{split}_{env}.json"):
                # what their dataloader's __getitem__ reads
                assert it["noun_phrases"] == it["instruction"].split()[:3]
                assert it["gpt3_embeddings"] == [0.0] * 1536  # no .npy: their no-API value
                assert (lab / it["gpt4v_embeddings"]).is_file()
                assert it["pseudo_gt"] == []
                llava = it["full_image_feature_path"][0].replace("features", "llava_features_latent_full_bit")
                assert (lab / llava).is_file() and (lab / it["full_image_feature_path"][0]).is_file()
                raw = "NA" if it["mode"] == "<target>" else it["llm_data"]["destination"]
                assert raw == "NA" and it["instruction_chatgpt"] == "NA"
            if split == "train":
                continue
            base = lab / edir / f"eval_features_{split}_{env}"
            ids = _load(f"{base}_bbox_list.json")["bboxId_list"]
            for key in ("full", "full_2d", "llava", "gpt4v_embeddings"):
                stack = np.load(f"{base}_{key}.npy")
                assert stack.shape == (len(ids), 3, 4)
                for i, gid in enumerate(ids):
                    assert np.array_equal(stack[i], values[(gid, key)])


def _expected_lab_scores(lab: Path, part: str, split: str, scores: dict):
    """Their calc_score + evaluate, on the lab files: exactly (Fraction) and as their float sums in file order."""
    ddir, edir = PARTS[part]
    envs = _load(lab / "environments.json")[part][split]
    names = ("mrr", "recall@1", "recall@5", "recall@10", "recall@20")
    exact = {m: Fraction(0) for m in names}
    floats = {m: 0.0 for m in names}
    for env in envs:
        items = _load(lab / ddir / f"{part}_{split}_{env}.json")
        gallery = _load(lab / edir / f"eval_features_{split}_{env}_bbox_list.json")["bboxId_list"]
        if not items:
            continue
        env_exact = {m: Fraction(0) for m in names}
        env_float = {m: 0.0 for m in names}
        for it in items:
            probs = [scores[(it["instruction_id"], it["mode"])][g] for g in gallery]
            ranked = sorted(probs, reverse=True)
            ranks = []
            for gt in it["gt_bbox_id"]:
                rank = ranked.index(probs[gallery.index(gt)])
                while rank in ranks:
                    rank += 1
                ranks.append(rank)
            vals = {"mrr": Fraction(100, min(ranks) + 1)}
            for k in (1, 5, 10, 20):
                vals[f"recall@{k}"] = Fraction(100 * sum(r < k for r in ranks), len(ranks))
            for m in names:
                env_exact[m] += vals[m]
                env_float[m] += float(vals[m])
        for m in names:
            exact[m] += env_exact[m] / len(items)
            floats[m] += env_float[m] / len(items)
    return {m: exact[m] / len(envs) for m in names}, {m: floats[m] / len(envs) for m in names}


@pytest.mark.parametrize("split", ["test", "val"])
def test_lab_protocol_equals_their_scorer_on_the_same_tied_scores(exported, tmp_path, capsys, split):
    lab = exported / "lab"
    ids = _load(lab / "ids.json")
    back = {v: k for k, v in ids["images"].items()}
    lab_split = "val_unseen" if split == "val" else split
    rng = random.Random(4)
    scores, lines = {}, []
    galleries = _load(exported / "galleries" / f"{split}.json")["images"]
    per_gallery = {}
    for i, g in sorted(galleries.items()):
        per_gallery.setdefault(g["gallery_id"], []).append(i)
    for r in read_jsonl(exported / f"{split}.jsonl"):
        lab_iid = next(k for k, v in ids["instructions"].items() if v == r["instruction_id"])
        for mode, lab_mode in (("target", "<target>"), ("receptacle", "<destination>")):
            imgs = per_gallery[r["gallery_id"]]
            sc = {i: float(rng.randint(0, 3)) for i in imgs}  # few values: many ties
            if rng.random() < 0.5:  # sometimes tie a relevant image with others on top
                for x in r[mode]["relevant_image_ids"]:
                    sc[x] = 3.0
            scores[(lab_iid, lab_mode)] = {back[i]: s for i, s in sc.items()}
            order = sorted(imgs, key=lambda i: (-sc[i], rng.random()))  # ties in any order
            lines.append({"instruction_id": r["instruction_id"], "mode": mode, "ranking": order,
                          "scores": [sc[i] for i in order]})
    pred = tmp_path / "p.jsonl"
    pred.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["eval", str(exported), str(pred), "--split", split, "--protocol", "lab", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert set(got) == {"protocol", "split", "hm3d", "mp3d"} and got["protocol"] == "lab" and got["split"] == split
    for src, part in (("hm3d", "hm3d"), ("mp3d", "ltrpo")):
        exact, floats = _expected_lab_scores(lab, part, lab_split, scores)
        assert set(got[src]) == {"mrr", "recall@1", "recall@5", "recall@10", "recall@20"}
        for m, v in exact.items():
            assert got[src][m] == float(v), (src, m)  # the exact value, rounded once
            assert abs(got[src][m] - floats[m]) < 1e-9  # their float sums: rounding only
    # ties matter: the same rankings without scores give other numbers
    for x in lines:
        del x["scores"]
    pred.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["eval", str(exported), str(pred), "--split", split, "--protocol", "lab", "--json"]) == 0
    untied = json.loads(capsys.readouterr().out)
    assert untied["hm3d"] != got["hm3d"] or untied["mp3d"] != got["mp3d"]


def test_lab_protocol_needs_whole_galleries_and_valid_scores(exported, tmp_path, capsys):
    per_gallery = {}
    for i, g in sorted(_load(exported / "galleries" / "test.json")["images"].items()):
        per_gallery.setdefault(g["gallery_id"], []).append(i)
    lines = [{"instruction_id": r["instruction_id"], "mode": m, "ranking": per_gallery[r["gallery_id"]]}
             for r in read_jsonl(exported / "test.jsonl") for m in ("target", "receptacle")]
    lines[1] = {**lines[1], "ranking": lines[1]["ranking"][:-1]}
    pred = tmp_path / "p.jsonl"
    pred.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["eval", str(exported), str(pred), "--protocol", "lab"]) == 2
    assert "p.jsonl:2: the lab protocol scores every gallery image" in capsys.readouterr().err
    assert main(["eval", str(exported), str(pred)]) == 0  # the query protocol takes a shorter ranking
    capsys.readouterr()
    lines[1] = {**lines[0], "mode": "receptacle", "scores": list(range(len(lines[0]["ranking"])))}
    pred.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["eval", str(exported), str(pred), "--protocol", "lab"]) == 2
    assert "p.jsonl:2: scores must not increase" in capsys.readouterr().err


def test_a_gallery_without_queries_still_counts():
    from ltrrie.dataset.evaluate import Query, Ranked, lab_aggregate

    q = {("i1", "target"): Query("i1", "target", "e1", frozenset({"a"}), "g1", "hm3d", ("a",))}
    r = {("i1", "target"): Ranked(["a", "b"])}
    groups = {"g1": {"source": "hm3d"}, "g2": {"source": "hm3d"}, "g3": {"source": "mp3d"}}
    out = lab_aggregate(q, r, groups, ["hm3d", "mp3d", "robot"])
    assert out["hm3d"]["mrr"] == 50.0 and out["hm3d"]["recall@1"] == 50.0  # 100 in g1, 0 for the empty g2
    assert out["mp3d"]["mrr"] == 0.0 and out["robot"]["mrr"] is None


def test_random_baseline_under_the_lab_protocol(exported, capsys):
    assert main(["eval", str(exported), "--baseline", "random", "--protocol", "lab"]) == 0
    out = capsys.readouterr().out
    assert "HM3D-FC" in out and "MP3D-FC" in out and "recall@20" in out


def test_lab_readme_names_their_steps(exported):
    text = (exported / "lab" / "README.md").read_text()
    for words in ("save_openai_api_results.py", "--np", "finish.py", "VAL_UNSEEN_ENVIRONMENT_HM3D", "NA",
                  "do not run `--dataset`", "HM3D-FC (hm3d) test: 2 file(s)"):
        assert words in text, words


def test_query_protocol_ranks_the_whole_group(exported, tmp_path, capsys):
    gal = _load(exported / "galleries" / "test.json")
    per_gallery = {}
    for i, g in sorted(gal["images"].items()):
        per_gallery.setdefault(g["gallery_id"], []).append(i)
    assert any(len(d["environments"]) > 1 for d in gal["groups"].values())
    recs = read_jsonl(exported / "test.jsonl")
    lines = []
    for r in recs:
        for m in ("target", "receptacle"):
            rel = set(r[m]["relevant_image_ids"])
            others = [i for i in per_gallery[r["gallery_id"]] if i not in rel]
            assert any(gal["images"][i]["env_id"] != r["env_id"] for i in others) or \
                len(gal["groups"][r["gallery_id"]]["environments"]) == 1
            lines.append({"instruction_id": r["instruction_id"], "mode": m, "ranking": others + sorted(rel)})
    pred = tmp_path / "p.jsonl"
    pred.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["eval", str(exported), str(pred), "--json"]) == 0
    worst = json.loads(capsys.readouterr().out)
    assert worst["mean"]["recall@5"] < 1.0  # other scenes of the group rank above the relevant images
    other_group = next(g for g in per_gallery if g != recs[0]["gallery_id"])
    lines[0] = {**lines[0], "ranking": [per_gallery[other_group][0]]}
    pred.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["eval", str(exported), str(pred)]) == 2
    assert f"is not in the gallery {recs[0]['gallery_id']} of this query" in capsys.readouterr().err


def test_a_split_json_from_before_groups_still_exports_consistent_lab_files(tmp_path):
    envs = {f"hm3d-{800 + i:05d}-{h}": ("hm3d", 2) for i, h in enumerate(HM3D[:4])}
    envs.update({f"mp3d-{s}": ("mp3d", 2) for s in MP3D[:2]})
    fb = make_build(tmp_path, envs=envs, views_per_env=4, per_pair=1, seed=2)
    t = tmp_path / "t.json"
    t.write_text(json.dumps({"val": {"sources": {"hm3d": {"environments": 1}}},
                             "test": {"sources": {"hm3d": {"environments": 1}, "mp3d": {"environments": 1}}}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(t)]) == 0
    doc = _load(fb.build / "split.json")
    for d in doc["splits"].values():
        del d["groups"]
    del doc["lab_environments"]
    (fb.build / "split.json").write_text(json.dumps(doc))
    out = tmp_path / "ds"
    assert main(["export", str(fb.build), "--out", str(out), "--formats", "jsonl,lab"]) == 0
    lab = out / "lab"
    envs_json = _load(lab / "environments.json")
    for part, (ddir, _) in PARTS.items():
        for split in ("val_unseen", "test"):
            for env in envs_json[part][split]:
                items = _load(lab / ddir / f"{part}_{split}_{env}.json")
                assert items and all(it["environment"] in env.split("-") for it in items)
    recs = read_jsonl(out / "test.jsonl")
    assert all(r["gallery_id"] == r["env_id"].split("-")[-1] for r in recs)  # each environment its own gallery


def test_an_empty_evaluation_list_is_warned_about(tmp_path, capsys):
    """Their evaluate() divides by the number of environments: a source with no val (or test) environment (one MP3D
    scan, as the demo) makes an empty list in environments.json, which the export says on stderr and in
    lab/README.md; the export where every list has environments says nothing of it."""
    fb = make_build(tmp_path, envs={f"hm3d-{800 + i:05d}-{h}": ("hm3d", 3) for i, h in enumerate(HM3D[:4])}
                    | {f"mp3d-{MP3D[0]}": ("mp3d", 4)}, views_per_env=7, per_pair=2, seed=3)
    targets = {"val": {"sources": {"hm3d": {"environments": 1}, "mp3d": {"environments": 0}}},
               "test": {"sources": {"hm3d": {"environments": 1}, "mp3d": {"environments": 1}}}}
    (tmp_path / "t.json").write_text(json.dumps(targets))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(tmp_path / "t.json"),
                 "--seed", "1"]) == 0
    capsys.readouterr()
    out = tmp_path / "ds"
    assert main(["export", str(fb.build), "--out", str(out), "--formats", "jsonl,lab"]) == 0
    err = capsys.readouterr().err
    assert _load(out / "lab" / "environments.json")["ltrpo"]["val_unseen"] == []
    assert "MP3D-FC (ltrpo) has no val_unseen environment" in err and "ZeroDivisionError" in err
    assert "HM3D-FC" not in err and "no test environment" not in err
    assert "**warning**: MP3D-FC (ltrpo) has no val_unseen environment" in (out / "lab" / "README.md").read_text()


def test_no_warning_where_every_list_has_environments(exported):
    assert "**warning**" not in (exported / "lab" / "README.md").read_text()


def test_clip_token_floor_counts_as_their_tokenizer_splits():
    """CLIP's tokenizer splits lower-cased, whitespace-cleaned text into pieces of at least one token each (letters,
    single digits, runs of other characters, contractions): the floor here counts the same pieces, plus its start
    and end tokens."""
    from ltrrie.dataset.export.lab_readme import clip_tokens_at_least

    assert clip_tokens_at_least("<target> carry the wooden utensils on the shelf") == 2 + 3 + 7
    assert clip_tokens_at_least("it's 3.5m,  don't __x__") == 2 + len(["it", "'s", "3", ".", "5", "m", ",", "don",
                                                                       "'t", "__", "x", "__"])
    assert clip_tokens_at_least("salt &amp; pepper") == 2 + 3


def test_an_instruction_their_clip_tokenizer_refuses_is_named(tmp_path, capsys):
    fb = make_build(tmp_path, envs={f"hm3d-{800 + i:05d}-{h}": ("hm3d", 3) for i, h in enumerate(HM3D[:3])},
                    views_per_env=7, per_pair=2, seed=3)
    rows = [json.loads(x) for x in fb.annotations.read_text().splitlines()]
    rows[0]["instruction"] = " ".join(["move the small red cup"] * 16)  # 80 words: more than 77 tokens
    fb.annotations.write_text("".join(json.dumps(r) + "\n" for r in rows))
    targets = {"val": {"sources": {"hm3d": {"environments": 1}}}, "test": {"sources": {"hm3d": {"environments": 1}}}}
    (tmp_path / "t.json").write_text(json.dumps(targets))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(tmp_path / "t.json"),
                 "--seed", "1"]) == 0
    capsys.readouterr()
    assert main(["export", str(fb.build), "--out", str(tmp_path / "ds"), "--formats", "jsonl,lab"]) == 0
    err = capsys.readouterr().err
    assert "1 instruction(s) are longer than CLIP's 77 tokens" in err, err
    assert "longer than CLIP's 77 tokens" in (tmp_path / "ds" / "lab" / "README.md").read_text()
