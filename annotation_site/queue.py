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

from sqlalchemy import bindparam, exists, func, insert, select, update
from sqlalchemy.exc import IntegrityError

from annotation_site import qc
from annotation_site.db import Database
from annotation_site.models import Annotation, Annotator, Invite, Lease, Pair, Study, Task, WorkSession
from annotation_site.security import Keys, is_annotator_hash, is_id, new_id, sha256_hex
from annotation_site.studies import lease_max_seconds, merged_config

PLATFORMS = ("prolific", "mturk", "invite", "sosci", "api")


class QueueError(Exception):
    """A refusal with an HTTP status, a short code and a message for the user."""

    def __init__(self, status: int, code: str, detail: str, **extra: Any):
        super().__init__(detail)
        self.status, self.code, self.detail, self.extra = status, code, detail, extra


def _rejected() -> QueueError:
    return QueueError(403, "annotator_rejected", "Your work in this study was reviewed and not accepted, so there "
                                                 "are no more tasks for you here. Please return the study on the "
                                                 "platform you came from.")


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
def _printable(value) -> bool:
    return isinstance(value, str) and len(value) <= 200 and not any(ord(c) < 32 or ord(c) == 127 for c in value)


def enter(db: Database, keys: Keys, study: Study, platform: str, platform_id: str, platform_session: str = "",
          params: Optional[dict] = None, invite_token: Optional[str] = None) -> Entry:
    """Find or create the annotator and their session for this visit."""
    cfg = merged_config(study.config)
    if platform not in PLATFORMS:
        raise QueueError(400, "bad_platform", f"unknown platform {platform!r}")
    if platform == "invite":
        if not invite_token:
            raise QueueError(400, "missing_invite", "This entry link needs an invite token.")
    elif cfg["entry"] == "invite":
        raise QueueError(403, "invite_only", "This study is open by invite link only. Please use the invite link you were sent.")
    for name, value in (("worker id", platform_id), ("session id", platform_session), ("invite", invite_token or "")):
        if not _printable(value):
            raise QueueError(400, "bad_id", f"The {name} in this link must be at most 200 printable characters.")
    for key, value in (params or {}).items():
        if not (_printable(key) and _printable(value)):
            raise QueueError(400, "bad_param", "The parameters of this link must be at most 200 printable characters each.")
    if platform != "invite" and not platform_id.strip():
        raise QueueError(400, "missing_id", "This link is missing your participant id. Please open the study from the platform you came from.")
    now = time.time()

    def tx(s) -> Entry:
        if platform == "invite":
            inv = s.scalar(select(Invite).where(Invite.token_hash == sha256_hex(invite_token),
                                                Invite.study_id == study.id))
            if inv is None:
                raise QueueError(403, "bad_invite", "This invite link is not valid for this study.")
            pid = f"invite-{inv.id}"
        else:
            pid = platform_id
        h = keys.annotator_hash(platform, pid)
        ann = s.scalar(select(Annotator).where(Annotator.study_id == study.id, Annotator.hash == h))
        created = False
        if ann is not None and ann.review == "rejected":
            raise _rejected()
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


# -- the statements of the hot path, built once (bind parameters): SQLAlchemy then reuses their compiled form and
# cache keys instead of building and hashing expressions on every request
_P = bindparam
_LOCK_ANNOTATOR = select(Annotator.id).where(Annotator.id == _P("annotator")).with_for_update()
_COMPLETED = select(func.count()).select_from(Annotation).where(Annotation.session_id == _P("session")) \
    .scalar_subquery()
_REVIEW = select(Annotator.review).where(Annotator.id == _P("annotator")).scalar_subquery()
_SESSION_START = select(_COMPLETED.label("completed"), _REVIEW.label("review"), Lease.id) \
    .select_from(select(1).subquery()).outerjoin(Lease, (Lease.session_id == _P("session")) & (Lease.state == "active"))
_NOT_SEEN = ~exists().where(Lease.pair_id == Task.pair_id, Lease.annotator_id == _P("annotator"))
_PICK = select(Task.id, Task.pair_id, Task.lease_id, Pair.id.label("pair_pk"), Pair.pair_id.label("pair_name"),
               Pair.study_id.label("pair_study"), Pair.pub, Pair.data, Pair.is_gold).join(Pair, Pair.id == Task.pair_id)
_PICK_EXPIRED = _PICK.where(Task.study_id == _P("study"), Task.state == "leased", Task.lease_expires_at < _P("now"),
                            _NOT_SEEN).order_by(Task.lease_expires_at).limit(1)
