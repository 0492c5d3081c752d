"""The class vocabulary: counts, lookups a person would expect, alias tables, the CLI. Reads only the package's own
data files (ltrrie/vocab/data/); the reference tables (a copy in tests/data/reference) are used by the freshness check."""
import csv
import json
from importlib import resources
from pathlib import Path

import pytest

from ltrrie import vocab
from ltrrie.cli import main
from ltrrie.vocab import build

REFERENCE = Path(__file__).resolve().parent / "data" / "reference"  # copy of the public tables (see its README)


def _data_rows(name):
    text = resources.files("ltrrie.vocab").joinpath("data", name).read_text(encoding="utf-8")
    return list(csv.DictReader(text.splitlines(), delimiter="\t"))


def test_counts_disjoint_no_duplicates():
    t, r = vocab.targets(), vocab.receptacles()
    assert len(t) == 121 and len(r) == 48
    assert len(set(t)) == 121 and len(set(r)) == 48
    assert not set(t) & set(r)
    assert all(vocab.lookup(c) == (c, "target") for c in t)
    assert all(vocab.lookup(c) == (c, "receptacle") for c in r)
    assert all(c == vocab.normalize(c) for c in t + r), "class names are their own normal form"


def test_curation_lists_match_the_data_files():
    assert sorted(build.TARGETS) == sorted(vocab.targets())
    assert sorted(build.RECEPTACLES) == sorted(vocab.receptacles())


def test_most_frequent_first():
    for group in (vocab.targets(), vocab.receptacles()):
        freq = {c["name"]: c["frequency"] for c in vocab.classes()}
        f = [freq[n] for n in group]
        assert f == sorted(f, reverse=True)
        assert f[-1] >= 1, "every class occurs in HM3D-Semantics"
    assert vocab.targets()[:4] == ["pillow", "box", "decoration", "book"]
    assert vocab.receptacles()[:3] == ["cabinet", "chair", "shelf"]


# A person's expectations for frequent HM3D-Semantics names (HM3D_CountsOfObjectTypes.csv top) and messy spellings.
EXPECTED = [
    ("pillow", "pillow", "target"),
    ("pillows", "pillow", "target"),
    ("Pillow ", "pillow", "target"),
    ("book", "book", "target"),
    ("Stack of Books", "book", "target"),
    ("box", "box", "target"),
    ("cardboard box", "box", "target"),
    ("boxes", "box", "target"),
    ("towel", "towel", "target"),
    ("bath towel", "towel", "target"),
    ("plant", "plant", "target"),
    ("decorative plant", "plant", "target"),
    ("bottle", "bottle", "target"),
    ("cup", "cup", "target"),
    ("coffee mug", "mug", "target"),
    ("vase", "vase", "target"),
    ("flower vase", "vase", "target"),
    ("cushion", "cushion", "target"),
    ("basket", "basket", "target"),
    ("shoe", "shoe", "target"),
    ("toilet paper", "toilet paper", "target"),
    ("table lamp", "table lamp", "target"),
    ("chair", "chair", "receptacle"),
    ("dining chair", "dining chair", "receptacle"),
    ("cabinet", "cabinet", "receptacle"),
    ("cabinet /otherroom", "cabinet", "receptacle"),
    ("kitchen cabinet", "kitchen cabinet", "receptacle"),
    ("Kitchen  Cabinet, Lower", "kitchen cabinet", "receptacle"),
    ("KITCHEN-CABINET", "kitchen cabinet", "receptacle"),
    ("cabinet kitchen", "kitchen cabinet", "receptacle"),
    ("kitchen lower cabinet", "kitchen cabinet", "receptacle"),
    ("shelf", "shelf", "receptacle"),
    ("shelves", "shelf", "receptacle"),
    ("table", "table", "receptacle"),
    ("lamp table", "side table", "receptacle"),
    ("coffee table", "coffee table", "receptacle"),
    ("bed", "bed", "receptacle"),
    ("couch", "sofa", "receptacle"),
    ("desk", "desk", "receptacle"),
    ("nightstand", "nightstand", "receptacle"),
    ("Night Stand", "nightstand", "receptacle"),
    ("bedside table", "nightstand", "receptacle"),
    ("dresser", "dresser", "receptacle"),
    ("sink", "sink", "receptacle"),
    ("washbasin", "sink", "receptacle"),
    ("kitchen counter", "counter", "receptacle"),
    ("countertop", "counter", "receptacle"),
    ("trashcan", "trash can", "receptacle"),
    ("Trash-Can", "trash can", "receptacle"),
    ("armchair", "armchair", "receptacle"),
    ("aemchair", "armchair", "receptacle"),  # a typo in the HM3D raw names, fixed by its category column
    ("wardrobe", "wardrobe", "receptacle"),
    ("fridge", "refrigerator", "receptacle"),
    ("TV stand", "tv stand", "receptacle"),
]


@pytest.mark.parametrize("raw,cls,role", EXPECTED)
def test_expected_lookups(raw, cls, role):
    assert vocab.lookup(raw) == (cls, role)


