"""SoSci Survey, as the DM2RM lab ran it: ``ltrrie annotate sosci-kit`` (what the questionnaire needs) and
``ltrrie annotate import DB FILE --format sosci`` (its data download).

The lab's questionnaires had 30 items; each respondent saw 30 pairs drawn at random, item nn showing the
concatenated image named by the internal variable ``IV01_nn`` and asking for the text ``BXnn_01``; ``RD01_01`` held
the respondent's serial. Their data download header (quoted in their create_database_json.py) is
``CASE SERIAL REF QUESTNNR MODE STARTED BX01_01 BX30_01 ... BX02_01 IV01_01 ... IV01_30 OT01_01 OT02_01 OT06 RD01_01
TIME001 ... TIME035 TIME_SUM MAILSENT LASTDATA FINISHED Q_VIEWER LASTPAGE MAXPAGE MISSING MISSREL TIME_RSI``.

The kit (``DIR``): ``images/NNNNN.jpg``, one per pair of the study (the target image with its box in red on the
left, the receptacle image with its box in green on the right; NNNNN = the pair's number, ``ltrrie annotate pairs``),
``pool.txt`` (the file names, one a line: the codes of the random generator that draws the pairs),
``pairs.tsv`` (file, number, pair id, classes) and ``questionnaire.md`` (the questions, pages and PHP to set up).

The import reads the download as text: tab-separated, UTF-16 with a byte-order mark (UTF-16 without one, and UTF-8,
are read too), CRLF or LF, fields optionally in double quotes (a quoted field may hold tabs, newlines and doubled
quotes), a header row of variable names and optionally a second row of labels. An item ``BXnn_01`` maps to a pair
through ``IV01_nn`` (the stem of the file name it holds is the pair's number) when the file has that column, else
(as for a questionnaire whose question BXnn always shows pair nn) nn is the pair's number; ``--map FILE`` (lines
``column,pair_id``) overrides both. A row whose ``FINISHED`` is not 1 is not imported (counted, its CASE listed).
``RD01_01`` is kept with the interview (the annotations' session, ``params``). The respondent is REF when present,
else SERIAL, else CASE (stored only as the salted hash). Time per text: ``TIMEnnn`` of the item's page (page
``first_item_page + nn - 1``: the kit puts item nn on page nn + 1), else TIME_SUM divided by the texts typed. The
site's QC flags the texts (too fast, too short, not English here; repeats and duplicates when the study's QC is
computed); nothing is dropped for them. Each text takes a free slot of its pair; when none is left it is still
stored, flagged ``beyond_k``. Importing the same file again adds nothing (the key is respondent + column). A malformed
file is an error naming the file and line.
"""
from __future__ import annotations

import csv
import io
import re
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

from sqlalchemy import select

from ltrrie.core.errors import InputError

from annotation_site import qc
from annotation_site.db import Database
from annotation_site.models import Annotation, Annotator, Pair, Task, WorkSession
from annotation_site.security import load_keys, new_id
from annotation_site.studies import get_study, image_path, merged_config

COLUMN = re.compile(r"^BX(\d+)_01$")
MISSING = {"", "-9", "-1", "-2"}
ITEMS = 30
FIRST_ITEM_PAGE = 2
RED, GREEN = (230, 25, 25), (25, 200, 40)


@dataclass
class SosciReport:
    rows: int = 0
    added: int = 0
    already_present: int = 0
    empty: int = 0
    beyond_k: int = 0
    unfinished: int = 0
    unfinished_cases: list[str] = field(default_factory=list)
    through_image_variable: int = 0
    unknown_columns: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class Row:
    line: int
    values: dict[str, str]


def _decode(path: Path, raw: bytes) -> str:
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return raw.decode("utf-16")
    if len(raw) >= 4 and raw[1:4:2] == b"\x00\x00" and raw[0:4:2] != b"\x00\x00":
        enc = "utf-16-le"
    elif len(raw) >= 4 and raw[0:4:2] == b"\x00\x00" and raw[1:4:2] != b"\x00\x00":
        enc = "utf-16-be"
    else:
        enc = "utf-8-sig"
    try:
        return raw.decode(enc)
    except UnicodeDecodeError:
        raise InputError(path, "not UTF-16 nor UTF-8 text: download the data from SoSci Survey as a tab-separated "
                               "text file") from None