_PICK_OPEN = _PICK.where(Task.study_id == _P("study"), Task.state == "open", _NOT_SEEN) \
    .order_by(Task.slot, Task.order_key).limit(1)
_PICKS = {False: (_PICK_EXPIRED, _PICK_OPEN),
          True: tuple(q.with_for_update(skip_locked=True, of=Task) for q in (_PICK_EXPIRED, _PICK_OPEN))}
_INSERT_LEASE = insert(Lease)
_EXPIRE_LEASE = update(Lease).where(Lease.id == _P("old"), Lease.state == "active").values(state="expired")
_LEASE_TASK = update(Task).where(Task.id == _P("task")).values(state="leased", lease_id=_P("lease"),
                                                                 lease_expires_at=_P("until"))
_TASK_OF_LEASE = select(Task.id, Task.state, Task.lease_id).where(
    Task.id == select(Lease.task_id).where(Lease.id == _P("lease")).scalar_subquery()).with_for_update()
_TASK = select(Task.id, Task.state, Task.lease_id).where(Task.id == _P("task"))
_LEASE_PAIR = select(Lease.id, Lease.study_id, Lease.task_id, Lease.annotator_id, Lease.session_id, Lease.state,
                     Lease.created_at, Lease.expires_at, Pair.id.label("pair_pk"), Pair.pub, Pair.data, Pair.is_gold, Pair.gold,
                     Annotator.review) \
    .join(Pair, Pair.id == Lease.pair_id).join(Annotator, Annotator.id == Lease.annotator_id) \
    .where(Lease.id == _P("lease"))
_LEASE_PAIRS = {False: _LEASE_PAIR, True: _LEASE_PAIR.with_for_update(of=Lease)}
_OWN = select(Annotation.id, Annotation.lease_id, Annotation.submission_key, Annotation.instruction,
              Annotation.norm_hash).where(Annotation.annotator_id == _P("annotator"))
_DUPLICATE_IN_STUDY = select(Annotation.id).where(Annotation.study_id == _P("study"), Annotation.norm_hash == _P("h"),
                                                  Annotation.annotator_id != _P("annotator")).limit(1)
_INSERT_ANNOTATION = insert(Annotation)
_SUBMIT_LEASE = update(Lease).where(Lease.id == _P("lease")).values(state="submitted")
_FILL_TASK = update(Task).where(Task.id == _P("task")).values(state="done", lease_expires_at=None)


def _pair(row) -> Pair:
    """A detached Pair from a picked row: its ids, public id, record and gold flag (what callers read)."""
    return Pair(id=row.pair_pk, pair_id=row.pair_name, study_id=row.pair_study, pub=row.pub, data=row.data,
                is_gold=row.is_gold)


def _claim_tx(s, db, study, session_id, annotator_id, now, lease_s, quota, cfg, pg) -> ClaimResult:
    """Few round trips, no ORM flush on the common path: (PostgreSQL: lock the annotator,) read the session's
    active lease and count in one statement, pick a slot with its pair in one, insert the lease, mark the slot."""
    now = time.time() if now is None else now
    if pg:
        s.execute(_LOCK_ANNOTATOR, {"annotator": annotator_id})
    first = s.execute(_SESSION_START, {"session": session_id, "annotator": annotator_id}).all()
    if first[0].review == "rejected":
        raise _rejected()
    completed = int(first[0].completed or 0)
    if any(r.id is not None for r in first):
        resumed = _resume(s, db, session_id, now, lease_s, lease_max_seconds(cfg), quota, completed)
        if resumed is not None:
            return resumed
    if completed >= quota:
        return _done(s, session_id, completed, quota, "quota", now)
    gold = _gold_due(s, cfg, study, session_id, annotator_id)
    if gold is not None:
        lease = Lease(id=new_id(), study_id=study.id, pair_id=gold, task_id=None, annotator_id=annotator_id,
                      session_id=session_id, state="active", created_at=now, expires_at=now + lease_s)
        s.add(lease)
        return ClaimResult(lease, s.get(Pair, gold), completed, quota, False, None)

    picked = None
    params = {"study": study.id, "annotator": annotator_id, "now": now}
    for q in _PICKS[pg]:
        picked = s.execute(q, params).first()
        if picked is not None:
            break
    if picked is None:
        return _done(s, session_id, completed, quota, "no_tasks", now)
    values = dict(id=new_id(), study_id=study.id, pair_id=picked.pair_id, task_id=picked.id,
                  annotator_id=annotator_id, session_id=session_id, state="active", created_at=now,
                  expires_at=now + lease_s)
    s.execute(_INSERT_LEASE, values)
    if picked.lease_id:
        s.execute(_EXPIRE_LEASE, {"old": picked.lease_id})
    s.execute(_LEASE_TASK, {"task": picked.id, "lease": values["id"], "until": now + lease_s})
    return ClaimResult(Lease(**values), _pair(picked), completed, quota, False, None)


