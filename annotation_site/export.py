"""``ltrrie annotate export``: one annotation a line (accepted ones by default), gold tasks left out; a SoSci
import's ``respondent_serial`` (``RD01_01``) comes from its interview's session."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable, Optional

from sqlalchemy import func, select

from ltrrie.core.io import atomic_write_text

from annotation_site.db import Database
from annotation_site.models import Annotation, Annotator, Pair, Study, WorkSession
from annotation_site.review import annotation_dict, study_qc
from annotation_site.studies import get_study

EXPORT_STATUSES = ("accepted", "pending", "rejected")


def export_rows(db: Database, study_name: Optional[str] = None, statuses: Iterable[str] = ("accepted",),
                include_gold: bool = False) -> list[dict]:
    statuses = tuple(statuses)
    with db.read() as s:
        studies = [get_study(s, study_name)] if study_name else s.scalars(select(Study).order_by(Study.id)).all()
        rows = []
        for study in studies:
            result = study_qc(s, study)
            q = (select(Annotation, Pair, Annotator.hash, WorkSession.params).join(Pair, Pair.id == Annotation.pair_id)
                 .join(Annotator, Annotator.id == Annotation.annotator_id)
                 .outerjoin(WorkSession, WorkSession.id == Annotation.session_id)
                 .where(Annotation.study_id == study.id, Annotation.status.in_(statuses))
                 .order_by(Annotation.created_at, Annotation.id))
            if not include_gold:
                q = q.where(Annotation.is_gold.is_(False))
            rows.extend(annotation_dict(a, p, h, study, result, params) for a, p, h, params in s.execute(q).all())
    return rows


def pending_count(db: Database, study_name: Optional[str] = None, include_gold: bool = False) -> int:
    """Annotations still pending review, of one study or all, gold ones only with ``include_gold`` (as
    :func:`export_rows` would write them; the admin page counts gold apart)."""
    with db.read() as s:
        q = select(func.count()).select_from(Annotation).where(Annotation.status == "pending")
        if study_name:
            q = q.where(Annotation.study_id == get_study(s, study_name).id)
        if not include_gold:
            q = q.where(Annotation.is_gold.is_(False))
        return s.scalar(q) or 0


def export_jsonl(db: Database, out, study_name: Optional[str] = None, statuses: Iterable[str] = ("accepted",),
                 include_gold: bool = False) -> int:
    rows = export_rows(db, study_name, statuses, include_gold)
    atomic_write_text(Path(out), "".join(json.dumps(r, ensure_ascii=False, separators=(",", ":")) + "\n" for r in rows))
    return len(rows)
