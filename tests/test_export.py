"""The jsonl export, the dataset card, and the atomic move into place (the lab tree: test_export_lab.py)."""
import json
import os
import re

import pytest

from dataset_fixtures import make_build, many_envs
from ltrrie.cli import main
from ltrrie.core.errors import InputError
from ltrrie.dataset.export import driver as dataset_mod
from ltrrie.dataset.export import hf
from ltrrie.core.io import read_jsonl

TARGETS = {"val": {"environments": 2, "sources": {"hm3d": {"environments": 1}, "mp3d": {"environments": 1}}},
           "test": {"environments": 3, "sources": {"hm3d": {"environments": 2}, "mp3d": {"environments": 1}}}}


@pytest.fixture(scope="module")
def split_build(tmp_path_factory):
    root = tmp_path_factory.mktemp("exp")
    fb = make_build(root, envs=many_envs(6, 3, seed=2), views_per_env=5, per_pair=2, reselect_every=4)
    (root / "targets.json").write_text(json.dumps(TARGETS))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets",
                 str(root / "targets.json")]) == 0
    return fb


@pytest.fixture(scope="module")
def exported(split_build, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "dataset"
    assert main(["export", str(split_build.build), "--out", str(out), "--formats", "jsonl,lab"]) == 0
    return out


def test_jsonl_files_and_records(exported, split_build):
    for name in ("train", "val", "test", "test_hm3d", "test_mp3d", "val_hm3d", "val_mp3d"):
        assert (exported / f"{name}.jsonl").exists(), name
    total = 0
    seen_envs = {}
    for split in ("train", "val", "test"):
        recs = read_jsonl(exported / f"{split}.jsonl")
        total += len(recs)
        gallery = json.loads((exported / "galleries" / f"{split}.json").read_text())["images"]
        for r in recs:
            assert {"instruction_id", "instruction", "env_id", "source", "split", "target", "receptacle"} <= set(r)
            assert r["split"] == split
            assert seen_envs.setdefault(r["env_id"], split) == split  # an environment in one split only
            assert re.fullmatch(rf"{re.escape(r['env_id'])}_target_{r['target']['view_id']}_to_dest_"
                                rf"{r['receptacle']['view_id']}_\d+", r["instruction_id"])
            for side in ("target", "receptacle"):
                s = r[side]
                assert {"image_id", "image", "bbox", "class", "relevant_image_ids"} <= set(s)
                assert s["image_id"] in s["relevant_image_ids"]
                assert s["image"] == f"images/{r['env_id']}/{s['view_id']}.jpg"
                assert (exported / s["image"]).exists()
                for rel in s["relevant_image_ids"]:
                    assert gallery[rel]["env_id"] == r["env_id"]
        for sub in ("hm3d", "mp3d"):
            if split != "train":
                part = read_jsonl(exported / f"{split}_{sub}.jsonl")
                assert part == [r for r in recs if r["source"] == sub]
    assert total == split_build.n_annotations
    ids = [r["instruction_id"] for s in ("train", "val", "test") for r in read_jsonl(exported / f"{s}.jsonl")]
    assert len(ids) == len(set(ids))


def test_relevant_images_are_every_gallery_image_showing_the_instance(exported, split_build):
    """Recomputed here from candidates.jsonl, independently of the exporter."""
    for split in ("train", "val", "test"):
        gallery = json.loads((exported / "galleries" / f"{split}.json").read_text())["images"]
        for r in read_jsonl(exported / f"{split}.jsonl"):
            cands = read_jsonl(split_build.build / "scenes" / r["env_id"] / "candidates.jsonl")
            shows = {}
            for c in cands:
                shows.setdefault(f"{r['env_id']}_{c['view_id']}", set()).add(c["instance_id"])
            env_images = [i for i, g in gallery.items() if g["env_id"] == r["env_id"]]
            for side in ("target", "receptacle"):
                inst = r[side]["instance_id"]
                want = sorted(i for i in env_images if inst in shows.get(i, ()))
                assert r[side]["relevant_image_ids"] == want
    multi = [r for s in ("train", "val", "test") for r in read_jsonl(exported / f"{s}.jsonl")
             if len(r["target"]["relevant_image_ids"]) > 1]
    assert multi, "the fixture should have instances seen in several images"


def test_gallery_is_every_image_of_the_environment_in_the_split(exported):
    for split in ("train", "val", "test"):
        gallery = json.loads((exported / "galleries" / f"{split}.json").read_text())["images"]
        used = set()
        for r in read_jsonl(exported / f"{split}.jsonl"):
            used |= {r["target"]["image_id"], r["receptacle"]["image_id"]}
        assert set(gallery) == used
        for g in gallery.values():
            assert (exported / g["image"]).exists()


def test_images_have_stable_names_and_are_linked(exported, split_build):
    manifest = json.loads((exported / "export.json").read_text())
    assert manifest["images"] in ("hardlink", "copy", "copy+hardlink")
    img = next((exported / "images").rglob("*.jpg"))
    env, view = img.parent.name, img.stem
    src = split_build.build / "scenes" / env / "images" / f"{view}.jpg"
    assert img.read_bytes() == src.read_bytes()
    if manifest["images"] == "hardlink":
        assert os.path.samefile(img, src)


def test_dataset_files_are_readable_as_the_umask_allows(split_build, tmp_path):
    mask = os.umask(0o022)
    os.umask(mask)
    src = next((split_build.build / "scenes").rglob("*.jpg"))
    os.chmod(src, 0o600)  # as a BUILD written through temporary files may have it
    out = tmp_path / "ds"
    dataset_mod.export(split_build.build, out, ["jsonl", "lab"])
    for p in out.rglob("*"):
        if p.is_file():
            assert p.stat().st_mode & 0o777 == 0o666 & ~mask, p
    assert src.stat().st_mode & 0o777 == 0o600  # the BUILD's file is left as it was


def test_dataset_card_has_a_datasheet(exported):
    card = (exported / "README.md").read_text()
    assert card.startswith("---\n")
    for words in ("## Datasheet", "### Sources", "### Camera and views", "### Detection, filters and pairing",
                  "### Annotation and quality control", "annotators", "6581"):
        assert words in card, words
    assert "renderers: fixture" in card
    assert "Detections by detector: semantic:" in card
    assert "dropped by reason: tiny: 9" in card
    assert "horizontal field of view (median): 90.0 deg" in card


def test_formats_are_checked_and_jsonl_always_written():
    assert dataset_mod.parse_formats("hf") == ["jsonl", "hf"]
    assert dataset_mod.parse_formats("croissant,lab") == ["jsonl", "lab", "croissant"]  # the exporters' order
    assert dataset_mod.parse_formats("all") == ["jsonl", "lab", "hf", "webdataset", "croissant"]
    with pytest.raises(InputError, match="unknown format.*coco.*known: jsonl, lab, hf, webdataset, croissant"):
        dataset_mod.parse_formats("jsonl,coco")


def test_failed_export_leaves_no_dataset_and_keeps_the_old_one(split_build, tmp_path, monkeypatch):
    out = tmp_path / "dataset"

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(hf, "write", boom)
    with pytest.raises(RuntimeError):
        dataset_mod.export(split_build.build, out, ["jsonl", "hf"])
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []  # no partial folder left behind
    monkeypatch.undo()
    dataset_mod.export(split_build.build, out, ["jsonl"])
    before = (out / "test.jsonl").read_bytes()
    monkeypatch.setattr(hf, "write", boom)
    with pytest.raises(RuntimeError):
        dataset_mod.export(split_build.build, out, ["jsonl", "hf"])
    assert (out / "test.jsonl").read_bytes() == before and (out / "export.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dataset"]


def test_export_refuses_to_replace_a_folder_that_is_not_an_export(split_build, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    with pytest.raises(InputError, match="not an ltrrie export"):
        dataset_mod.export(split_build.build, out, ["jsonl"])
    assert (out / "thesis.tex").read_text() == "keep me"


def test_export_needs_a_split(tmp_path):
    fb = make_build(tmp_path)
    assert main(["export", str(fb.build), "--out", str(tmp_path / "ds")]) == 2
    assert not (tmp_path / "ds").exists()


def test_exported_files_match_their_schemas(exported):
    from ltrrie.dataset.export.dataset_schema import ExportRecord, LabRecord

    for split in ("train", "val", "test"):
        for r in read_jsonl(exported / f"{split}.jsonl"):
            ExportRecord.model_validate(r)
    n = 0
    for p in (exported / "lab" / "data").rglob("*.json"):
        if p.name.endswith(("_id2path.json", "_bbox_list.json")):
            continue
        for item in json.loads(p.read_text()):
            LabRecord.model_validate(item)
            n += 1
    assert n
