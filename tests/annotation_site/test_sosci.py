"""SoSci Survey as the DM2RM lab ran it: the kit (one picture per pair, the random generator's list) and the import
of their data download (UTF-16 TSV with the lab's header: BXnn_01 texts, IV01_nn images, RD01_01, TIMEnnn,
FINISHED), on SQLite and PostgreSQL. The header is built from the one quoted in the lab's create_database_json.py
(see /work/notes/lab-contract.md, section 7)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from sqlalchemy import select

from annotation_site.db import Database
from annotation_site.export import export_rows
from annotation_site.models import Annotation, Pair, WorkSession
from ltrrie.cli import main
from ltrrie.synth.site_builds import make_build

TEXTS = ["Please pick up the {t} in the red box and put it on the {r} on the right",
         "Take the small {t} from the left picture and carry it to the {r}",
         "Bring the {t} near the wall over to the {r} in the other room, please"]


def lab_header(items: int = 30, pages: int = 35) -> list[str]:
    """The column order of the lab's download: BX01_01, then BXnn_01 from the last item down to 02, IV01_01..nn,
    OT01_01 OT02_01 OT06 RD01_01, TIME001..TIMEppp, and SoSci's closing variables."""
    return (["CASE", "SERIAL", "REF", "QUESTNNR", "MODE", "STARTED", "BX01_01"]
            + [f"BX{i:02d}_01" for i in range(items, 1, -1)] + [f"IV01_{i:02d}" for i in range(1, items + 1)]
            + ["OT01_01", "OT02_01", "OT06", "RD01_01"] + [f"TIME{i:03d}" for i in range(1, pages + 1)]
            + ["TIME_SUM", "MAILSENT", "LASTDATA", "FINISHED", "Q_VIEWER", "LASTPAGE", "MAXPAGE", "MISSING",
               "MISSREL", "TIME_RSI"])


def test_lab_header_is_the_quoted_one():
    h = lab_header()
    assert h[:8] == ["CASE", "SERIAL", "REF", "QUESTNNR", "MODE", "STARTED", "BX01_01", "BX30_01"]
    assert h[35] == "BX02_01" and h[36] == "IV01_01" and h[65] == "IV01_30"
    assert h[66:70] == ["OT01_01", "OT02_01", "OT06", "RD01_01"] and h[70] == "TIME001" and h[104] == "TIME035"
    assert h[-10:] == ["TIME_SUM", "MAILSENT", "LASTDATA", "FINISHED", "Q_VIEWER", "LASTPAGE", "MAXPAGE", "MISSING",
                       "MISSREL", "TIME_RSI"]


def _quote(v: str) -> str:
    return '"' + v.replace('"', '""') + '"' if any(c in v for c in '\t\n\r"') else v


def _download(path, header, rows, encoding="utf-16", quote_all=False):
    """A data download as SoSci writes it: tab-separated, CRLF, UTF-16 with a byte-order mark."""
    q = (lambda v: '"' + v.replace('"', '""') + '"') if quote_all else _quote
    lines = ["\t".join(q(h) for h in header)]
    lines += ["\t".join(q(r.get(h, "")) for h in header) for r in rows]
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode(encoding))
    return path


@pytest.fixture
def study(db_url, tmp_path):
    pairs = make_build(tmp_path / "build", n_pairs=34, seed=5)
    assert main(["annotate", "init", db_url, "--pairs", str(pairs), "--per-pair", "2", "--study", "s1",
                 "--set", "qc.min_seconds=5"]) == 0
    db = Database(db_url)
    with db.read() as s:
        by_seq = {p.seq: p.data for p in s.scalars(select(Pair))}
    db.dispose()
    return db_url, by_seq