def _resume(s, db, session_id, now, lease_s, max_s, quota, completed) -> Optional[ClaimResult]:
    """The session's active lease again (a reload, a second tab), its reservation renewed if it ran out, as a
    heartbeat renews it (:func:`renew`): to ``lease_s`` from now, never past ``max_s`` after the claim (a reload
    does not hold a task for good; past that bound the lease is shown unrenewed and stays the worker's while nobody
    takes its task); None when every active lease lost its slot (they are marked expired)."""
    for lease in s.scalars(select(Lease).where(Lease.session_id == session_id, Lease.state == "active")).all():
        until = min(now + lease_s, lease.created_at + max_s)
        if lease.task_id is not None:
            task = s.get(Task, lease.task_id, **_locking(db))
            if not (task.state == "leased" and task.lease_id == lease.id):
                lease.state = "expired"  # its slot went to someone else after it expired
                continue
            if task.lease_expires_at < now and until > task.lease_expires_at:
                task.lease_expires_at = until
                lease.expires_at = until
        elif lease.expires_at < now and until > lease.expires_at:
            lease.expires_at = until
        return ClaimResult(lease, s.get(Pair, lease.pair_id), completed, quota, False, None)
    s.flush()
    return None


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


@dataclass
class SessionState:
    completed: int
    quota: int
    completed_at: Optional[float]
    params: dict
    annotator_hash: str
    active_lease: Optional[str]


_ACTIVE_LEASE = select(Lease.id).where(Lease.session_id == _P("session"), Lease.state == "active").limit(1)
_SESSION_STATE = select(WorkSession.completed_at, WorkSession.params, Annotator.hash, _COMPLETED.label("completed"),
                        _ACTIVE_LEASE.scalar_subquery().label("active")) \
    .join(Annotator, Annotator.id == WorkSession.annotator_id).where(WorkSession.id == _P("session"))


def session_state(db: Database, study: Study, session_id: str) -> Optional[SessionState]:
    """A session's progress, completion time, entry parameters, annotator hash and active lease, in one read."""
    cfg = merged_config(study.config)
    with db.read() as s:
        row = s.execute(_SESSION_STATE, {"session": session_id}).first()
    if row is None:
        return None
    return SessionState(int(row.completed or 0), int(cfg["tasks_per_session"]), row.completed_at,
                        dict(row.params or {}), row.hash, row.active)


def progress(db: Database, study: Study, session_id: str) -> tuple[int, int, Optional[float]]:
    st = session_state(db, study, session_id)
    if st is None:
        return 0, int(merged_config(study.config)["tasks_per_session"]), None
    return st.completed, st.quota, st.completed_at


def get_lease(db: Database, lease_id: str, annotator_id: int) -> tuple[Lease, Pair]:
    with db.read() as s:
        lease = s.get(Lease, lease_id) if is_id(lease_id) else None
        if lease is None:
            raise QueueError(404, "no_such_task", "There is no such task.")
        if lease.annotator_id != annotator_id:
            raise QueueError(403, "not_your_task", "This task belongs to another participant.")
        return lease, s.get(Pair, lease.pair_id)


def stored_instruction(db: Database, lease_id: str) -> Optional[str]:
    """The text stored for a task (a lease), None when there is none."""
    with db.read() as s:
        return s.scalar(select(Annotation.instruction).where(Annotation.lease_id == lease_id))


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
    if not is_id(lease_id):
        raise QueueError(404, "no_such_task", "There is no such task.")
    try:
        return _submit(db, study, session_id, annotator_id, lease_id, sub, now)
    except IntegrityError:  # the same key raced in twice at once (PostgreSQL): the other one is stored
        return _submit(db, study, session_id, annotator_id, lease_id, sub, now)


def _submit(db, study, session_id, annotator_id, lease_id, sub: Submission, now) -> tuple[Annotation, bool]:
    cfg = merged_config(study.config)
    return db.run(lambda s: _submit_tx(s, db, study, annotator_id, lease_id, sub, now, cfg))


