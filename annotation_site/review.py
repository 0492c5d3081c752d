"""What the study owner sees: progress, per-annotator figures, QC flags over the whole study, recent annotations.
Shared by the admin page, its JSON API and ``ltrrie annotate export``."""
from __future__ import annotations

import threading
import time
from typing import Optional

from sqlalchemy import func, select

from annotation_site import qc
from annotation_site.images import image_urls
from annotation_site.models import Annotation, Annotator, Pair, Study, Task, WorkSession
from annotation_site.studies import lease_max_seconds, merged_config, study_counts

_cache: dict[int, tuple[tuple, qc.StudyQC]] = {}
_cache_lock = threading.Lock()


def study_qc(s, study: Study) -> qc.StudyQC:
    """Flags of every annotation and annotator of the study (recomputed when annotations were added)."""
    stamp = tuple(s.execute(select(func.count(), func.max(Annotation.created_at))
                            .where(Annotation.study_id == study.id)).one()) + (repr(study.config.get("qc")),)
    with _cache_lock:
        hit = _cache.get(study.id)
        if hit and hit[0] == stamp:
            return hit[1]
    rows = s.execute(select(Annotation.id, Annotation.annotator_id, Annotation.instruction, Annotation.seconds,
                            Annotation.qc_flags).where(Annotation.study_id == study.id)).all()
    items = [qc.Item(r.id, r.annotator_id, r.instruction, r.seconds, tuple(r.qc_flags or ())) for r in rows]
    result = qc.compute(items, merged_config(study.config)["qc"])
    with _cache_lock:
        _cache[study.id] = (stamp, result)
    return result


def overview(s, study: Study, now: Optional[float] = None) -> dict:
    now = time.time() if now is None else now
    counts = study_counts(s, study.id)
    expired = s.scalar(select(func.count()).select_from(Task).where(
        Task.study_id == study.id, Task.state == "leased", Task.lease_expires_at < now)) or 0
    counts["tasks"]["leased_expired"] = expired
    by_status = dict(s.execute(select(Annotation.status, func.count()).where(
        Annotation.study_id == study.id, Annotation.is_gold.is_(False)).group_by(Annotation.status)).all())
    total_slots = counts["pairs"] * study.per_pair
    cfg = merged_config(study.config)
    return {
        "study": study.name,
        "per_pair": study.per_pair,
        **counts,
        "annotations": {k: by_status.get(k, 0) for k in ("pending", "accepted", "rejected")},
        "gold_annotations": s.scalar(select(func.count()).select_from(Annotation).where(
            Annotation.study_id == study.id, Annotation.is_gold.is_(True))) or 0,
        "annotators": s.scalar(select(func.count()).select_from(Annotator).where(Annotator.study_id == study.id)) or 0,
        "sessions": s.scalar(select(func.count()).select_from(WorkSession).where(WorkSession.study_id == study.id)) or 0,
        "sessions_completed": s.scalar(select(func.count()).select_from(WorkSession).where(
            WorkSession.study_id == study.id, WorkSession.completed_at.is_not(None))) or 0,
        "progress": (counts["tasks"]["done"] / total_slots) if total_slots else 0.0,
        "settings": {**{k: cfg[k] for k in ("lease_seconds", "tasks_per_session", "entry", "gold_every",
                                            "completion_code", "completion_url")},
                     "lease_max_seconds": lease_max_seconds(cfg)},
        "qc_settings": cfg["qc"],
    }


def annotators(s, study: Study, result: Optional[qc.StudyQC] = None) -> list[dict]:
    result = result or study_qc(s, study)
    status_rows = s.execute(select(Annotation.annotator_id, Annotation.status, func.count())
                            .where(Annotation.study_id == study.id)
                            .group_by(Annotation.annotator_id, Annotation.status)).all()
    by = {}
    for aid, status, n in status_rows:
        by.setdefault(aid, {})[status] = n
    out = []
    for a in s.scalars(select(Annotator).where(Annotator.study_id == study.id).order_by(Annotator.id)):
        st = result.annotator_stats.get(a.id, {})
        counts = by.get(a.id, {})
        out.append({
            "annotator": a.hash, "platform": a.platform, "platform_id": a.platform_id, "review": a.review,
            "annotations": sum(counts.values()), **{k: counts.get(k, 0) for k in ("pending", "accepted", "rejected")},
            "median_seconds": st.get("median_seconds"), "repeat_share": st.get("repeat_share", 0.0),
            "fast_share": st.get("fast_share", 0.0), "qc_flags": result.annotator_flags.get(a.id, []),
        })
    return out


