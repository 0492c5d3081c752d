"""A SoSci study to the lab tree: `ltrrie annotate import --format sosci` keeps each interview's RD01_01, `ltrrie
annotate export` writes it as respondent_serial, samples.jsonl keeps it, and the lab export's instruction ids
(`{env}_target_{img}_to_dest_{img}_{serial}`, the lab's create_database_json.py takes RD01_01 as the serial) carry
it, made unique among the instructions of one image pair; without one, the export's own serial. ids.json maps them
back. Real SQLite, a real fake BUILD, the SoSci download written as SoSci writes it (UTF-16, tabs, CRLF)."""
import json
from collections import Counter

from sqlalchemy import select

from dataset_fixtures import make_build, many_envs
from ltrrie.cli import main
from ltrrie.core.io import read_jsonl

TEXTS = ["Please carry the {t} on the left to the {r} on the right side of the room",
         "Take the small {t} and put it on the {r} near the window please",
         "Bring the {t} from the shelf over to the {r} next to the door"]


def _download(path, rows, items):
    header = (["CASE", "SERIAL", "REF", "QUESTNNR", "MODE", "STARTED"] + [f"BX{i:02d}_01" for i in range(1, items + 1)]
              + [f"IV01_{i:02d}" for i in range(1, items + 1)] + ["RD01_01", "TIME_SUM", "FINISHED"])
    lines = ["\t".join(header)] + ["\t".join(r.get(h, "") for h in header) for r in rows]
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode("utf-16"))
    return path


def _row(case, rd, seqs, by_seq, k):
    r = {"CASE": str(case), "QUESTNNR": "carry", "MODE": "interview", "STARTED": "2024-03-01 10:00:00",
         "RD01_01": rd, "TIME_SUM": str(30 * len(seqs)), "FINISHED": "1"}
    for nn, seq in enumerate(seqs, 1):
        p = by_seq[seq]
        r[f"IV01_{nn:02d}"] = f"{seq:05d}.jpg"
        r[f"BX{nn:02d}_01"] = TEXTS[(k + nn) % 3].format(t=p["target"]["class"], r=p["receptacle"]["class"])
    return r