_DATA_LIKE = re.compile(r"^-?\d+(\.\d+)?$|^\d{4}-\d\d-\d\d")


def _is_label_row(header: list[str], rec: list[str]) -> bool:
    """SoSci's optional second row (variable labels): no number in CASE, and no number or date where a data row
    has one (STARTED, FINISHED, TIME_SUM, LASTPAGE, MAXPAGE); a data row with a bad CASE is not one."""
    def cell(name):
        i = header.index(name) if name in header else None
        return rec[i].strip() if i is not None and i < len(rec) else ""

    if cell("CASE").lstrip("-").isdigit():
        return False
    return not any(_DATA_LIKE.match(cell(n)) for n in ("STARTED", "FINISHED", "TIME_SUM", "LASTPAGE", "MAXPAGE"))


def _read_bytes(path) -> bytes:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    return path.read_bytes()


def read_rows(path: Path) -> tuple[list[str], list[Row]]:
    """(header, data rows with their first line numbers); a second row of labels is skipped."""
    text = _decode(path, _read_bytes(path))
    reader = csv.reader(io.StringIO(text, newline=""), delimiter="\t", quotechar='"', strict=True)
    records: list[tuple[int, list[str]]] = []
    start = 1
    try:
        for rec in reader:
            records.append((start, rec))
            start = reader.line_num + 1
    except csv.Error as e:
        raise InputError(path, f"malformed tab-separated text ({e}): an unclosed quote?", start) from None
    if not records:
        raise InputError(path, "empty file")
    header = [h.strip() for h in records[0][1]]
    if "CASE" not in header:
        raise InputError(path, f"no CASE column in the header ({', '.join(header[:8])}...): not a SoSci Survey "
                               "data file, or not tab-separated", 1)
    dup = sorted({h for h in header if h and header.count(h) > 1})
    if dup:
        raise InputError(path, f"column(s) {dup} appear twice in the header", 1)
    body = records[1:]
    ci = header.index("CASE")
    if body and _is_label_row(header, body[0][1]):
        body = body[1:]  # a second row of variable labels
    rows = []
    for line, rec in body:
        if not any(c.strip() for c in rec):
            continue
        if len(rec) > len(header) and any(c.strip() for c in rec[len(header):]):
            raise InputError(path, f"{len(rec)} fields but the header has {len(header)}: a tab inside an unquoted "
                                   "text, or a truncated header", line)
        case = rec[ci].strip() if ci < len(rec) else ""
        if not case.lstrip("-").isdigit():
            raise InputError(path, f"CASE must be the interview number, got {case!r}", line)
        rows.append(Row(line, {h: (rec[i] if i < len(rec) else "") for i, h in enumerate(header)}))
    return header, rows


def read_map(path: Path) -> dict[str, str]:
    path = Path(path)
    try:
        text = _read_bytes(path).decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(path, "not UTF-8 text: expected column,pair_id lines") from None
    if not text.strip():
        raise InputError(path, "empty file: expected column,pair_id lines")
    dialect = "excel-tab" if "\t" in text.splitlines()[0] else "excel"
    out = {}
    for lineno, row in enumerate(csv.reader(io.StringIO(text), dialect=dialect), 1):
        if not row or not row[0].strip() or row[0].strip().lower() == "column":
            continue
        if len(row) < 2:
            raise InputError(path, "expected column,pair_id", lineno)
        out[row[0].strip()] = row[1].strip()
    return out


def image_number(value: str) -> Optional[int]:
    """The pair number an IV01_nn value names: the stem of its file name (``.../00042.jpg`` -> 42)."""
    stem = value.strip().replace("\\", "/").split("/")[-1].split(".")[0]
    return int(stem) if stem.isdigit() else None


