"""``ltrrie annotate import DB FILE --format sosci``: instructions collected on SoSci Survey.

The file is SoSci Survey's data download as text: tab-separated, UTF-16 with a byte-order mark (UTF-8 is read
too), one row per respondent (interview), a header row of variable names and optionally a second row of labels.

How a column maps to a pair: a question ``BXnn`` holds one text input ``BXnn_01``; ``nn`` (any number of digits)
is the pair's number in the study, i.e. the nn-th pair imported by ``ltrrie annotate init`` (1-based, in
pairs.jsonl order; ``ltrrie annotate pairs DB`` lists them with their numbers). Build the questionnaire with
question BX01 showing pair 1, BX02 pair 2, and so on. Another layout can be given with ``--map FILE``: a CSV/TSV
of ``column,pair_id`` lines (e.g. ``BX07_01,env3_t12_r4``).

The respondent is REF (the reference passed in the questionnaire link, e.g. a panel id) when present, else SERIAL
(personal code), else CASE; it is stored only as the salted hash. SoSci gives no time per text: ``seconds`` is
TIME_SUM divided by the number of texts the respondent typed. Boxes are the pairs' own (no re-selection in
SoSci). Each text takes a free slot of its pair; when the pair has none left it is still stored (not lost), with
the flag ``beyond_k``. Importing the same file again adds nothing (the key is respondent + column).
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
from annotation_site.models import Annotation, Annotator, Pair, Task
from annotation_site.security import load_keys, new_id
from annotation_site.studies import get_study, merged_config

COLUMN = re.compile(r"^BX(\d+)_01$")
MISSING = {"", "-9", "-1", "-2"}


@dataclass
class SosciReport:
    rows: int = 0
    added: int = 0
    already_present: int = 0
    empty: int = 0
    beyond_k: int = 0
    unknown_columns: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def read_table(path: Path) -> list[dict[str, str]]:
    raw = Path(path).read_bytes()
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        text = raw.decode("utf-16")
    else:
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError:
            raise InputError(path, "not UTF-16 (with a byte-order mark) nor UTF-8 text: download the data from "
                                   "SoSci Survey as a tab-separated text file") from None
    rows = list(csv.reader(io.StringIO(text), delimiter="\t"))
    if not rows:
        raise InputError(path, "empty file")
    header = [h.strip() for h in rows[0]]
    if "CASE" not in header:
        raise InputError(path, f"no CASE column in the header ({', '.join(header[:8])}...): not a SoSci Survey "
                               "data file, or not tab-separated", 1)
    body = rows[1:]
    ci = header.index("CASE")
    if body and not body[0][ci].strip().lstrip("-").isdigit():  # a second row of variable labels
        body = body[1:]
    out = []
    for r in body:
        if not any(c.strip() for c in r):
            continue
        out.append({h: (r[i] if i < len(r) else "") for i, h in enumerate(header)})
    return out


def read_map(path: Path) -> dict[str, str]:
    text = Path(path).read_text(encoding="utf-8-sig")
    dialect = "excel-tab" if "\t" in text.splitlines()[0] else "excel"
    out = {}
    for lineno, row in enumerate(csv.reader(io.StringIO(text), dialect=dialect), 1):
        if not row or not row[0].strip() or row[0].strip().lower() == "column":
            continue
        if len(row) < 2:
            raise InputError(path, "expected column,pair_id", lineno)
        out[row[0].strip()] = row[1].strip()
    return out


def import_sosci(db: Database, path, study_name: Optional[str] = None, mapping_path=None) -> SosciReport:
    path = Path(path)
    rows = read_table(path)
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
        columns = [c for c in (rows[0].keys() if rows else []) if COLUMN.match(c) or (mapping and c in mapping)]
        target: dict[str, Pair] = {}
        for c in columns:
            p = by_pair_id.get(mapping[c]) if mapping and c in mapping else (
                by_seq.get(int(COLUMN.match(c).group(1))) if COLUMN.match(c) else None)
            if p is None:
                report.unknown_columns.append(c)
            else:
                target[c] = p
        for row in rows:
            pid = next((row.get(k, "").strip() for k in ("REF", "SERIAL", "CASE") if row.get(k, "").strip()), "")
            if not pid:
                continue
            h = keys.annotator_hash("sosci", pid)
            annotator = s.scalar(select(Annotator).where(Annotator.study_id == study.id, Annotator.hash == h))
            if annotator is None:
                annotator = Annotator(study_id=study.id, hash=h, platform="sosci", platform_id=pid, created_at=now)
                s.add(annotator)
                s.flush()
            texts = {c: row.get(c, "").strip() for c in target}
            answered = [c for c, t in texts.items() if t not in MISSING]
            report.empty += len(texts) - len(answered)
            try:
                total = float(row.get("TIME_SUM", "").strip())
                seconds = round(total / len(answered), 1) if answered else None
            except ValueError:
                seconds = None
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
                flags = set(qc.local_flags(text, seconds, cfg["qc"]))
                task = s.scalar(select(Task).where(Task.pair_id == pair.id, Task.state == "open")
                                .order_by(Task.slot).limit(1))
                if task is None:
                    flags.add("beyond_k")
                    report.beyond_k += 1
                ann_id = new_id()
                t, r = pair.data["target"], pair.data["receptacle"]
                s.add(Annotation(
                    id=ann_id, study_id=study.id, pair_id=pair.id, task_id=task.id if task else None, lease_id=None,
                    annotator_id=annotator.id, session_id=None, submission_key=key, instruction=text,
                    norm_hash=qc.norm_hash(text), target_bbox=t["bbox"], receptacle_bbox=r["bbox"],
                    target_instance_id=t.get("instance_id"), receptacle_instance_id=r.get("instance_id"),
                    target_class=t.get("class"), receptacle_class=r.get("class"), seconds=seconds,
                    status="pending", qc_flags=[f for f in qc.ANNOTATION_FLAGS if f in flags], is_gold=pair.is_gold, origin="sosci", created_at=now))
                if task is not None:
                    task.state, task.lease_id, task.lease_expires_at = "done", None, None
                s.flush()
                report.added += 1
    return report