def test_respondent_serial_is_the_serial_of_the_lab_instruction_ids(tmp_path, capsys):
    from annotation_site import queue
    from annotation_site.db import Database
    from annotation_site.models import Annotation, Pair, Study

    fb = make_build(tmp_path, envs=many_envs(4, 2, seed=9), per_pair=1)
    db_path = tmp_path / "site.db"
    assert main(["annotate", "init", str(db_path), "--pairs", str(fb.build / "pairs.jsonl"), "--per-pair", "4",
                 "--study", "s1"]) == 0
    capsys.readouterr()
    db = Database(str(db_path))
    with db.read() as s:
        by_seq = {p.seq: p.data for p in s.scalars(select(Pair))}
    n = len(by_seq)
    assert n >= 6
    every = list(range(1, n + 1))
    rows = [_row(1, "483920", every, by_seq, 0),  # every pair
            _row(2, "483920", [3, 1, 2], by_seq, 1),  # the same random serial on pairs 1-3: made unique there
            _row(3, "", [1, 2], by_seq, 2),  # no serial: the export's own
            _row(4, " 77-41_1 ", [4], by_seq, 0)]  # letters and digits only in a lab id
    f = _download(tmp_path / "data_carry.csv", rows, n)
    assert main(["annotate", "import", str(db_path), str(f), "--format", "sosci"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["added"] == n + 3 + 2 + 1 and rep["through_image_variable"] == rep["added"]
    # a site annotation whose entry parameters name RD01_01 (an API client may send any): not a respondent serial
    from annotation_site.queue import Submission
    from annotation_site.security import load_keys

    with db.read() as s:
        st = s.scalar(select(Study).where(Study.name == "s1"))
    e = queue.enter(db, db.run(load_keys), st, "api", "worker1", "sess", {"RD01_01": "999999"})
    r = queue.claim(db, st, e.session_id, e.annotator_id)
    queue.submit(db, st, e.session_id, e.annotator_id, r.lease.id, Submission("key-site-abcdef", TEXTS[0].format(
        t=r.pair.data["target"]["class"], r=r.pair.data["receptacle"]["class"])))
    with db.read() as s:
        study_id = st.id
        ann_ids = s.scalars(select(Annotation.id)).all()
    for a in ann_ids:
        queue.review_annotation(db, study_id, a, "accepted")
    db.dispose()

    ann_path = tmp_path / "annotations.jsonl"
    assert main(["annotate", "export", str(db_path), "--out", str(ann_path)]) == 0
    anns = {a["annotation_id"]: a for a in read_jsonl(ann_path)}
    assert Counter(a["respondent_serial"] for a in anns.values()) == {"483920": n + 3, None: 3, "77-41_1": 1}

    targets = tmp_path / "t.json"
    targets.write_text(json.dumps({"val": {"environments": 1}, "test": {"environments": 2, "sources": {
        "hm3d": {"environments": 1}, "mp3d": {"environments": 1}}}}))
    assert main(["split", str(fb.build), "--annotations", str(ann_path), "--targets", str(targets)]) == 0
    samples = {s["sample_id"]: s for s in read_jsonl(fb.build / "samples.jsonl")}
    assert {k: s.get("respondent_serial") for k, s in samples.items()} == {
        k: a["respondent_serial"] for k, a in anns.items()}

    out = tmp_path / "ds"
    assert main(["export", str(fb.build), "--out", str(out), "--formats", "jsonl,lab"]) == 0
    recs = {r["instruction_id"]: r for s in ("train", "val", "test") for r in read_jsonl(out / f"{s}.jsonl")}
    ids = json.loads((out / "lab" / "ids.json").read_text())["instructions"]
    assert sorted(ids.values()) == sorted(recs) and len(ids) == len(anns)  # one to one
    database = []
    for rel in ("data/hm3d/hm3d_dataset/hm3d_database.json", "data/ltrpo_dataset/ltrpo_database.json"):
        database += json.loads((out / "lab" / rel).read_text())
    assert {r["instruction_id"] for r in database} == set(ids)
    groups = {}  # lab id without its serial (one image pair: pairs may share both views) -> [(RD01_01, serial, own)]
    for lab_id, iid in ids.items():
        rec = recs[iid]
        ann = anns[rec["sample_id"]]
        env, w1, t_img, w2, w3, r_img, serial = lab_id.split("_")
        assert (w1, w2, w3) == ("target", "to", "dest") and serial.isalnum()
        groups.setdefault(lab_id.rsplit("_", 1)[0], []).append((ann["respondent_serial"], serial,
                                                                  iid.rsplit("_")[-1]))
        for r in (r for r in database if r["instruction_id"] == lab_id):
            assert r["other"]["respondent_serial"] == ann["respondent_serial"]
            assert r["gpt3_embeddings"].endswith(f"/{env}/target_{t_img}_to_dest_{r_img}_{serial}.npy")
    shared = 0
    for got in groups.values():
        theirs = sorted(lab for rd, lab, _ in got if rd == "483920")
        # respondents 1 and 2 both have 483920: the ids of one image pair get 483920, 483920x2, ...
        assert theirs == ["483920"] + [f"483920x{k}" for k in range(2, len(theirs) + 1)]
        shared += len(theirs) > 1
        # no serial: the export's own serial of that instruction (its count among the image pair's instructions)
        assert [lab for rd, lab, own in got if rd is None] == [own for rd, lab, own in got if rd is None]
        assert [lab for rd, lab, _ in got if rd == "77-41_1"] in ([], ["77411"])
    assert shared >= 3 and sum(rd is None for g in groups.values() for rd, _, _ in g) == 3
    assert sum(lab == "77411" for g in groups.values() for _, lab, _ in g) == 1
