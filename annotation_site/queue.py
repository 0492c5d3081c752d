"""The task queue: entering a study, claiming a task (a lease), submitting it, reviewing annotations.

Every function here is one transaction. A claim on SQLite runs under BEGIN IMMEDIATE (the write lock is taken
before anything is read, so two claims never see the same free slot); on PostgreSQL the annotator's row is locked
first (one claim per annotator at a time) and the slot is taken with ``FOR UPDATE SKIP LOCKED`` (concurrent claims
take different slots without waiting on each other). A slot is free when it is open or its lease has expired;
expired leases are noticed when a claim looks, so leases that were open when a server died are handed out again
as soon as they expire, without any cleanup job.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Optional

from sqlalchemy import exists, func, select, update
from sqlalchemy.exc import IntegrityError

from . import qc
from .db import Database
from .models import Annotation, Annotator, Invite, Lease, Pair, Study, Task, WorkSession
from .security import Keys, new_id, sha256_hex
from .studies import merged_config

PLATFORMS = ("prolific", "mturk", "invite", "sosci", "api")


class QueueError(Exception):
    """A refusal with an HTTP status, a short code and a message for the user."""

    def __init__(self, status: int, code: str, detail: str, **extra: Any):
        super().__init__(detail)
        self.status, self.code, self.detail, self.extra = status, code, detail, extra


@dataclass
class Entry:
    session_id: str
    annotator_id: int
    annotator_hash: str
    study_id: int
    created: bool


@dataclass
class ClaimResult:
    lease: Optional[Lease]
    pair: Optional[Pair]
    completed: int
    quota: int
    done: bool
    reason: Optional[str]  # quota | no_tasks when done


def _locking(db: Database):
    return {} if db.is_sqlite else {"with_for_update": True}


# -- entering --------------------------------------------------------------------------------------------------
def enter(db: Database, keys: Keys, study: Study, platform: str, platform_id: str, platform_session: str = "",
          params: Optional[dict] = None, invite_token: Optional[str] = None) -> Entry:
    """Find or create the annotator and their session for this visit."""
    cfg = merged_config(study.config)
    if platform not in PLATFORMS:
        raise QueueError(400, "bad_platform", f"unknown platform {platform!r}")
    if platform == "invite":
        if not invite_token:
            raise QueueError(400, "missing_invite", "this entry link needs an invite token")
    elif cfg["entry"] == "invite":
        raise QueueError(403, "invite_only", "this study is open by invite link only")
    for name, value in (("worker id", platform_id), ("session id", platform_session), ("invite", invite_token or "")):
        if not isinstance(value, str) or len(value) > 200 or any(ord(c) < 32 or ord(c) == 127 for c in value):
            raise QueueError(400, "bad_id", f"{name} must be at most 200 printable characters")
    if platform != "invite" and not platform_id.strip():
        raise QueueError(400, "missing_id", "the entry link carries no worker id")
    now = time.time()

    def tx(s) -> Entry:
        if platform == "invite":
            inv = s.scalar(select(Invite).where(Invite.token_hash == sha256_hex(invite_token),
                                                Invite.study_id == study.id))
            if inv is None:
                raise QueueError(403, "bad_invite", "this invite link is not valid for this study")
            pid = f"invite-{inv.id}"
        else:
            pid = platform_id
        h = keys.annotator_hash(platform, pid)
        ann = s.scalar(select(Annotator).where(Annotator.study_id == study.id, Annotator.hash == h))
        created = False
        if ann is None:
            ann = Annotator(study_id=study.id, hash=h, platform=platform, platform_id=pid, created_at=now)
            s.add(ann)
            s.flush()
            created = True
        ws = s.scalar(select(WorkSession).where(WorkSession.annotator_id == ann.id,
                                                WorkSession.platform_session == platform_session))
        if ws is None:
            ws = WorkSession(id=new_id(), study_id=study.id, annotator_id=ann.id, platform_session=platform_session,
                             params=params or {}, created_at=now)
            s.add(ws)
        return Entry(ws.id, ann.id, h, study.id, created)

    try:
        return db.run(tx)
    except IntegrityError:  # the same worker entering twice at once: the other request created the rows
        return db.run(tx)


# -- claiming --------------------------------------------------------------------------------------------------
def claim(db: Database, study: Study, session_id: str, annotator_id: int, now: Optional[float] = None) -> ClaimResult:
    """The annotator's current task, or a new one, or done (quota reached or nothing left for them)."""
    try:
        return _claim(db, study, session_id, annotator_id, now)
    except IntegrityError:  # two sessions of one annotator raced for one pair (PostgreSQL); the loser retries
        return _claim(db, study, session_id, annotator_id, now)