STRUCTURAL = ["wall", "floor", "ceiling", "door", "window", "door frame", "Window Frame", "beam", "support beam",
              "column", "pillar", "stairs", "stair step", "railing", "handrail", "banister", "ceiling lamp", "lamp",
              "wall lamp", "chandelier", "picture", "painting", "photo", "curtain", "blinds", "mirror", "wall clock",
              "clock wall", "rug", "carpet", "tv", "radiator", "vent", "tap", "faucet", "towel bar", "unknown",
              "wall /otherroom", "", "   ", "!!", None]


@pytest.mark.parametrize("raw", STRUCTURAL)
def test_structural_and_fixed_names_map_to_nothing(raw):
    assert vocab.lookup(raw) == (None, None)


def test_no_class_list_maps_to_nothing():
    for name in build.NO_CLASS:
        assert vocab.lookup(name) == (None, None), name


@pytest.mark.parametrize("raw,cls", [
    ("pillows", "pillow"), ("books", "book"), ("shelves", "shelf"), ("plant pot", "flowerpot"),
    ("end table", "side table"), ("sofachair", "armchair"), ("kitchencounter", "counter"),
    ("bed side table", "nightstand"), ("bath cabinet", "bathroom cabinet"), ("purse", "handbag"),
    ("couch", "sofa"), ("trash can", "trash can"),
])
def test_mp3d_raw_names(raw, cls):
    rows = {r["raw_category"]: r for r in _data_rows("mp3d_raw.tsv")}
    assert rows[raw]["class"] == cls, "the MP3D table row"
    assert vocab.lookup(raw)[0] == cls


def test_normalize():
    assert vocab.normalize("Kitchen  Cabinet, Lower") == "kitchen cabinet lower"
    assert vocab.normalize("KITCHEN-CABINET") == "kitchen cabinet"
    assert vocab.normalize("  Children's  Toy\t") == "childrens toy"
    assert vocab.normalize("Café") == "cafe"
    assert vocab.normalize("łamp") == "lamp"
    assert vocab.normalize("cabinet kitchen", sort_tokens=True) == vocab.normalize("Kitchen Cabinet", sort_tokens=True)


def test_every_alias_table_entry_maps_to_its_class():
    known = set(vocab.targets()) | set(vocab.receptacles())
    for fname in ("hm3d_raw.tsv", "mp3d_raw.tsv"):
        rows = _data_rows(fname)
        assert rows, fname
        for r in rows:
            cls = r["class"] or None
            assert cls is None or cls in known, (fname, r)
            if cls:
                assert r["role"] == vocab.role(cls)
            assert vocab.lookup(r["raw_category"])[0] == cls, (fname, r)
    assert len(_data_rows("hm3d_raw.tsv")) == 2367 and len(_data_rows("mp3d_raw.tsv")) == 1659
    for r in _data_rows("aliases.tsv"):
        assert r["class"] == "" or r["class"] in known, r
        assert vocab.lookup(r["key"])[0] == (r["class"] or None), r


def test_aliases_and_classes():
    assert "kitchen lower cabinet" in vocab.aliases("kitchen cabinet")
    assert "couch" in vocab.aliases("sofa") and "sofa" in vocab.aliases("sofa")
    for c in vocab.classes():
        assert set(c) >= {"name", "role", "n_aliases", "frequency", "mpcat40"}
        assert c["n_aliases"] == len(vocab.aliases(c["name"])) >= 1
        assert all(vocab.lookup(a)[0] == c["name"] for a in vocab.aliases(c["name"]))
    with pytest.raises(KeyError):
        vocab.aliases("spaceship")
    seen = {}
    for c in vocab.classes():
        for a in vocab.aliases(c["name"]):
            assert a not in seen, f"{a!r} is an alias of {seen.get(a)} and {c['name']}"
            seen[a] = c["name"]


def test_unmapped():
    assert vocab.unmapped(["wall", "pillow", "Wall", "ceiling lamp", "sofa", "wall"]) == ["Wall", "ceiling lamp", "wall"]
    assert vocab.unmapped([]) == []


def test_lookup_is_cached():
    vocab.lookup("Kitchen  Cabinet, Lower")
    before = vocab.lookup.cache_info().hits
    vocab.lookup("Kitchen  Cabinet, Lower")
    assert vocab.lookup.cache_info().hits == before + 1


def test_cli_json(capsys):
    assert main(["vocab", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["targets", "receptacles"]
    assert out == {"targets": vocab.targets(), "receptacles": vocab.receptacles()}


def test_cli_table_and_lookup(capsys):
    assert main(["vocab"]) == 0
    out = capsys.readouterr().out
    assert "121 targets" in out and "48 receptacles" in out and "kitchen cabinet" in out
    assert main(["vocab", "--lookup", "Kitchen  Cabinet, Lower", "wall", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got == [{"raw": "Kitchen  Cabinet, Lower", "class": "kitchen cabinet", "role": "receptacle"},
                   {"raw": "wall", "class": None, "role": None}]


def test_data_files_are_fresh(tmp_path):
    """Rebuilding from the reference tables gives the checked-in files (python -m ltrrie.vocab.build REF)."""
    out = tmp_path / "data"
    assert build.main([str(REFERENCE), "--out", str(out)]) == 0
    here = Path(build.__file__).parent / "data"
    for f in sorted(out.iterdir()):
        assert f.read_text() == (here / f.name).read_text(), f"{f.name} is stale: rerun the build"
    assert build.main([str(REFERENCE), "--check"]) == 0