def _submit_tx(s, db, study, annotator_id, lease_id, sub: Submission, now, cfg) -> tuple[Annotation, bool]:
    """Few round trips, no ORM flush: (PostgreSQL: lock the slot,) the lease with its pair (locked after the slot:
    the one order every transaction here uses), the annotator's own annotations (the retry check and the QC
    comparisons in one read), the study-wide duplicate check, then the insert and two updates."""
    now = time.time() if now is None else now
    if not (isinstance(lease_id, str) and len(lease_id) <= 64):
        raise QueueError(404, "no_such_task", "There is no such task.")
    lease, task = _lease_and_slot(s, db, study, annotator_id, lease_id)
    own = s.execute(_OWN, {"annotator": annotator_id}).all()
    existing = next((a for a in own if a.submission_key == sub.submission_key), None)
    if existing is not None:
        if existing.lease_id != lease_id:
            raise QueueError(409, "key_reused", "this submission key was already used for another task")
        if existing.instruction != sub.instruction:  # the page's key from another tab, with another text
            raise _already_submitted(existing)
        return s.get(Annotation, existing.id), False
    _check_held(lease, task, own)
    pair = lease
    target = choose_box(pair.data["target"], "target", sub.target_candidate, sub.target_bbox)
    receptacle = choose_box(pair.data["receptacle"], "receptacle", sub.receptacle_candidate, sub.receptacle_bbox)
    seconds = round(now - lease.created_at, 3)
    text = sub.instruction
    h = qc.norm_hash(text)
    flags = set(qc.local_flags(text, seconds, cfg["qc"]))
    if any(a.norm_hash == h for a in own):
        flags.add("duplicate_own")
    elif own:
        sh = qc.shingles(text)
        if any(qc.jaccard(sh, qc.shingles(a.instruction)) >= float(cfg["qc"]["near_duplicate"]) for a in own):
            flags.add("near_duplicate_own")
    if s.scalar(_DUPLICATE_IN_STUDY, {"study": study.id, "h": h, "annotator": annotator_id}):
        flags.add("duplicate_study")
    if pair.is_gold and qc.gold_failed(pair.gold, text, target["instance_id"], receptacle["instance_id"]):
        flags.add("gold_failed")
    order = {n: i for i, n in enumerate(qc.ANNOTATION_FLAGS)}
    values = dict(
        id=new_id(), study_id=study.id, pair_id=pair.pair_pk, task_id=lease.task_id, lease_id=lease.id,
        annotator_id=annotator_id, session_id=lease.session_id, submission_key=sub.submission_key,
        instruction=text, norm_hash=h, target_bbox=target["bbox"], receptacle_bbox=receptacle["bbox"],
        target_instance_id=target["instance_id"], receptacle_instance_id=receptacle["instance_id"],
        target_class=target["class"], receptacle_class=receptacle["class"], target_choice=target["choice"],
        receptacle_choice=receptacle["choice"], seconds=seconds, client_seconds=sub.client_seconds,
        status="pending", qc_flags=sorted(flags, key=order.get), is_gold=pair.is_gold, origin="site",
        created_at=now, reviewed_at=None)
    s.execute(_INSERT_ANNOTATION, values)
    s.execute(_SUBMIT_LEASE, {"lease": lease.id})
    if task is not None:
        s.execute(_FILL_TASK, {"task": task.id})
    return Annotation(**values), True


def _lease_and_slot(s, db: Database, study: Study, annotator_id: int, lease_id: str):
    """(the lease with its pair, its slot or None) of this annotator's task, for a submit or a renewal: 404 when
    there is no such task in the study, 403 when it is another's or the annotator was rejected. PostgreSQL: the
    slot is locked first, then the lease (the one order every transaction here uses)."""
    pg = not db.is_sqlite
    task = s.execute(_TASK_OF_LEASE, {"lease": lease_id}).first() if pg else None
    lease = s.execute(_LEASE_PAIRS[pg], {"lease": lease_id}).first()
    if lease is None or lease.study_id != study.id:
        raise QueueError(404, "no_such_task", "There is no such task.")
    if lease.annotator_id != annotator_id:
        raise QueueError(403, "not_your_task", "This task belongs to another participant.")
    if lease.review == "rejected":
        raise _rejected()
    if not pg and lease.task_id is not None:
        task = s.execute(_TASK, {"task": lease.task_id}).first()
    return lease, task


def _already_submitted(stored) -> QueueError:
    """409: the task's annotation is stored already (from another tab or window of the worker): its text comes
    with the answer, so the page can show what was saved beside what was not."""
    return QueueError(409, "already_submitted", "This task was already saved from another tab or window.",
                      annotation_id=stored.id, instruction=stored.instruction)