def _claim(db: Database, study: Study, session_id: str, annotator_id: int, now: Optional[float]) -> ClaimResult:
    cfg = merged_config(study.config)
    lease_s = float(cfg["lease_seconds"])
    quota = int(cfg["tasks_per_session"])
    pg = not db.is_sqlite
    return db.run(lambda s: _claim_tx(s, db, study, session_id, annotator_id, now, lease_s, quota, cfg, pg))


def _claim_tx(s, db, study, session_id, annotator_id, now, lease_s, quota, cfg, pg) -> ClaimResult:
    now = time.time() if now is None else now
    if pg:
        s.execute(select(Annotator.id).where(Annotator.id == annotator_id).with_for_update())
    for lease in s.scalars(select(Lease).where(Lease.session_id == session_id, Lease.state == "active")).all():
        if lease.task_id is not None:
            task = s.get(Task, lease.task_id, **_locking(db))
            if not (task.state == "leased" and task.lease_id == lease.id):
                lease.state = "expired"  # its slot went to someone else after it expired
                continue
            if task.lease_expires_at < now:
                task.lease_expires_at = now + lease_s
                lease.expires_at = now + lease_s
        elif lease.expires_at < now:
            lease.expires_at = now + lease_s
        return ClaimResult(lease, s.get(Pair, lease.pair_id), _completed(s, session_id), quota, False, None)

    completed = _completed(s, session_id)
    if completed >= quota:
        return _done(s, session_id, completed, quota, "quota", now)
    gold = _gold_due(s, cfg, study, session_id, annotator_id)
    if gold is not None:
        lease = Lease(id=new_id(), study_id=study.id, pair_id=gold, task_id=None, annotator_id=annotator_id,
                      session_id=session_id, state="active", created_at=now, expires_at=now + lease_s)
        s.add(lease)
        return ClaimResult(lease, s.get(Pair, gold), completed, quota, False, None)

    not_seen = ~exists().where(Lease.pair_id == Task.pair_id, Lease.annotator_id == annotator_id)
    picked = None
    for cond, order in ((Task.state == "leased") & (Task.lease_expires_at < now), (Task.lease_expires_at,)), \
                       ((Task.state == "open"), (Task.slot, Task.order_key)):
        q = select(Task.id, Task.pair_id, Task.lease_id).where(Task.study_id == study.id, cond, not_seen) \
            .order_by(*order).limit(1)
        if pg:
            q = q.with_for_update(skip_locked=True, of=Task)
        picked = s.execute(q).first()
        if picked is not None:
            break
    if picked is None:
        return _done(s, session_id, completed, quota, "no_tasks", now)
    task_id, pair_pk, old_lease = picked
    lease = Lease(id=new_id(), study_id=study.id, pair_id=pair_pk, task_id=task_id, annotator_id=annotator_id,
                  session_id=session_id, state="active", created_at=now, expires_at=now + lease_s)
    s.add(lease)
    if old_lease:
        s.execute(update(Lease).where(Lease.id == old_lease, Lease.state == "active").values(state="expired"))
    s.execute(update(Task).where(Task.id == task_id).values(state="leased", lease_id=lease.id,
                                                             lease_expires_at=now + lease_s))
    s.flush()
    return ClaimResult(lease, s.get(Pair, pair_pk), completed, quota, False, None)


