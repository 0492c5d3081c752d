"""The lab tree of a build from MP3D panoramas (`ltrrie demo-scenes --mp3d-panoramas`, the skybox renderer's views
with their `lab_image_name` <scan>/<pano>/idNN.jpg): the images where the lab's MP3D scripts look
(data/EXTRACTED_IMGS_/{env}/{waypoint}/{id}.jpg), feature paths that their string replaces turn back into the
image, ids as their MP3D code forms and splits them, and `ltrrie stats` / `ltrrie eval --protocol lab` on the export.

The rules are written from their code as /work/notes/lab-contract.md records it (not imported or copied):
RelaX-Former create_dataset_for_switching.py convert_npy_to_jpg / convert_jpg_to_npy(_2d) (feature <-> image by
`image_features` <-> `EXTRACTED_IMGS_`, `npy` <-> `jpg`), create_pseudo_gt_with_llava (an image id split on `_`:
[1] env, [2] waypoint, [3] id -> data/EXTRACTED_IMGS_/{env}/{waypoint}/{id}.jpg), scripts/convert_mp3d_dataset.py
(gt id = "image_" + the last three path parts joined by `_`, without .jpg); MultiRankIt create_dataset.py (feature
path data/image_features/{path.split("/")[2]}/{path.split("/")[3]}/id{path[-6:-4]}.npy of an image path)."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from test_export_lab import _expected_lab_scores

ROOT = Path(__file__).resolve().parent.parent
TARGETS = {"val": {"sources": {}}, "test": {"sources": {"mp3d": {"environments": 1}}}}
DDIR, EDIR = "data/ltrpo_dataset", "data/eval_features"


def _load(path):
    return json.loads(Path(path).read_text())


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """One small demo home as the simulator's panoramas (one panorama a storey, 256 px faces), its 12 level views
    each (neighbouring views overlap: an instance is seen in several images), annotated, all in test."""
    root = tmp_path_factory.mktemp("labpano")
    raw, build = root / "raw", root / "build"
    assert main(["demo-scenes", str(raw), "--hm3d", "0", "--mp3d", "1", "--mp3d-panoramas", "--skybox-size", "256",
                 "--panoramas-per-floor", "1", "--seed", "5"]) == 0
    assert main(["build", str(ROOT / "pipelines/mp3d_panoramas.yaml"), "--out", str(build), "--quiet",
                 "--workers", "1", "--set", f"scenes.0.root={raw}",
                 "--set", f"scenes.0.connectivity={raw / 'mp3d' / 'connectivity'}",
                 "--set", "render.options.views=level"]) == 0
    pairs = read_jsonl(build / "pairs.jsonl")
    assert pairs
    lines = [{"annotation_id": f"a{i:04d}", "pair_id": p["pair_id"], "env_id": p["env_id"],
              "instruction": f"Carry the {p['target']['class']} to the {p['receptacle']['class']}.",
              "target_bbox": p["target"]["bbox"], "receptacle_bbox": p["receptacle"]["bbox"],
              "annotator": f"anno{i % 3}", "seconds": 20.0, "qc_flags": []} for i, p in enumerate(pairs)]
    (root / "ann.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    (root / "t.json").write_text(json.dumps(TARGETS))
    assert main(["split", str(build), "--annotations", str(root / "ann.jsonl"), "--targets",
                 str(root / "t.json")]) == 0
    out = root / "ds"
    assert main(["export", str(build), "--out", str(out), "--formats", "jsonl,lab"]) == 0
    return build, out


def _views(build, env_id):
    return {v["view_id"]: v for v in read_jsonl(build / "scenes" / env_id / "views.jsonl")}


def _records(lab):
    """(database records, records of the val/test files, id2path entries) of the tree."""
    envs = _load(lab / "environments.json")["ltrpo"]
    held_out = [r for s in ("val_unseen", "test") for e in envs[s] for r in _load(lab / DDIR / f"ltrpo_{s}_{e}.json")]
    id2path = {}
    for s in ("train", "val_unseen", "test"):
        id2path.update(_load(lab / DDIR / f"ltrpo_{s}_id2path.json"))
    assert _load(lab / DDIR / "ltrpo_train_train.json") == []  # the one home is in test
    return _load(lab / DDIR / "ltrpo_database.json"), held_out, id2path


def test_images_are_where_the_labs_mp3d_scripts_look(exported):
    build, ds = exported
    lab = ds / "lab"
    ids = _load(lab / "ids.json")
    database, held_out, id2path = _records(lab)
    assert database and len(held_out) == len(database) and not (lab / "data/hm3d").exists()
    jsonl = {r["instruction_id"]: r for r in read_jsonl(ds / "test.jsonl")}
    gallery = _load(ds / "galleries" / "test.json")["images"]
    assert set(ids["images"].values()) == set(gallery)  # every gallery image is in the tree, mapped back
    for gid, p in id2path.items():
        image_id = ids["images"][gid]
        env_id = gallery[image_id]["env_id"]
        view_id = image_id[len(env_id) + 1:]
        view = _views(build, env_id)[view_id]
        scan, pano, name = view["lab_image_name"].split("/")
        # the lab's own layout, at the name the simulator's image has
        assert p["img_path"] == f"data/EXTRACTED_IMGS_/{view['lab_image_name']}"
        assert name == f"id{view['view_index']:02d}.jpg" and pano == view["viewpoint_id"]
        assert (lab / p["img_path"]).read_bytes() == (ds / gallery[image_id]["image"]).read_bytes()
        # the id their MP3D code forms and splits
        assert gid == f"image_{scan}_{pano}_{name[:-4]}"
        assert gid == "image_" + "_".join(p["img_path"].split("/")[-3:]).replace(".jpg", "")  # convert_mp3d_dataset
        _, env, waypoint, vid = gid.split("_")
        assert f"data/EXTRACTED_IMGS_/{env}/{waypoint}/{vid}.jpg" == p["img_path"]  # create_pseudo_gt_with_llava
        assert "-" not in env and scan == _load(build / "scenes" / env_id / "scene.json")["scene_id"]
    for r in database + held_out:
        assert r["environment"] == r["gt_bbox_id"][0].split("_")[1]
        assert len(r["gt_bbox_id"]) == len(r["image_path"]) == len(r["full_image_feature_path"]) == \
            len(r["full_image_feature_path_2d"])
        for i, gid in enumerate(r["gt_bbox_id"]):
            assert r["image_path"][i] == id2path[gid]["img_path"]
            assert r["full_image_feature_path"][i] == id2path[gid]["full_image_feature_path"]
        # the instruction id: {env}_target_{img}_to_dest_{img}_{serial}, {img} the view id without '_'
        env, word_t, t_img, word_to, word_dest, d_img, serial = r["instruction_id"].split("_")
        assert (env, word_t, word_to, word_dest) == (r["environment"], "target", "to", "dest")
        rec = jsonl[ids["instructions"][r["instruction_id"]]]
        side = rec["target"] if r["mode"] == "<target>" else rec["receptacle"]
        assert ids["images"][r["gt_bbox_id"][0]] == side["image_id"]  # the annotated image first
        assert t_img == rec["target"]["view_id"].replace("_", "") and d_img == rec["receptacle"]["view_id"].replace(
            "_", "")
    assert all(len(r["gt_bbox_id"]) == 1 for r in database)
    for r in held_out:  # their evaluation's expansion: every gallery image showing the instance
        rec = jsonl[ids["instructions"][r["instruction_id"]]]
        side = rec["target"] if r["mode"] == "<target>" else rec["receptacle"]
        assert sorted(ids["images"][g] for g in r["gt_bbox_id"]) == sorted(side["relevant_image_ids"])
    assert any(len(r["gt_bbox_id"]) > 1 for r in held_out), "an instance seen in several views of the gallery"
    readme = (lab / "README.md").read_text()
    assert f"MP3D images: {len(gallery)} views of panoramas at `data/EXTRACTED_IMGS_/{{env}}/{{pano}}/idNN.jpg`" \
        in readme and "0 other views" in readme


def test_feature_paths_map_back_to_their_image(exported):
    _, ds = exported
    lab = ds / "lab"
    database, held_out, id2path = _records(lab)
    for p in id2path.values():
        img, feat, feat2d = p["img_path"], p["full_image_feature_path"], p["full_image_feature_path_2d"]
        assert feat.replace("image_features", "EXTRACTED_IMGS_").replace("npy", "jpg") == img  # convert_npy_to_jpg
        assert img.replace("EXTRACTED_IMGS_", "image_features").replace("jpg", "npy") == feat  # convert_jpg_to_npy
        assert img.replace("EXTRACTED_IMGS_", "image_features_2d").replace("jpg", "npy") == feat2d
        parts = img.split("/")
        assert feat == f"data/image_features/{parts[2]}/{parts[3]}/id{img[-6:-4]}.npy"  # MultiRankIt's rule
        llava = feat.replace("features", "llava_features_latent_full_bit")
        assert llava == img.replace("EXTRACTED_IMGS_", "image_llava_features_latent_full_bit").replace("jpg", "npy")
        assert p["gpt4v_embeddings"] == img.replace("EXTRACTED_IMGS_", "gpt4v_embeddings").replace(".jpg", ".npy")
    envs = _load(lab / "environments.json")["ltrpo"]
    (env,) = envs["test"]
    bbox = _load(lab / EDIR / f"eval_features_test_{env}_bbox_list.json")["bboxId_list"]
    assert bbox == sorted(id2path) and {g for r in held_out for g in r["gt_bbox_id"]} <= set(bbox)


def test_finish_stacks_the_features_at_the_lab_paths(exported, tmp_path):
    """finish.py after their steps (noun phrases and one .npy per feature path, made up here) finds every file."""
    _, ds = exported
    lab = tmp_path / "lab"
    shutil.copytree(ds / "lab", lab)
    db, _, id2path = _records(lab)
    (lab / DDIR / "ltrpo_database_np.json").write_text(json.dumps([{**r, "noun_phrases": ["x"]} for r in db]))
    values = {}
    for k, (gid, p) in enumerate(sorted(id2path.items())):
        llava = p["full_image_feature_path"].replace("features", "llava_features_latent_full_bit")
        for key, path in (("full", p["full_image_feature_path"]), ("full_2d", p["full_image_feature_path_2d"]),
                          ("llava", llava), ("gpt4v_embeddings", p["gpt4v_embeddings"])):
            (lab / path).parent.mkdir(parents=True, exist_ok=True)
            values[(gid, key)] = np.full((1, 2), k, np.float32)
            np.save(lab / path, values[(gid, key)])
    run = subprocess.run([sys.executable, str(lab / "finish.py"), "--root", str(lab), "--no-gpt"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    (env,) = _load(lab / "environments.json")["ltrpo"]["test"]
    base = lab / EDIR / f"eval_features_test_{env}"
    ids = _load(f"{base}_bbox_list.json")["bboxId_list"]
    for key in ("full", "full_2d", "llava", "gpt4v_embeddings"):
        stack = np.load(f"{base}_{key}.npy")
        assert [stack[i].tolist() for i in range(len(ids))] == [values[(g, key)].tolist() for g in ids]
    for r in _load(lab / DDIR / f"ltrpo_test_{env}.json"):
        assert (lab / r["gpt4v_embeddings"]).is_file() and r["noun_phrases"] == ["x"]


def test_stats_count_as_their_script_on_the_tree(exported, capsys):
    _, ds = exported
    assert main(["stats", str(ds), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    db = _load(ds / "lab" / DDIR / "ltrpo_database.json")
    words = [w for r in db for w in r["instruction"].replace(".", "").replace("?", "").split()]
    assert got["instructions"] == len(db) // 2 and got["words"] == len(words) // 2
    assert got["vocabulary"] == len(set(words))
    assert got["images"] == len({p for r in db for p in r["image_path"]})  # show_dataset_statistics' images
    assert got["environments"] == len({r["environment"] for r in db}) == 1


def test_lab_protocol_equals_their_scorer(exported, tmp_path, capsys):
    """Scores with ties for every gallery image, given by jsonl ids to `ltrrie eval --protocol lab`, and by lab ids
    to their calc_score rule on the per-split files."""
    _, ds = exported
    lab = ds / "lab"
    ids = _load(lab / "ids.json")
    back = {v: k for k, v in ids["images"].items()}
    lab_iid = {v: k for k, v in ids["instructions"].items()}
    gallery = sorted(_load(ds / "galleries" / "test.json")["images"])
    rng = np.random.default_rng(7)
    scores, lines = {}, []
    for r in read_jsonl(ds / "test.jsonl"):
        for mode, lab_mode in (("target", "<target>"), ("receptacle", "<destination>")):
            sc = {i: float(rng.integers(0, 3)) for i in gallery}
            scores[(lab_iid[r["instruction_id"]], lab_mode)] = {back[i]: s for i, s in sc.items()}
            order = sorted(gallery, key=lambda i: -sc[i])
            lines.append({"instruction_id": r["instruction_id"], "mode": mode, "ranking": order,
                          "scores": [sc[i] for i in order]})
    pred = tmp_path / "p.jsonl"
    pred.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert main(["eval", str(ds), str(pred), "--protocol", "lab", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    exact, _ = _expected_lab_scores(lab, "ltrpo", "test", scores)
    assert got["mp3d"] == {m: float(v) for m, v in exact.items()}
    assert got["hm3d"]["mrr"] is None  # no HM3D galleries in this export


def test_a_malformed_lab_image_name_is_named(exported, tmp_path, capsys):
    build, _ = exported
    work = tmp_path / "b"
    shutil.copytree(build, work)
    used = read_jsonl(work / "samples.jsonl")[0]["target"]["view_id"]
    (env_dir,) = [p for p in (work / "scenes").iterdir() if p.is_dir()]
    views = read_jsonl(env_dir / "views.jsonl")
    for v in views:
        if v["view_id"] == used:
            v["lab_image_name"] = "scan/pano/view12.jpg"
    (env_dir / "views.jsonl").write_text("".join(json.dumps(v) + "\n" for v in views))
    assert main(["export", str(work), "--out", str(tmp_path / "ds"), "--formats", "jsonl,lab"]) == 2
    err = capsys.readouterr().err
    assert "views.jsonl" in err and f"view {used}: lab_image_name 'scan/pano/view12.jpg'" in err
