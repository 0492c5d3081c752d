"""The hf, webdataset and croissant exports, each read back with its own ecosystem's reader."""
import glob
import hashlib
import json

import pytest

from dataset_fixtures import make_build, many_envs
from ltrrie.cli import main
from ltrrie.core.io import read_jsonl

TARGETS = {"val": {"environments": 2, "sources": {"hm3d": {"environments": 1}, "mp3d": {"environments": 1}}},
           "test": {"environments": 2, "sources": {"hm3d": {"environments": 1}, "mp3d": {"environments": 1}}}}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("fmt")
    fb = make_build(root, envs=many_envs(5, 3, seed=4), per_pair=2)
    (root / "targets.json").write_text(json.dumps(TARGETS))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets",
                 str(root / "targets.json")]) == 0
    out = root / "dataset"
    assert main(["export", str(fb.build), "--out", str(out), "--formats", "all"]) == 0
    return out, fb


def _records(out):
    return {s: read_jsonl(out / f"{s}.jsonl") for s in ("train", "val", "test")}


def test_hf_parquet_loads_with_datasets(exported, monkeypatch, tmp_path):
    out, fb = exported
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf-home"))
    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "cache"))
    recs = _records(out)
    assert set(ds) == {"train", "val", "test"}
    for split, rs in recs.items():
        assert ds[split].num_rows == len(rs)
        assert isinstance(ds[split].features["target_image"], datasets.Image)
        row = ds[split][0]
        want = next(r for r in rs if r["instruction_id"] == row["instruction_id"])
        assert row["instruction"] == want["instruction"]
        assert row["gallery_id"] == want["gallery_id"] and row["gallery_id"]
        assert row["target"]["relevant_image_ids"] == want["target"]["relevant_image_ids"]
        assert row["receptacle"]["bbox"] == want["receptacle"]["bbox"]
        assert row["target_image"].size == (64, 48)
        src = fb.build / "scenes" / want["env_id"] / "images" / f"{want['target']['view_id']}.jpg"
        assert (out / want["target"]["image"]).read_bytes() == src.read_bytes()
    # the shards alone (no card) still know their Image columns (features in the Parquet metadata)
    alone = datasets.load_dataset("parquet", data_files={"test": sorted(glob.glob(str(out / "hf" / "test-*.parquet")))},
                                  cache_dir=str(tmp_path / "cache2"))
    assert isinstance(alone["test"].features["receptacle_image"], datasets.Image)


def test_hf_card_yaml_header(exported):
    import yaml

    out, _ = exported
    text = (out / "README.md").read_text()
    header = yaml.safe_load(text.split("---\n")[1])
    cfg = header["configs"][0]
    assert cfg["config_name"] == "default"
    assert {d["split"] for d in cfg["data_files"]} == {"train", "val", "test"}
    splits = {s["name"]: s["num_examples"] for s in header["dataset_info"]["splits"]}
    assert splits == {s: len(r) for s, r in _records(out).items()}
    names = [f["name"] for f in header["dataset_info"]["features"]]
    assert {"instruction_id", "target_image", "receptacle_image", "target", "receptacle"} <= set(names)


def test_webdataset_shards_read_with_webdataset(exported):
    wds = pytest.importorskip("webdataset")
    out, _ = exported
    recs = _records(out)
    for split, rs in recs.items():
        shards = sorted(glob.glob(str(out / "webdataset" / f"{split}-*.tar")))
        assert shards
        got = list(wds.WebDataset(shards, shardshuffle=False).decode("pil"))
        assert len(got) == len(rs)
        by_id = {r["instruction_id"]: r for r in rs}
        for s in got:
            assert {"jpg", "receptacle.jpg", "json"} <= set(s)
            rec = s["json"]
            assert rec == by_id[rec["instruction_id"]] and rec["gallery_id"]
            assert s["jpg"].size == (64, 48) and s["receptacle.jpg"].size == (64, 48)
            assert s["__key__"] == rec["instruction_id"].replace(".", "_")


def test_webdataset_shards_are_byte_identical_on_reexport(exported, tmp_path):
    out, fb = exported
    again = tmp_path / "again"
    assert main(["export", str(fb.build), "--out", str(again), "--formats", "webdataset"]) == 0
    for p in sorted((out / "webdataset").glob("*.tar")):
        assert p.read_bytes() == (again / "webdataset" / p.name).read_bytes()


def test_croissant_validates_and_reads_with_mlcroissant(exported):
    mlc = pytest.importorskip("mlcroissant")
    out, _ = exported
    meta = json.loads((out / "croissant.json").read_text())
    for d in meta["distribution"]:
        if d["@type"] == "cr:FileObject":
            assert d["sha256"] == hashlib.sha256((out / d["contentUrl"]).read_bytes()).hexdigest()
    ds = mlc.Dataset(jsonld=str(out / "croissant.json"))
    recs = _records(out)
    for split, rs in recs.items():
        rows = list(ds.records(record_set=split))
        assert len(rows) == len(rs)
        r0 = rows[0]
        want = {r["instruction_id"]: r for r in rs}[r0[f"{split}/instruction_id"].decode()]
        assert r0[f"{split}/target_image_id"].decode() == want["target"]["image_id"]
        assert r0[f"{split}/receptacle_class"].decode() == want["receptacle"]["class"]
        assert r0[f"{split}/split"].decode() == split
        assert r0[f"{split}/gallery_id"].decode() == want["gallery_id"]
    images = list(ds.records(record_set="images"))
    assert len(images) == len(list((out / "images").rglob("*.jpg")))
    assert images[0]["images/content"].size == (64, 48)
    assert [r["splits/name"] for r in ds.records(record_set="splits")] == ["train", "val", "test"]


def test_manifest_lists_every_file(exported):
    out, _ = exported
    m = json.loads((out / "export.json").read_text())
    assert m["formats"] == ["jsonl", "lab", "hf", "webdataset", "croissant"]
    for files in m["files"].values():
        for f in files:
            assert (out / f).exists(), f