def _completed(s, session_id: str) -> int:
    return s.scalar(select(func.count()).select_from(Annotation).where(Annotation.session_id == session_id)) or 0


def _done(s, session_id, completed, quota, reason, now) -> ClaimResult:
    if completed > 0:
        s.execute(update(WorkSession).where(WorkSession.id == session_id, WorkSession.completed_at.is_(None))
                  .values(completed_at=now))
    return ClaimResult(None, None, completed, quota, True, reason)


def _gold_due(s, cfg: dict, study: Study, session_id: str, annotator_id: int) -> Optional[int]:
    every = int(cfg.get("gold_every") or 0)
    if every <= 0:
        return None
    rows = s.execute(select(Annotation.is_gold, func.count()).where(Annotation.session_id == session_id)
                     .group_by(Annotation.is_gold)).all()
    counts = {bool(g): n for g, n in rows}
    if counts.get(False, 0) < every * (counts.get(True, 0) + 1):
        return None
    return s.scalar(select(Pair.id).where(Pair.study_id == study.id, Pair.is_gold.is_(True),
                                          ~exists().where(Lease.pair_id == Pair.id, Lease.annotator_id == annotator_id))
                    .order_by(Pair.seq).limit(1))


def progress(db: Database, study: Study, session_id: str) -> tuple[int, int, Optional[float]]:
    cfg = merged_config(study.config)
    with db.read() as s:
        ws = s.get(WorkSession, session_id)
        return _completed(s, session_id), int(cfg["tasks_per_session"]), ws.completed_at if ws else None


def active_lease(db: Database, session_id: str) -> Optional[str]:
    with db.read() as s:
        return s.scalar(select(Lease.id).where(Lease.session_id == session_id, Lease.state == "active").limit(1))


def get_lease(db: Database, lease_id: str, annotator_id: int) -> tuple[Lease, Pair]:
    with db.read() as s:
        lease = s.get(Lease, lease_id) if isinstance(lease_id, str) and len(lease_id) <= 64 else None
        if lease is None:
            raise QueueError(404, "no_such_task", "no such task")
        if lease.annotator_id != annotator_id:
            raise QueueError(403, "not_your_task", "this task belongs to another annotator")
        return lease, s.get(Pair, lease.pair_id)


# -- submitting ------------------------------------------------------------------------------------------------
def _box_ok(box, w: int, h: int) -> bool:
    return (isinstance(box, (list, tuple)) and len(box) == 4
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in box)
            and 0 <= box[0] < box[2] <= w and 0 <= box[1] < box[3] <= h
            and box[2] - box[0] >= 2 and box[3] - box[1] >= 2)


def _near(a, b, tol: float = 0.75) -> bool:
    return all(abs(float(x) - float(y)) <= tol for x, y in zip(a, b))


def choose_box(side: dict, name: str, candidate: Optional[int], bbox: Optional[list]) -> dict:
    """The box finally chosen on one image: the shown one, one of the image's candidates, or a drawn box."""
    cands = side.get("candidates") or []
    original = {"bbox": side["bbox"], "instance_id": side.get("instance_id"), "class": side.get("class"),
                "choice": "original"}
    if candidate is not None:
        if isinstance(candidate, bool) or not isinstance(candidate, int) or not 0 <= candidate < len(cands):
            raise QueueError(422, "bad_candidate", f"{name}: there is no candidate box {candidate!r} "
                                                   f"(this image has {len(cands)})")
        c = cands[candidate]
        return {"bbox": c["bbox"], "instance_id": c.get("instance_id"), "class": c.get("class"), "choice": "candidate"}
    if bbox is None:
        return original
    w, h = side.get("width"), side.get("height")
    if not _box_ok(bbox, w, h):
        raise QueueError(422, "bad_box", f"{name}: a drawn box must be [x0, y0, x1, y1] inside the {w}x{h} "
                                         "image, at least 2 pixels each way")
    if _near(bbox, side["bbox"]):
        return original
    for c in cands:
        if _near(bbox, c["bbox"]):
            return {"bbox": c["bbox"], "instance_id": c.get("instance_id"), "class": c.get("class"),
                    "choice": "candidate"}
    return {"bbox": [round(float(v), 1) for v in bbox], "instance_id": None, "class": None, "choice": "drawn"}


