"""The contract with the annotation site: pairs -> site -> `ltrrie annotate export` -> split -> export."""
import json

from sqlalchemy import select

from dataset_fixtures import make_build, many_envs
from ltrrie.cli import main
from ltrrie.core.io import read_jsonl

TEXTS = ["Please carry the {t} on the left to the {r} on the right side of the room",
         "Take the small {t} and put it on the {r} near the window please",
         "Bring the {t} from the shelf over to the {r} next to the door"]


def test_site_export_feeds_split_and_export(tmp_path):
    from annotation_site import queue
    from annotation_site.db import Database
    from annotation_site.models import Study
    from annotation_site.queue import Submission
    from annotation_site.security import load_keys

    fb = make_build(tmp_path, envs=many_envs(4, 2, seed=9), per_pair=1)
    db_path = tmp_path / "site.db"
    assert main(["annotate", "init", str(db_path), "--pairs", str(fb.build / "pairs.jsonl"), "--per-pair", "1",
                 "--study", "s1"]) == 0
    db = Database(str(db_path))
    keys = db.run(load_keys)
    with db.read() as s:
        st = s.scalar(select(Study).where(Study.name == "s1"))
    pairs = {p["pair_id"]: p for p in read_jsonl(fb.build / "pairs.jsonl")}
    submitted = 0
    for w in range(len(pairs)):
        e = queue.enter(db, keys, st, "api", f"worker{w}", "sess")
        r = queue.claim(db, st, e.session_id, e.annotator_id)
        if r.done:
            break
        pair = pairs[r.pair.pair_id]
        text = TEXTS[w % len(TEXTS)].format(t=pair["target"]["class"], r=pair["receptacle"]["class"])
        reselect = w % 3 == 0  # pick the image's first other candidate box as the target
        ann, _ = queue.submit(db, st, e.session_id, e.annotator_id, r.lease.id,
                              Submission(f"key-{w}-abcdef", text, target_candidate=0 if reselect else None))
        queue.review_annotation(db, st.id, ann.id, "accepted")
        submitted += 1
    db.dispose()
    assert submitted == len(pairs)
    ann_path = tmp_path / "annotations.jsonl"
    assert main(["annotate", "export", str(db_path), "--out", str(ann_path)]) == 0
    anns = read_jsonl(ann_path)
    assert len(anns) == submitted
    targets = tmp_path / "t.json"
    targets.write_text(json.dumps({"val": {"environments": 1}, "test": {"environments": 2, "sources": {
        "hm3d": {"environments": 1}, "mp3d": {"environments": 1}}}}))
    assert main(["split", str(fb.build), "--annotations", str(ann_path), "--targets", str(targets)]) == 0
    assert main(["export", str(fb.build), "--out", str(tmp_path / "ds"), "--formats", "jsonl,lab"]) == 0
    recs = {r["sample_id"]: r for s in ("train", "val", "test") for r in read_jsonl(tmp_path / "ds" / f"{s}.jsonl")}
    assert len(recs) == submitted
    for a in anns:
        r = recs[str(a["annotation_id"])]
        p = pairs[a["pair_id"]]
        assert r["instruction"] == a["instruction"] and r["annotator"] == a["annotator"]
        assert r["target"]["bbox"] == a["target_bbox"]
        if a["target_reselected"]:
            other = p["target"]["candidates"][0]
            assert r["target"]["reselected"] and r["target"]["instance_id"] == other["instance_id"]
            assert r["target"]["class"] == other["class"]
        else:
            assert r["target"]["instance_id"] == p["target"]["instance_id"]
        assert r["target"]["image_id"] in r["target"]["relevant_image_ids"]
