import json
import sys

import pytest
from PIL import Image

from dataset_fixtures import make_build, many_envs
from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from ltrrie.dataset.stats import PAPER, compute, figures, histogram_png, words_of


def _rec(text, env="e1", src="hm3d", t="t1", r="r1", tc="cup", rc="table"):
    return {"instruction": text, "env_id": env, "source": src, "target": {"image_id": t, "class": tc},
            "receptacle": {"image_id": r, "class": rc}}


def test_word_rule():
    # the lab's show_dataset_statistics.py: remove "." and "?", split on whitespace, no lowercasing
    assert words_of("Carry the cup. Is it OK?") == ["Carry", "the", "cup", "Is", "it", "OK"]
    assert words_of("Put the mug on the shelf,  please.") == ["Put", "the", "mug", "on", "the", "shelf,", "please"]
    assert words_of("...?") == []


def test_figures_by_hand():
    recs = [_rec("Carry the cup. Now", t="a", r="b"), _rec("carry THE book?", env="e2", t="a2", r="b", tc="book"),
            _rec("the the the", t="a", r="c")]
    f = figures(recs)
    assert f == {"instructions": 3, "images": 4, "environments": 2, "vocabulary": 7, "words": 10, "avg_words": 3.33,
                 "vocabulary_lowercase": 5}
    s = compute({"train": recs[:2], "val": [], "test": recs[2:]})
    assert s["target_classes"] == {"cup": 2, "book": 1}
    assert s["receptacle_classes"] == {"table": 3}
    assert s["instruction_lengths"] == {"3": 2, "4": 1}
    assert s["splits"]["train"]["instructions"] == 2 and s["splits"]["val"]["instructions"] == 0
    assert s["splits"]["train"]["galleries"] == {"count": 2, "images_min": 2, "images_max": 2, "images_mean": 2.0}
    grouped = [dict(r, gallery_id="g") for r in recs]
    assert compute({"test": grouped})["splits"]["test"]["galleries"] == {
        "count": 1, "images_min": 4, "images_max": 4, "images_mean": 4.0}
    assert s["paper"]["avg_words"] == 15.69


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("stats")
    fb = make_build(root, envs=many_envs(4, 2, seed=6), per_pair=2)
    t = root / "t.json"
    t.write_text(json.dumps({"val": {"environments": 1}, "test": {"environments": 2}}))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets", str(t)]) == 0
    assert main(["export", str(fb.build), "--out", str(root / "ds"), "--formats", "jsonl,lab"]) == 0
    return root / "ds"


def _their_statistics(lab):
    """show_dataset_statistics.py's counting, on the lab tree's two databases (their rule, written here)."""
    instructions, vocab, images, envs = [], set(), set(), set()
    for path in ("data/ltrpo_dataset/ltrpo_database.json", "data/hm3d/hm3d_dataset/hm3d_database.json"):
        for data in json.loads((lab / path).read_text()):
            instructions.append(data["instruction"])
            images.update(data["image_path"])
            envs.add(data["environment"])
    total = 0
    for instr in instructions:
        words = instr.replace(".", "").replace("?", "").split()
        vocab.update(words)
        total += len(words)
    sample = len(instructions) // 2
    total //= 2
    return {"sample": sample, "vocabulary": len(vocab), "words": total, "avg": total / sample,
            "images": len(images), "environments": len(envs)}


def test_stats_count_as_the_labs_script_on_the_lab_tree(dataset, capsys):
    assert main(["stats", str(dataset), "--json", "--png", str(dataset.parent / "x.png")]) == 0
    s = json.loads(capsys.readouterr().out)
    theirs = _their_statistics(dataset / "lab")
    assert s["instructions"] == theirs["sample"]
    assert s["vocabulary"] == theirs["vocabulary"] and s["words"] == theirs["words"]
    assert s["avg_words"] == round(theirs["avg"], 2)
    assert s["images"] == theirs["images"] and s["environments"] == theirs["environments"]
    assert s["vocabulary_lowercase"] < s["vocabulary"]  # the fixture capitalises first words


def test_stats_command_json(dataset, capsys, tmp_path):
    png = tmp_path / "len.png"
    assert main(["stats", str(dataset), "--json", "--png", str(png)]) == 0
    s = json.loads(capsys.readouterr().out)
    recs = [r for split in ("train", "val", "test") for r in read_jsonl(dataset / f"{split}.jsonl")]
    words = [w for r in recs for w in r["instruction"].replace(".", "").replace("?", "").split()]
    assert s["instructions"] == len(recs)
    assert s["words"] == len(words) and s["vocabulary"] == len(set(words))
    assert s["avg_words"] == round(len(words) / len(recs), 2)
    assert s["vocabulary_lowercase"] == len({w.lower() for w in words})
    assert s["environments"] == len({r["env_id"] for r in recs})
    assert s["images"] == len({r[side]["image_id"] for r in recs for side in ("target", "receptacle")})
    assert sum(d["instructions"] for d in s["splits"].values()) == len(recs)
    assert set(s["sources"]) == {"hm3d", "mp3d"}
    assert sum(s["target_classes"].values()) == len(recs)
    assert sum(s["instruction_lengths"].values()) == len(recs)
    assert {k: s["paper"][k] for k in PAPER} == PAPER
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 100


def test_stats_command_table_and_default_png(dataset, capsys):
    assert main(["stats", str(dataset)]) == 0
    out = capsys.readouterr().out
    for fig in ("6581", "7148", "774", "2491", "103263", "15.69", "vocabulary", "avg_words", "vocabulary_lowercase"):
        assert fig in out
    assert (dataset / "stats" / "instruction_lengths.png").exists()


def test_histogram_without_matplotlib(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    p = histogram_png({"3": 4, "5": 1, "9": 2}, tmp_path / "h.png")
    with Image.open(p) as im:
        assert im.format == "PNG"


def test_help_states_the_word_rule(capsys):
    with pytest.raises(SystemExit):
        main(["stats", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "after removing '.' and '?', not lowercased" in out


def test_stats_refuses_an_unfinished_folder(tmp_path, capsys):
    (tmp_path / "train.jsonl").write_text("")
    assert main(["stats", str(tmp_path)]) == 2
    assert "export.json" in capsys.readouterr().err