@dataclass
class Submission:
    submission_key: str
    instruction: str
    target_candidate: Optional[int] = None
    target_bbox: Optional[list] = None
    receptacle_candidate: Optional[int] = None
    receptacle_bbox: Optional[list] = None
    client_seconds: Optional[float] = None


def submit(db: Database, study: Study, session_id: str, annotator_id: int, lease_id: str,
           sub: Submission, now: Optional[float] = None) -> tuple[Annotation, bool]:
    """Store the annotation of a task once. The same submission key again returns the stored annotation
    (``created`` False): a double click or a retry never makes a second one."""
    try:
        return _submit(db, study, session_id, annotator_id, lease_id, sub, now)
    except IntegrityError:  # the same key raced in twice at once (PostgreSQL): the other one is stored
        return _submit(db, study, session_id, annotator_id, lease_id, sub, now)


def _submit(db, study, session_id, annotator_id, lease_id, sub: Submission, now) -> tuple[Annotation, bool]:
    cfg = merged_config(study.config)
    return db.run(lambda s: _submit_tx(s, db, study, annotator_id, lease_id, sub, now, cfg))


def _submit_tx(s, db, study, annotator_id, lease_id, sub: Submission, now, cfg) -> tuple[Annotation, bool]:
    now = time.time() if now is None else now
    lease = s.get(Lease, lease_id) if isinstance(lease_id, str) and len(lease_id) <= 64 else None
    if lease is None or lease.study_id != study.id:
        raise QueueError(404, "no_such_task", "no such task")
    if lease.annotator_id != annotator_id:
        raise QueueError(403, "not_your_task", "this task belongs to another annotator")
    # PostgreSQL row locks in the one order every transaction here uses: task, then lease
    task = s.get(Task, lease.task_id, **_locking(db)) if lease.task_id is not None else None
    if not db.is_sqlite:
        s.refresh(lease, with_for_update=True)
    existing = s.scalar(select(Annotation).where(Annotation.annotator_id == annotator_id,
                                                 Annotation.submission_key == sub.submission_key))
    if existing is not None:
        if existing.lease_id != lease_id:
            raise QueueError(409, "key_reused", "this submission key was already used for another task")
        return existing, False
    if lease.state == "submitted":
        done = s.scalar(select(Annotation.id).where(Annotation.lease_id == lease_id))
        raise QueueError(409, "already_submitted", "this task was already submitted", annotation_id=done)
    if task is not None:
        if not (task.state == "leased" and task.lease_id == lease.id):
            raise QueueError(409, "lease_lost", "the time for this task ran out and it was given to someone "
                                                "else; please take the next task")
    pair = s.get(Pair, lease.pair_id)
    target = choose_box(pair.data["target"], "target", sub.target_candidate, sub.target_bbox)
    receptacle = choose_box(pair.data["receptacle"], "receptacle", sub.receptacle_candidate, sub.receptacle_bbox)
    seconds = round(now - lease.created_at, 3)
    text = sub.instruction
    h = qc.norm_hash(text)
    flags = set(qc.local_flags(text, seconds, cfg["qc"]))
    own = s.execute(select(Annotation.instruction, Annotation.norm_hash)
                    .where(Annotation.annotator_id == annotator_id)).all()
    if any(oh == h for _, oh in own):
        flags.add("duplicate_own")
    elif own:
        sh = qc.shingles(text)
        if any(qc.jaccard(sh, qc.shingles(o)) >= float(cfg["qc"]["near_duplicate"]) for o, _ in own):
            flags.add("near_duplicate_own")
    if s.scalar(select(Annotation.id).where(Annotation.study_id == study.id, Annotation.norm_hash == h,
                                            Annotation.annotator_id != annotator_id).limit(1)):
        flags.add("duplicate_study")
    if pair.is_gold and qc.gold_failed(pair.gold, text, target["instance_id"], receptacle["instance_id"]):
        flags.add("gold_failed")
    order = {n: i for i, n in enumerate(qc.ANNOTATION_FLAGS)}
    ann = Annotation(
        id=new_id(), study_id=study.id, pair_id=pair.id, task_id=lease.task_id, lease_id=lease.id,
        annotator_id=annotator_id, session_id=lease.session_id, submission_key=sub.submission_key,
        instruction=text, norm_hash=h, target_bbox=target["bbox"], receptacle_bbox=receptacle["bbox"],
        target_instance_id=target["instance_id"], receptacle_instance_id=receptacle["instance_id"],
        target_class=target["class"], receptacle_class=receptacle["class"], target_choice=target["choice"],
        receptacle_choice=receptacle["choice"], seconds=seconds, client_seconds=sub.client_seconds,
        status="pending", qc_flags=sorted(flags, key=order.get), is_gold=pair.is_gold, origin="site",
        created_at=now)
    s.add(ann)
    lease.state = "submitted"
    if task is not None:
        task.state = "done"
        task.lease_expires_at = None
    s.flush()
    return ann, True