def _seconds(values: dict, nn: Optional[int], first_item_page: int, answered: int) -> Optional[float]:
    """TIMEnnn of item nn's page, else TIME_SUM / texts typed."""
    page = values.get(f"TIME{first_item_page + nn - 1:03d}", "").strip() if nn is not None else ""
    try:
        if page not in MISSING:
            return float(page)
    except ValueError:
        pass
    try:
        total = float(values.get("TIME_SUM", "").strip())
        return round(total / answered, 1) if answered else None
    except ValueError:
        return None


def import_sosci(db: Database, path, study_name: Optional[str] = None, mapping_path=None,
                 first_item_page: int = FIRST_ITEM_PAGE) -> SosciReport:
    path = Path(path)
    header, rows = read_rows(path)
    mapping = read_map(Path(mapping_path)) if mapping_path else None
    report = SosciReport(rows=len(rows))
    now = time.time()
    with db.write() as s:
        keys = load_keys(s)
        study = get_study(s, study_name)
        cfg = merged_config(study.config)
        pairs = s.scalars(select(Pair).where(Pair.study_id == study.id)).all()
        by_seq = {p.seq: p for p in pairs}
        by_pair_id = {p.pair_id: p for p in pairs}
        columns = [c for c in header if COLUMN.match(c) or (mapping and c in mapping)]
        fixed: dict[str, Pair] = {}  # column -> pair, where no image variable decides
        via_image: dict[str, str] = {}  # column -> its IV01_nn column
        for c in columns:
            m = COLUMN.match(c)
            if mapping and c in mapping:
                p = by_pair_id.get(mapping[c])
            elif m and f"IV01_{m.group(1)}" in header:
                via_image[c] = f"IV01_{m.group(1)}"
                continue
            else:
                p = by_seq.get(int(m.group(1))) if m else None
            if p is None:
                report.unknown_columns.append(c)
            else:
                fixed[c] = p
        for row in rows:
            v = row.values
            finished = v.get("FINISHED", "1").strip()
            if finished != "1":
                report.unfinished += 1
                report.unfinished_cases.append(v.get("CASE", "").strip())
                continue
            pid = next((v.get(k, "").strip() for k in ("REF", "SERIAL", "CASE") if v.get(k, "").strip()), "")
            texts = {c: v.get(c, "").strip() for c in [*fixed, *via_image]}
            answered = [c for c, t in texts.items() if t not in MISSING]
            report.empty += len(texts) - len(answered)
            target: dict[str, Pair] = {}
            for c in answered:
                if c in fixed:
                    target[c] = fixed[c]
                    continue
                value = v.get(via_image[c], "").strip()
                num = image_number(value) if value not in MISSING else None
                if num is None or num not in by_seq:
                    what = f"{value!r} names no pair of the study" if value not in MISSING else "is empty"
                    raise InputError(path, f"{c} has a text but {via_image[c]} {what}: which pair the respondent "
                                     "saw is unknown (images are named by `ltrrie annotate sosci-kit` as "
                                     "NNNNN.jpg, the pair's number)", row.line)
                target[c] = by_seq[num]
                report.through_image_variable += 1
            h = keys.annotator_hash("sosci", pid)
            annotator = s.scalar(select(Annotator).where(Annotator.study_id == study.id, Annotator.hash == h))
            if annotator is None:
                annotator = Annotator(study_id=study.id, hash=h, platform="sosci", platform_id=pid, created_at=now)
                s.add(annotator)
                s.flush()
            interview = f"sosci:{v.get('CASE', '').strip()}"
            session = s.scalar(select(WorkSession).where(WorkSession.annotator_id == annotator.id,
                                                         WorkSession.platform_session == interview))
            if session is None:
                params = {k: v[k].strip() for k in ("CASE", "QUESTNNR", "STARTED", "LASTDATA", "RD01_01", "TIME_RSI")
                          if k in v}
                session = WorkSession(id=new_id(), study_id=study.id, annotator_id=annotator.id,
                                      platform_session=interview, params=params, created_at=now, completed_at=now)
                s.add(session)
                s.flush()
            for c in answered:
                key = f"sosci:{pid}:{c}"
                pair = target[c]
                if s.scalar(select(Annotation.id).where(Annotation.annotator_id == annotator.id,
                                                        Annotation.submission_key == key)):
                    report.already_present += 1
                    continue
                if s.scalar(select(Annotation.id).where(Annotation.annotator_id == annotator.id,
                                                        Annotation.pair_id == pair.id)):
                    report.already_present += 1  # one annotator annotates a pair once
                    continue
                text = texts[c]
                nn = int(COLUMN.match(c).group(1)) if COLUMN.match(c) else None
                seconds = _seconds(v, nn, first_item_page, len(answered))
                flags = set(qc.local_flags(text, seconds, cfg["qc"]))
                task = s.scalar(select(Task).where(Task.pair_id == pair.id, Task.state == "open")
                                .order_by(Task.slot).limit(1))
                if task is None:
                    flags.add("beyond_k")
                    report.beyond_k += 1
                t, r = pair.data["target"], pair.data["receptacle"]
                s.add(Annotation(
                    id=new_id(), study_id=study.id, pair_id=pair.id, task_id=task.id if task else None, lease_id=None,
                    annotator_id=annotator.id, session_id=session.id, submission_key=key, instruction=text,
                    norm_hash=qc.norm_hash(text), target_bbox=t["bbox"], receptacle_bbox=r["bbox"],
                    target_instance_id=t.get("instance_id"), receptacle_instance_id=r.get("instance_id"),
                    target_class=t.get("class"), receptacle_class=r.get("class"), seconds=seconds,
                    status="pending", qc_flags=[f for f in qc.ANNOTATION_FLAGS if f in flags], is_gold=pair.is_gold,
                    origin="sosci", created_at=now))
                if task is not None:
                    task.state, task.lease_id, task.lease_expires_at = "done", None, None
                s.flush()
                report.added += 1
    return report