def _check_held(lease, task, own) -> None:
    """The lease still holds its task: else 409 already_submitted (with the stored text) or lease_lost."""
    if lease.state == "submitted":
        stored = next((a for a in own if a.lease_id == lease.id), None)
        if stored is not None:
            raise _already_submitted(stored)
        raise QueueError(409, "already_submitted", "This task was already saved.")
    if lease.state != "active" or (task is not None and not (task.state == "leased" and task.lease_id == lease.id)):
        raise QueueError(409, "lease_lost", "The time for this task ran out and it was given to someone else. "
                                            "Please take the next task.")


# -- renewing (the page's heartbeat while the worker types) ---------------------------------------------------
_RENEW_LEASE = update(Lease).where(Lease.id == _P("lease")).values(expires_at=_P("until"))
_RENEW_TASK = update(Task).where(Task.id == _P("task"), Task.lease_id == _P("lease")).values(
    lease_expires_at=_P("until"))


def renew(db: Database, study: Study, annotator_id: int, lease_id: str, now: Optional[float] = None) -> dict:
    """Renew a task's reservation while its annotator works on it: its end moves to ``lease_seconds`` from now,
    never past ``lease_max_seconds`` after the claim (so a worker can't hold a task for good). A lease that ran
    out is renewed as long as nobody took its task; one whose task went to someone else is 409 lease_lost, a
    saved one 409 already_submitted. ``renewed`` says whether the end moved."""
    if not is_id(lease_id):
        raise QueueError(404, "no_such_task", "There is no such task.")
    cfg = merged_config(study.config)
    lease_s, max_s = float(cfg["lease_seconds"]), lease_max_seconds(cfg)

    def tx(s) -> dict:
        t = time.time() if now is None else now
        lease, task = _lease_and_slot(s, db, study, annotator_id, lease_id)
        own = s.execute(_OWN, {"annotator": annotator_id}).all() if lease.state == "submitted" else []
        _check_held(lease, task, own)
        bound = lease.created_at + max_s
        until = min(t + lease_s, bound)
        renewed = until > lease.expires_at
        if renewed:
            s.execute(_RENEW_LEASE, {"lease": lease.id, "until": until})
            if task is not None:
                s.execute(_RENEW_TASK, {"task": task.id, "lease": lease.id, "until": until})
        return {"task_id": lease.id, "expires_at": max(until, lease.expires_at), "renewed": renewed,
                "max_expires_at": bound, "now": t}

    return db.run(tx)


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
        ann = s.get(Annotation, annotation_id) if is_id(annotation_id) else None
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


def _release_leases(s, db: Database, annotator_id: int) -> int:
    """End a (rejected) annotator's active leases; the tasks they held go back to the queue. Returns how many."""
    n = 0
    for lease in s.scalars(select(Lease).where(Lease.annotator_id == annotator_id, Lease.state == "active")).all():
        task = s.get(Task, lease.task_id, **_locking(db)) if lease.task_id is not None else None
        if task is not None and task.state == "leased" and task.lease_id == lease.id:
            task.state, task.lease_id, task.lease_expires_at = "open", None, None
        lease.state = "expired"
        n += 1
    return n


def review_annotator(db: Database, study_id: int, annotator_hash: str, status: str) -> dict:
    """Apply a decision to all of an annotator's annotations; those that can't change (a rejected one whose slot
    was re-filled) are counted and left."""
    if status not in REVIEW_STATUSES:
        raise QueueError(422, "bad_status", f"status must be one of {', '.join(REVIEW_STATUSES)}")
    now = time.time()
    if not is_annotator_hash(annotator_hash):
        raise QueueError(404, "no_such_annotator", "no such annotator")

    def tx(s) -> dict:
        q = select(Annotator).where(Annotator.study_id == study_id, Annotator.hash == annotator_hash)
        ann = s.scalar(q if db.is_sqlite else q.with_for_update())  # PostgreSQL: the annotator first, as claims do
        if ann is None:
            raise QueueError(404, "no_such_annotator", "no such annotator")
        changed, changed_accepted, kept = 0, 0, []
        for a in s.scalars(select(Annotation).where(Annotation.annotator_id == ann.id)
                           .order_by(Annotation.created_at)).all():
            try:
                if a.status != status:
                    was = a.status
                    _set_status(s, db, a, status, now)
                    changed += 1
                    changed_accepted += was == "accepted"
            except QueueError:
                kept.append(a.id)
        ann.review = status
        released = _release_leases(s, db, ann.id) if status == "rejected" else 0
        return {"annotator": annotator_hash, "status": status, "changed": changed,
                "changed_accepted": changed_accepted, "kept": kept, "released": released}

    return db.run(tx)