# -- reviewing -------------------------------------------------------------------------------------------------
REVIEW_STATUSES = ("accepted", "rejected", "pending")


def _set_status(s, db: Database, ann: Annotation, status: str, now: float) -> None:
    if ann.status == status:
        return
    task = s.get(Task, ann.task_id, **_locking(db)) if ann.task_id is not None else None
    if status == "rejected":
        if task is not None and task.state == "done" and task.lease_id == ann.lease_id:
            task.state, task.lease_id, task.lease_expires_at = "open", None, None  # back to the queue
    elif ann.status == "rejected" and task is not None:
        if task.state != "open":
            raise QueueError(409, "slot_refilled", f"annotation {ann.id}: its task was handed out again after the "
                                                   "rejection, so it can't be taken back")
        task.state, task.lease_id, task.lease_expires_at = "done", ann.lease_id, None
    ann.status = status
    ann.reviewed_at = now


def review_annotation(db: Database, study_id: int, annotation_id: str, status: str) -> Annotation:
    if status not in REVIEW_STATUSES:
        raise QueueError(422, "bad_status", f"status must be one of {', '.join(REVIEW_STATUSES)}")
    def tx(s) -> Annotation:
        ann = s.get(Annotation, annotation_id) if len(annotation_id) <= 64 else None
        if ann is None or ann.study_id != study_id:
            raise QueueError(404, "no_such_annotation", "no such annotation")
        if not db.is_sqlite:  # task first, then the annotation (the order submissions lock in)
            if ann.task_id is not None:
                s.get(Task, ann.task_id, with_for_update=True)
            s.refresh(ann, with_for_update=True)
        _set_status(s, db, ann, status, time.time())
        s.flush()
        return ann

    return db.run(tx)


def review_annotator(db: Database, study_id: int, annotator_hash: str, status: str) -> dict:
    """Apply a decision to all of an annotator's annotations; those that can't change (a rejected one whose slot
    was re-filled) are counted and left."""
    if status not in REVIEW_STATUSES:
        raise QueueError(422, "bad_status", f"status must be one of {', '.join(REVIEW_STATUSES)}")
    now = time.time()

    def tx(s) -> dict:
        ann = s.scalar(select(Annotator).where(Annotator.study_id == study_id, Annotator.hash == annotator_hash))
        if ann is None:
            raise QueueError(404, "no_such_annotator", "no such annotator")
        changed, kept = 0, []
        for a in s.scalars(select(Annotation).where(Annotation.annotator_id == ann.id)
                           .order_by(Annotation.created_at)).all():
            try:
                if a.status != status:
                    _set_status(s, db, a, status, now)
                    changed += 1
            except QueueError:
                kept.append(a.id)
        ann.review = status
        return {"annotator": annotator_hash, "status": status, "changed": changed, "kept": kept}

    return db.run(tx)
