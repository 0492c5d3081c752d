"""The ``ltrrie annotate`` commands: init, invite, export (records.Annotation compatible), import --format sosci."""
from __future__ import annotations

import json
import re

from sqlalchemy import select

from annotation_site import queue
from annotation_site.db import Database
from annotation_site.models import Annotation, Study
from annotation_site.queue import Submission
from annotation_site.security import load_keys
from ltrrie.cli import main
from ltrrie.core.records import Annotation as AnnotationRecord

TEXT = "Please carry the red cup next to the lamp to the wooden table by the window"


def test_init_invite_export(db_url, build, tmp_path, capsys):
    assert main(["annotate", "init", db_url, "--pairs", str(build), "--per-pair", "2", "--study", "s1",
                 "--tasks-per-session", "5", "--set", "qc.min_seconds=0"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["pairs_added"] == 12 and "admin token" in err
    assert main(["annotate", "init", db_url, "--pairs", str(build), "--study", "s1"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out)["pairs_added"] == 0 and "admin token" not in err
    assert main(["annotate", "invite", db_url, "--count", "3", "--base-url", "https://ann.example.org/"]) == 0
    urls = capsys.readouterr().out.split()
    assert len(urls) == 3 and all(re.fullmatch(r"https://ann\.example\.org/i/[\w-]{20,}", u) for u in urls)

    db = Database(db_url)
    keys = db.run(load_keys)
    with db.read() as s:
        st = s.scalar(select(Study))
    made = []
    for w in ("PID-raw-1", "PID-raw-2"):
        e = queue.enter(db, keys, st, "prolific", w, "sess")
        for n in range(3):
            r = queue.claim(db, st, e.session_id, e.annotator_id)
            ann, _ = queue.submit(db, st, e.session_id, e.annotator_id, r.lease.id,
                                  Submission(f"{w}-{n}-key", f"{TEXT} {w} {n}", target_candidate=0 if n == 0 else None))
            made.append(ann.id)
    queue.review_annotation(db, st.id, made[0], "accepted")
    queue.review_annotation(db, st.id, made[1], "rejected")
    out_file = tmp_path / "annotations.jsonl"
    assert main(["annotate", "export", db_url, "--out", str(out_file)]) == 0
    assert "pending review" in capsys.readouterr().err
    rows = [json.loads(x) for x in out_file.read_text().splitlines()]
    assert [r["annotation_id"] for r in rows] == [made[0]]
    assert main(["annotate", "export", db_url, "--out", str(out_file), "--status", "accepted,pending"]) == 0
    rows = [json.loads(x) for x in out_file.read_text().splitlines()]
    assert len(rows) == 5 and made[1] not in {r["annotation_id"] for r in rows}
    for r in rows:  # the raw platform ids appear only inside the instruction texts written here
        assert "PID-raw" not in json.dumps({k: v for k, v in r.items() if k != "instruction"})
    for r in rows:
        AnnotationRecord.model_validate(r)  # the export is records.Annotation-compatible
        assert {"annotation_id", "pair_id", "instruction", "target_bbox", "receptacle_bbox", "annotator", "seconds",
                "qc_flags", "env_id", "target_instance_id", "receptacle_instance_id", "target_class",
                "receptacle_class", "reselected"} <= set(r)
        assert re.fullmatch(r"[0-9a-f]{20}", r["annotator"]) and r["annotator"] == r["annotator_hash"]
    first = next(r for r in rows if r["annotation_id"] == made[0])
    assert first["target_reselected"] and first["reselected"] and first["status"] == "accepted"
    db.dispose()


def _sosci_file(path, rows, header=("CASE", "SERIAL", "REF", "QUESTNNR", "MODE", "STARTED", "BX01_01", "BX02_01",
                                    "BX03_01", "BX99_01", "TIME_SUM", "FINISHED"), labels=True):
    lines = ["\t".join(header)]
    if labels:
        lines.append("\t".join(["Interview number", "Serial", "Reference", "Questionnaire", "Mode", "Started",
                                "Text 1", "Text 2", "Text 3", "Text 99", "Time", "Finished"]))
    lines += ["\t".join(r) for r in rows]
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode("utf-16"))  # UTF-16 with BOM, as SoSci writes it
    return path


def test_import_sosci(db_url, build, tmp_path, capsys):
    assert main(["annotate", "init", db_url, "--pairs", str(build), "--per-pair", "1", "--study", "s1"]) == 0
    capsys.readouterr()
    f = _sosci_file(tmp_path / "data_project.csv", [
        ["101", "", "PANEL-A", "base", "interview", "2024-01-01 10:00:00", "Bring the green mug to the shelf", "",
         "Carry the book from the sofa to the desk by the wall", "x", "120", "1"],
        ["102", "", "", "base", "interview", "2024-01-01 10:05:00", "Take the white towel über to the bed",
         "-9", "Carry the book from the sofa to the desk by the wall", "", "60", "1"],
    ])
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci"]) == 0
    out, err = capsys.readouterr()
    rep = json.loads(out)
    assert rep["rows"] == 2 and rep["added"] == 4 and rep["empty"] == 2 and rep["unknown_columns"] == ["BX99_01"]
    assert rep["beyond_k"] == 2  # K=1 and pairs 1 and 3 got two texts each: the second ones are kept, flagged
    assert "BX99_01" in err
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["added"] == 0 and rep["already_present"] == 4
    db = Database(db_url)
    with db.read() as s:
        anns = s.scalars(select(Annotation).order_by(Annotation.created_at)).all()
    assert {a.instruction for a in anns} >= {"Take the white towel über to the bed"}
    assert all(a.origin == "sosci" and a.status == "pending" for a in anns)
    assert sorted(a.seconds for a in anns) == [30.0, 30.0, 60.0, 60.0]  # TIME_SUM / texts typed
    assert sum("beyond_k" in a.qc_flags for a in anns) == 2
    # the mapping file form
    m = tmp_path / "map.csv"
    m.write_text("column,pair_id\nBX99_01,p00007\n")
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci", "--map", str(m)]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["added"] == 1 and rep["unknown_columns"] == []
    db.dispose()


def test_import_sosci_rejects_other_files(db_url, tmp_path, build, capsys):
    db = db_url
    assert main(["annotate", "init", db, "--pairs", str(build)]) == 0
    capsys.readouterr()
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"a,b,c\n\xff\xfe\xfa")
    assert main(["annotate", "import", db, str(bad), "--format", "sosci"]) == 2
    assert "bad.csv" in capsys.readouterr().err


def test_cli_errors_are_clear(db_url, tmp_path, capsys):
    assert main(["annotate", "export", db_url, "--out", str(tmp_path / "o.jsonl")]) == 2  # an empty database
    assert "annotate init" in capsys.readouterr().err
    if db_url.startswith("postgresql"):
        gone = db_url.rsplit("/", 1)[0] + "/ltrrie_no_such_database"
        assert main(["annotate", "export", gone, "--out", str(tmp_path / "o.jsonl")]) == 2
        err = capsys.readouterr().err
        assert "cannot open the database" in err and "ltrrie_no_such_database" in err
    assert main(["annotate", "init", str(tmp_path / "x.db"), "--pairs", str(tmp_path / "missing.jsonl")]) == 2
    assert "missing.jsonl" in capsys.readouterr().err


def test_init_validates_every_setting(tmp_path, build, capsys):
    """Issue 24.3: a bad study setting is an init error naming the key (or flag) and the allowed values; nothing is
    stored, so the site never answers 500 for it later."""
    db = str(tmp_path / "v.db")
    bad = [(["--set", "qc.min_seconds=abc"], "qc.min_seconds", "a number >= 0"),
           (["--set", "gold_every=abc"], "gold_every", "a whole number 0..100000"),
           (["--set", "tasks_per_session=-3"], "tasks_per_session", "a whole number 1..100000"),
           (["--set", "entry=bogus"], "entry", "one of: open, invite"),
           (["--set", "qc.near_duplicate=5"], "qc.near_duplicate", "a number > 0 and <= 1"),
           (["--set", "gold_every=true"], "gold_every", "a whole number 0..100000"),
           (["--tasks-per-session", "0"], "--tasks-per-session", "a whole number 1..100000"),
           (["--lease-minutes", "-1"], "--lease-minutes", "a number > 0"),
           (["--completion-url", "ftp://x"], "--completion-url", "an http:// or https:// URL"),
           (["--set", "min_chars=50", "--set", "max_chars=10"], "min_chars", "at most max_chars")]
    for extra, key, allowed in bad:
        assert main(["annotate", "init", db, "--pairs", str(build), *extra]) == 2, extra
        err = capsys.readouterr().err
        assert key in err and allowed in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert main(["annotate", "init", db, "--pairs", str(build), "--set", "qc.min_seconds=2.5", "--set",
                 "entry=invite", "--lease-minutes", "1", "--set", "completion_code=1234"]) == 0
    capsys.readouterr()
    # a later init that would break the stored settings (lease longer than the renewal limit) is refused too
    assert main(["annotate", "init", db, "--set", "lease_max_seconds=30"]) == 2
    assert "lease_max_seconds" in capsys.readouterr().err
    from annotation_site import studies

    d = Database(db)
    with d.read() as s:
        cfg = studies.get_study(s, "default").config
    assert cfg["qc"]["min_seconds"] == 2.5 and cfg["entry"] == "invite" and cfg["lease_seconds"] == 60
    assert cfg["completion_code"] == "1234" and "lease_max_seconds" not in cfg
    d.dispose()


def test_serve_refuses_a_port_out_of_range_and_bad_stored_settings(tmp_path, build, capsys):
    """Issue 24.4: ports are 1-65535 (99999 used to print it and listen on 34463). A database whose settings were
    stored before init checked them is refused too, naming the study and the key."""
    db = str(tmp_path / "p.db")
    assert main(["annotate", "init", db, "--pairs", str(build)]) == 0
    capsys.readouterr()
    for port in ("99999", "0", "-1"):
        assert main(["annotate", "serve", db, "--port", port]) == 2
        err = capsys.readouterr().err
        assert "--port" in err and "1-65535" in err and "serving" not in err
    d = Database(db)
    with d.write() as s:  # what an init before the settings were checked could store
        s.scalar(select(Study)).config = {"qc": {"min_seconds": "abc"}}
    d.dispose()
    assert main(["annotate", "serve", db, "--port", "8000"]) == 2
    err = capsys.readouterr().err
    assert "study 'default'" in err and "qc.min_seconds" in err and "serving" not in err


def test_export_counts_the_pending_of_its_study_without_gold(db_url, build, tmp_path, capsys):
    """Issues 24.8 and 25.7: the pending count of `export --study s1` is s1's, and gold annotations are not
    counted (the admin page counts them apart)."""
    from ltrrie.synth.site_builds import make_build

    gold = make_build(tmp_path / "gold", n_pairs=1, seed=7, pairs_name="gold.jsonl", prefix="gold")
    for study, extra in (("s1", ["--gold", str(gold), "--set", "gold_every=1"]), ("s2", [])):
        assert main(["annotate", "init", db_url, "--pairs", str(build), "--study", study, *extra]) == 0
    capsys.readouterr()
    db = Database(db_url)
    keys = db.run(load_keys)
    for name, n in (("s1", 3), ("s2", 2)):  # s1: 2 pending + 1 gold, s2: 2 pending
        with db.read() as s:
            st = s.scalar(select(Study).where(Study.name == name))
        e = queue.enter(db, keys, st, "api", f"w-{name}", "sess")
        for i in range(n):
            r = queue.claim(db, st, e.session_id, e.annotator_id)
            queue.submit(db, st, e.session_id, e.annotator_id, r.lease.id, Submission(f"k-{name}-{i}-x", f"{TEXT} {i}"))
    db.dispose()
    out = str(tmp_path / "o.jsonl")
    assert main(["annotate", "export", db_url, "--out", out, "--study", "s1"]) == 0
    assert "2 annotations are still pending review" in capsys.readouterr().err
    assert main(["annotate", "export", db_url, "--out", out]) == 0
    assert "4 annotations are still pending review" in capsys.readouterr().err
    assert main(["annotate", "export", db_url, "--out", out, "--include-gold", "--study", "s1"]) == 0
    assert "3 annotations are still pending review" in capsys.readouterr().err


def test_invite_prints_no_platform_links_for_an_invite_only_study(tmp_path, build, capsys):
    """Issue 25.8: an invite-only study's Prolific / MTurk links answer 403, so --platform-links prints none, and
    says why; an open study's are printed."""
    db = str(tmp_path / "i.db")
    assert main(["annotate", "init", db, "--pairs", str(build), "--study", "closed", "--set", "entry=invite"]) == 0
    assert main(["annotate", "init", db, "--pairs", str(build), "--study", "open"]) == 0
    capsys.readouterr()
    assert main(["annotate", "invite", db, "--study", "closed", "--platform-links"]) == 0
    out, err = capsys.readouterr()
    assert len(out.split()) == 1 and "/i/" in out
    assert "Prolific: http" not in err and "MTurk (ExternalQuestion)" not in err
    assert "invite-only" in err and "entry=open" in err
    assert main(["annotate", "invite", db, "--study", "open", "--platform-links"]) == 0
    err = capsys.readouterr().err
    assert "Prolific: http" in err and "MTurk (ExternalQuestion): http" in err