def test_kit_pictures_pool_and_setup(study, tmp_path, capsys):
    db_url, by_seq = study
    capsys.readouterr()
    out = tmp_path / "kit"
    assert main(["annotate", "sosci-kit", db_url, "--out", str(out), "--items", "30"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["pairs"] == 34 and rep["items"] == 30
    names = (out / "pool.txt").read_text().split()
    assert names == [f"{i:05d}.jpg" for i in range(1, 35)]
    rows = [line.split("\t") for line in (out / "pairs.tsv").read_text().splitlines()[1:]]
    assert [(r[0], int(r[1])) for r in rows] == [(n, i) for i, n in enumerate(names, 1)]
    setup = (out / "questionnaire.md").read_text()
    for words in ("RG01", "IV01_30", "RD01_01", "BX30", "put(", "--first-item-page 2", "UTF-16"):
        assert words in setup, words
    # the picture: target (red box) left, receptacle (green box) right, same height
    data = by_seq[7]
    t = Image.open(tmp_path / "build" / data["target"]["image"])
    pic = np.asarray(Image.open(out / "images" / "00007.jpg").convert("RGB")).astype(int)
    assert pic.shape[0] == t.height and pic.shape[1] > 2 * t.width
    x0, y0, x1, y1 = (int(v) for v in data["target"]["bbox"])
    edge = pic[y0:y1, x0]  # the box's left edge in the left picture
    assert (edge[:, 0] > 150).mean() > 0.8 and (edge[:, 1] < 100).mean() > 0.8  # red
    rx0, ry0, rx1, ry1 = (int(v) for v in data["receptacle"]["bbox"])
    off = pic.shape[1] - t.width  # the right picture starts after the gap (same size images here)
    edge = pic[ry0:ry1, off + rx0]
    assert (edge[:, 1] > 150).mean() > 0.8 and (edge[:, 0] < 100).mean() > 0.8  # green
    assert main(["annotate", "sosci-kit", db_url, "--out", str(out), "--items", "35"]) == 2
    assert "35 items per respondent but the study has 34 pairs" in capsys.readouterr().err


def _row(case, drawn, texts, times, finished="1", rd="", ref=""):
    r = {"CASE": str(case), "SERIAL": "", "REF": ref, "QUESTNNR": "carry", "MODE": "interview",
         "STARTED": "2023-06-01 10:00:00", "FINISHED": finished, "RD01_01": rd, "TIME_SUM": str(sum(times)),
         "LASTDATA": "2023-06-01 10:30:00", "TIME_RSI": "0.8", "MISSING": "0", "OT06": "1"}
    for nn, (seq, text) in enumerate(zip(drawn, texts), 1):
        r[f"IV01_{nn:02d}"] = f"https://www.soscisurvey.de/carry/{seq:05d}.jpg"
        r[f"BX{nn:02d}_01"] = text
    for page, sec in enumerate(times, 1):
        r[f"TIME{page:03d}"] = str(sec)
    return r


def test_import_the_labs_download(study, tmp_path, capsys):
    db_url, by_seq = study
    capsys.readouterr()
    header = lab_header()
    rng = np.random.default_rng(1)
    draws = [list(rng.permutation(np.arange(1, 35))[:30]) for _ in range(3)]

    def texts(drawn, k):
        return [TEXTS[(k + i) % 3].format(t=by_seq[s]["target"]["class"], r=by_seq[s]["receptacle"]["class"])
                for i, s in enumerate(drawn)]

    a_texts = texts(draws[0], 0)
    a_texts[1] = 'Carry the "big"\tcup,\r\nthen put it on the table by the door'  # quoted: a tab, CRLF, quotes
    a_texts[2] = ""  # an empty item
    a_texts[3] = "ok"  # too short
    a_times = [20] + [30] * 30 + [10, 5, 5, 5]  # page 1 = intro, item nn on page nn + 1
    a_times[4 + 1] = 2  # item 5 typed in 2 s: too fast
    rows = [
        _row(1, draws[0], a_texts, a_times, rd="483920"),
        _row(2, draws[1], texts(draws[1], 1), [30] * 35, finished="0", rd="112233"),  # broke off: not imported
        _row(3, draws[2], ["Carry the cup to the table please now"] * 30, [30] * 35, rd="774411"),  # one text 30x
    ]
    f = _download(tmp_path / "data_carry.csv", header, rows)
    assert f.read_bytes()[:2] == b"\xff\xfe"
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci"]) == 0
    out, err = capsys.readouterr()
    rep = json.loads(out)
    assert rep["rows"] == 3 and rep["unfinished"] == 1 and rep["unfinished_cases"] == ["2"]
    assert "unfinished" in err and "CASE 2" in err
    assert rep["added"] == 29 + 30 and rep["empty"] == 1 and rep["through_image_variable"] == 59
    assert rep["unknown_columns"] == []
    db = Database(db_url)
    with db.read() as s:
        anns = s.execute(select(Annotation, Pair.seq, WorkSession.params).join(Pair, Pair.id == Annotation.pair_id)
                         .join(WorkSession, WorkSession.id == Annotation.session_id)).all()
    first = {seq: (a, params) for a, seq, params in anns if params["CASE"] == "1"}
    assert len(first) == 29
    for nn, seq in enumerate(draws[0], 1):  # BXnn_01 is the pair IV01_nn names
        if nn == 3:
            assert int(seq) not in first
            continue
        a, params = first[int(seq)]
        assert a.instruction == a_texts[nn - 1].strip() and params["RD01_01"] == "483920"
        assert a.seconds == a_times[nn]  # TIME of page nn + 1
        assert a.origin == "sosci" and a.status == "pending"
    assert first[int(draws[0][1])][0].instruction.startswith('Carry the "big"\tcup,\r\nthen')
    assert "too_short" in first[int(draws[0][3])][0].qc_flags
    assert "too_fast" in first[int(draws[0][4])][0].qc_flags
    assert not any(params["CASE"] == "2" for _, _, params in anns)
    exported = {r["annotation_id"]: r for r in export_rows(db, "s1", ("pending",))}
    third = [a for a, _, params in anns if params["CASE"] == "3"]
    assert len(third) == 30 and all("duplicate_own" in exported[a.id]["qc_flags"] for a in third)  # flagged, kept
    assert {exported[a.id]["respondent_serial"] for a, _ in first.values()} == {"483920"}  # RD01_01, exported
    assert {exported[a.id]["respondent_serial"] for a in third} == {"774411"}
    # importing again adds nothing
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["added"] == 0 and again["already_present"] == 59
    db.dispose()


def test_quoted_header_and_utf16_without_bom_and_fallback_times(study, tmp_path, capsys):
    db_url, by_seq = study
    capsys.readouterr()
    header = lab_header(items=3, pages=5)
    r = _row(9, [4, 5, 6], ["Carry the mug to the desk", "Bring the towel to the bed now", ""], [], rd="5")
    r["TIME_SUM"] = "40"
    f = _download(tmp_path / "d.csv", header, [r], encoding="utf-16-le", quote_all=True)
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["added"] == 2 and rep["empty"] == 1
    db = Database(db_url)
    with db.read() as s:
        got = s.execute(select(Pair.seq, Annotation.seconds).join(Pair, Pair.id == Annotation.pair_id)).all()
    db.dispose()
    assert sorted(got) == [(4, 20.0), (5, 20.0)]  # no TIME of their pages: TIME_SUM / texts typed


@pytest.mark.parametrize("edit, msg", [
    (lambda text: text.replace("Carry the mug", '"Carry the mug'), "d.csv:2: malformed tab-separated text"),
    (lambda text: text.replace("00004.jpg", "00099.jpg"), "d.csv:2: BX01_01 has a text but IV01_01 '"),
    (lambda text: text.replace("Carry the mug", "Carry\tthe mug"), "d.csv:2: "),
    (lambda text: text.replace("\r\n9\t", "\r\nnine\t"), "d.csv:2: CASE must be the interview number"),
])
def test_malformed_downloads_name_the_line(study, tmp_path, capsys, edit, msg):
    db_url, _ = study
    capsys.readouterr()
    header = lab_header(items=2, pages=3)
    rows = [_row(9, [4, 5], ["Carry the mug to the desk", "Bring the towel to the bed now"], [5, 5, 5])]
    f = _download(tmp_path / "d.csv", header, rows)
    f.write_bytes(edit(f.read_bytes().decode("utf-16")).encode("utf-16"))
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci"]) == 2
    err = capsys.readouterr().err
    assert msg in err, err
    db = Database(db_url)
    with db.read() as s:
        assert s.scalars(select(Annotation)).all() == []  # nothing half-imported
    db.dispose()


def test_a_missing_or_unreadable_download_or_map_is_a_one_line_error(study, tmp_path, capsys):
    db_url, _ = study
    capsys.readouterr()
    assert main(["annotate", "import", db_url, str(tmp_path / "nope.csv"), "--format", "sosci"]) == 2
    assert capsys.readouterr().err.strip() == f"ltrrie annotate: error: {tmp_path / 'nope.csv'}: file not found"
    f = _download(tmp_path / "d.csv", lab_header(items=1, pages=2), [])
    assert main(["annotate", "import", db_url, str(f), "--format", "sosci", "--map", str(tmp_path / "m.csv")]) == 2
    assert capsys.readouterr().err.strip() == f"ltrrie annotate: error: {tmp_path / 'm.csv'}: file not found"
    for raw, what in ((b"", "empty file"), (b"BX01_01,\xff\n", "not UTF-8 text")):
        (tmp_path / "m.csv").write_bytes(raw)
        assert main(["annotate", "import", db_url, str(f), "--format", "sosci", "--map", str(tmp_path / "m.csv")]) == 2
        assert capsys.readouterr().err.strip().startswith(f"ltrrie annotate: error: {tmp_path / 'm.csv'}: {what}")