def annotation_rows(s, study: Study, limit: int = 20, offset: int = 0, status: Optional[str] = None,
                    result: Optional[qc.StudyQC] = None, for_admin_page: bool = False) -> list[dict]:
    """Annotations, newest first. ``for_admin_page`` adds what the page shows beside the export's fields: the
    platform id, gold, how each box was chosen, and thumbnails with the shown and the chosen box."""
    result = result or study_qc(s, study)
    q = (select(Annotation, Pair, Annotator).join(Pair, Pair.id == Annotation.pair_id)
         .join(Annotator, Annotator.id == Annotation.annotator_id).where(Annotation.study_id == study.id))
    if status:
        q = q.where(Annotation.status == status)
    q = q.order_by(Annotation.created_at.desc(), Annotation.id).offset(offset).limit(limit)
    q = q.add_columns(WorkSession.params).outerjoin(WorkSession, WorkSession.id == Annotation.session_id)
    rows = []
    for a, p, who, params in s.execute(q).all():
        d = annotation_dict(a, p, who.hash, study, result, params)
        if for_admin_page:
            d.update(is_gold=a.is_gold, platform_id=who.platform_id, target_choice=a.target_choice,
                     receptacle_choice=a.receptacle_choice)
            for side in ("target", "receptacle"):
                src = p.data[side]
                d[side] = {"url": image_urls(p, side, 320)[0], "width": src["width"], "height": src["height"],
                           "shown": src["bbox"], "chosen": d[f"{side}_bbox"]}
        rows.append(d)
    return rows


RESPONDENT_SERIAL = "RD01_01"  # the SoSci variable an imported interview keeps in its session's params


def respondent_serial(params: Optional[dict]) -> Optional[str]:
    """The SoSci respondent's serial of an imported interview's session (``RD01_01``), None if empty. Only SoSci
    imports set it (a site session's params come from the platform's URL or the API client)."""
    value = str((params or {}).get(RESPONDENT_SERIAL) or "").strip()
    return value or None


def annotation_dict(a: Annotation, p: Pair, annotator_hash: str, study: Study, result: qc.StudyQC,
                    session_params: Optional[dict] = None) -> dict:
    """One annotation as exported: ltrrie.core.records.Annotation field names, plus the export's own short names.
    ``session_params``: its session's, for ``respondent_serial``."""
    from datetime import datetime, timezone

    flags = result.annotation_flags.get(a.id, list(a.qc_flags or []))
    return {
        "annotation_id": a.id,
        "pair_id": p.pair_id,
        "env_id": p.env_id,
        "study": study.name,
        "instruction": a.instruction,
        "annotator": annotator_hash,
        "annotator_hash": annotator_hash,
        "status": a.status,
        "target_bbox": a.target_bbox,
        "receptacle_bbox": a.receptacle_bbox,
        "target_instance_id": a.target_instance_id,
        "receptacle_instance_id": a.receptacle_instance_id,
        "target_class": a.target_class,
        "receptacle_class": a.receptacle_class,
        "target_reselected": a.target_choice != "original",
        "receptacle_reselected": a.receptacle_choice != "original",
        "reselected": a.target_choice != "original" or a.receptacle_choice != "original",
        "seconds": a.seconds,
        "time_on_task_s": a.seconds,
        "qc_flags": flags,
        "created_at": datetime.fromtimestamp(a.created_at, timezone.utc).isoformat(timespec="seconds"),
        "origin": a.origin,
        "respondent_serial": respondent_serial(session_params) if a.origin == "sosci" else None,
    }