# ---------------------------------------------------------------------------------------------------------------
# the kit


def kit_image_name(seq: int) -> str:
    return f"{seq:05d}.jpg"


def pair_image(left: Path, left_box, right: Path, right_box, height: Optional[int] = None):
    """The interface's picture of a pair: the target image with its box in red on the left, the receptacle image
    with its box in green on the right, at the same height, side by side."""
    from PIL import Image, ImageDraw

    with Image.open(left) as a, Image.open(right) as b:
        a, b = a.convert("RGB"), b.convert("RGB")
    h = height or max(a.height, b.height)
    gap = max(4, h // 60)
    width = max(2, round(h / 120))
    parts = []
    for img, box, colour in ((a, left_box, RED), (b, right_box, GREEN)):
        k = h / img.height
        img = img.resize((max(1, round(img.width * k)), h), Image.BICUBIC) if k != 1 else img.copy()
        x0, y0, x1, y1 = (float(c) * k for c in box)
        ImageDraw.Draw(img).rectangle([x0, y0, x1 - 1, y1 - 1], outline=colour, width=width)
        parts.append(img)
    out = Image.new("RGB", (parts[0].width + gap + parts[1].width, h), "white")
    out.paste(parts[0], (0, 0))
    out.paste(parts[1], (parts[0].width + gap, 0))
    return out


QUESTIONNAIRE = """\
# SoSci Survey questionnaire for these {n} pairs ({items} items per respondent)

As the DM2RM lab ran it: each respondent sees {items} pairs drawn at random from the pool, one per page, and types a
carry instruction for each ("carry the object in the red box to the furniture in the green box").

1. Images and media files: upload every file of `images/` ({n} files).
2. List of questions:
   - a random generator `RG01`: codes = the lines of `pool.txt` (one image file name each), "number of slips per
     interview" = {items}, drawn without putting back (balanced over the respondents);
   - internal variables `IV01` with {items} items (`IV01_01` ... `IV01_{last}`): the file shown as item nn;
   - internal variables `RD01` with one item (`RD01_01`): the respondent's serial (e.g. the code they report to
     the crowd platform);
   - {items} text inputs `BX01` ... `BX{last}` (one field each: `BX01_01` ...): the instructions;
   - optional: your questions on the last page (the lab had `OT01`, `OT02`, `OT06`).
3. Pages: page 1 = the task's explanation, `RG01` and PHP code that stores the drawn file names and a serial:

       for ($i = 1; $i <= {items}; $i++) {{
           put(sprintf('IV01_%02d', $i), value(sprintf('RG01x%02d', $i), 'label'));
       }}
       put('RD01_01', random(100000, 999999));

   (check the variable names of your random generator's drawn slips in SoSci's variable overview); pages 2 ...
   {last_page} = item nn on page nn + 1, with PHP that shows the image, then the question:

       html('<img src="' . value('IV01_nn') . '" style="max-width:100%">');
       question('BXnn');

   then a last page. `ltrrie annotate import DB FILE --format sosci` reads the time of item nn from TIME(nn + 1)
   (`--first-item-page 2`, the default; give another number for another layout).
4. Collect, then download the data as "tab-separated text, Unicode (UTF-16)" and import it:
   `ltrrie annotate import DB data.csv --format sosci`. Unfinished interviews are not imported; `BXnn_01` is
   attributed to the pair `IV01_nn` names (the number in the file name = the pair's number, `pairs.tsv`).
"""


def make_kit(db: Database, out, items: int = ITEMS, study_name: Optional[str] = None) -> dict:
    """Write the SoSci kit for the study's pairs (gold pairs left out) into ``out``; returns a small report."""
    from ltrrie.core.io import atomic_write_text

    if not 1 <= items <= 99:
        raise InputError("--items", f"items per questionnaire must be 1..99 (SoSci ids BX01..BX99), got {items}")
    out = Path(out)
    with db.read() as s:
        study = get_study(s, study_name)
        pairs = s.scalars(select(Pair).where(Pair.study_id == study.id, Pair.is_gold.is_(False))
                          .order_by(Pair.seq)).all()
        pairs = [(p.seq, p.pair_id, p.env_id, p.image_root, getattr(p, "images_root", None), p.data) for p in pairs]
    if not pairs:
        raise InputError("DB", "the study has no pairs: run `ltrrie annotate init DB --pairs BUILD/pairs.jsonl` first")
    if len(pairs) < items:
        raise InputError("--items", f"{items} items per respondent but the study has {len(pairs)} pairs")
    (out / "images").mkdir(parents=True, exist_ok=True)
    names, rows = [], ["file\tpair_number\tpair_id\tenv_id\ttarget_class\treceptacle_class"]
    for seq, pair_id, env_id, root, images_root, data in pairs:
        sides = []
        for side in ("target", "receptacle"):
            p = image_path(root, data[side]["image"], images_root)
            if p is None or not p.exists():
                raise InputError(Path(root) / data[side]["image"], f"the {side} image of pair {pair_id} is missing")
            sides.append((p, data[side]["bbox"]))
        name = kit_image_name(seq)
        img = pair_image(sides[0][0], sides[0][1], sides[1][0], sides[1][1])
        tmp = out / "images" / f".{name}.tmp"
        img.save(tmp, "JPEG", quality=92)
        tmp.replace(out / "images" / name)
        names.append(name)
        rows.append(f"{name}\t{seq}\t{pair_id}\t{env_id}\t{data['target'].get('class') or ''}\t"
                    f"{data['receptacle'].get('class') or ''}")
    atomic_write_text(out / "pool.txt", "".join(n + "\n" for n in names))
    atomic_write_text(out / "pairs.tsv", "".join(r + "\n" for r in rows))
    atomic_write_text(out / "questionnaire.md", QUESTIONNAIRE.format(n=len(names), items=items, last=f"{items:02d}",
                                                                    last_page=items + 1))
    return {"pairs": len(names), "items": items, "out": str(out), "images": f"{out / 'images'}",
            "pool": str(out / "pool.txt")}
