"""The annotator JSON API (``/api/v1``) and the image route."""
from __future__ import annotations

import re
from typing import Literal, Optional

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select

from annotation_site import queue
from annotation_site.auth import current_worker, failed, guard, worker_for_change
from annotation_site.images import WIDTHS
from annotation_site.models import Pair
from annotation_site.queue import QueueError, Submission
from annotation_site.views import completion, task_view
from annotation_site.web import ERRORS, clean_instruction

router = APIRouter()


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    study: str = Field(max_length=64)
    platform: Literal["prolific", "mturk", "invite", "api"] = "api"
    worker_id: str = Field("", max_length=200, description="PROLIFIC_PID / workerId / any id for platform api")
    session: str = Field("", max_length=200, description="SESSION_ID / assignmentId; a new one starts a new quota")
    invite_token: Optional[str] = Field(None, max_length=200)
    params: dict[str, str] = Field(default_factory=dict, max_length=20,
                                   description="entry URL parameters, used to fill the completion URL")


class SessionOut(BaseModel):
    token: str = Field(description="send as Authorization: Bearer")
    csrf_token: str = Field(description="needed only with the cookie")
    annotator: str = Field(description="the salted annotator hash")
    study: str


class CandidateOut(BaseModel):
    index: int
    bbox: list[float]
    class_: Optional[str] = Field(None, alias="class")


class SideOut(BaseModel):
    model_config = ConfigDict(populate_by_name=True)
    image_url: str
    image_srcset: str
    width: int
    height: int
    bbox: list[float]
    class_: Optional[str] = Field(None, alias="class")
    candidates: list[CandidateOut]


class TaskOut(BaseModel):
    task_id: str
    study: str
    position: int = Field(description="1-based number of this task in the session")
    quota: int
    expires_at: float = Field(description="UNIX time the reservation ends")
    max_expires_at: float = Field(description="the latest it can be renewed to (POST .../heartbeat)")
    lease_seconds: float = Field(description="how long a claim or a renewal reserves the task")
    target: SideOut
    receptacle: SideOut


class ClaimOut(BaseModel):
    task: Optional[TaskOut]
    done: bool
    reason: Optional[Literal["quota", "no_tasks"]] = None
    completed: int
    quota: int
    completion_code: Optional[str] = None
    completion_url: Optional[str] = None


class SubmitIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    submission_key: str = Field(min_length=8, max_length=128, pattern=r"^[A-Za-z0-9_.:-]+$",
                                description="made by the client once per task; a retry sends the same key")
    instruction: str = Field(max_length=20000)
    target_candidate: Optional[int] = Field(None, ge=0, le=100000, description="index into target.candidates")
    target_bbox: Optional[list[float]] = Field(None, min_length=4, max_length=4, description="a drawn box, pixels")
    receptacle_candidate: Optional[int] = Field(None, ge=0, le=100000)
    receptacle_bbox: Optional[list[float]] = Field(None, min_length=4, max_length=4)
    client_seconds: Optional[float] = Field(None, ge=0, le=1e7)


class SubmitOut(BaseModel):
    annotation_id: str
    created: bool = Field(description="false when this submission key was already stored (a retry)")
    next: str = Field(description="claim the next task here")


class SubmitConflictOut(BaseModel):
    error: str = Field(description="already_submitted: saved before (from another tab or window); lease_lost: the "
                                   "time ran out and the task went to someone else; key_reused")
    detail: str
    annotation_id: Optional[str] = Field(None, description="already_submitted: the stored annotation")
    instruction: Optional[str] = Field(None, description="already_submitted: the text stored for the task")


class HeartbeatOut(BaseModel):
    task_id: str
    expires_at: float = Field(description="UNIX time the reservation ends now")
    max_expires_at: float = Field(description="the latest a renewal can move it to (lease_max_seconds after the "
                                              "claim)")
    renewed: bool = Field(description="whether this call moved the end")
    now: float = Field(description="the server's UNIX time")


class MeOut(BaseModel):
    annotator: str
    study: str
    completed: int
    quota: int
    done: bool
    task_id: Optional[str]
    completion_code: Optional[str] = None
    completion_url: Optional[str] = None


def claim_out(request: Request, w) -> dict:
    db = request.app.state.site.db
    r = queue.claim(db, w.study, w.session_id, w.annotator_id)
    out = {"task": None, "done": r.done, "reason": r.reason, "completed": r.completed, "quota": r.quota}
    if r.lease is not None:
        out["task"] = task_view(w.study, r.lease, r.pair, r.completed, r.quota)
    else:
        st = queue.session_state(db, w.study, w.session_id)
        code, url = completion(w.study, st.params if st else {}, r.completed, r.done)
        out.update(completion_code=code, completion_url=url)
    return out


def do_submit(request: Request, w, task_id: str, body: SubmitIn) -> tuple[dict, bool]:
    text = clean_instruction(body.instruction, w.study)
    sub = Submission(body.submission_key, text, body.target_candidate, body.target_bbox, body.receptacle_candidate,
                     body.receptacle_bbox, body.client_seconds)
    ann, created = queue.submit(request.app.state.site.db, w.study, w.session_id, w.annotator_id, task_id, sub)
    return {"annotation_id": ann.id, "created": created, "next": "/api/v1/tasks/claim"}, created


# -- routes ----------------------------------------------------------------------------------------------------
@router.post("/api/v1/sessions", response_model=SessionOut, status_code=201, responses=ERRORS, tags=["annotator"],
             summary="Enter a study (what an entry link does) and get a session token")
def create_session(body: SessionIn, request: Request):
    site = request.app.state.site
    keys = site.keys()
    study = site.study(body.study)
    if study is None:
        raise QueueError(404, "no_such_study", f"no study {body.study!r}")
    if body.invite_token:
        guard(request, "invite")
    try:
        entry = queue.enter(site.db, keys, study, body.platform, body.worker_id, body.session, body.params,
                            body.invite_token)
    except QueueError as e:
        if e.code == "bad_invite":
            failed(request, "invite")
        raise
    return {"token": keys.session_token(entry.session_id), "csrf_token": keys.csrf("w|" + entry.session_id),
            "annotator": entry.annotator_hash, "study": study.name}


@router.get("/api/v1/me", response_model=MeOut, responses=ERRORS, tags=["annotator"],
            summary="Progress of this session")
def me(request: Request):
    w = current_worker(request)
    st = queue.session_state(request.app.state.site.db, w.study, w.session_id)
    if st is None:
        raise QueueError(401, "bad_session", "Your session has ended. Please open your study link again.")
    done = st.completed_at is not None
    code, url = completion(w.study, st.params, st.completed, done)
    return {"annotator": st.annotator_hash, "study": w.study.name, "completed": st.completed, "quota": st.quota,
            "done": done, "task_id": st.active_lease, "completion_code": code, "completion_url": url}


@router.post("/api/v1/tasks/claim", response_model=ClaimOut, responses=ERRORS, tags=["annotator"],
             summary="The current task of this session, a new one, or done")
def claim(request: Request):
    return claim_out(request, worker_for_change(request))


@router.get("/api/v1/tasks/{task_id}", response_model=TaskOut, responses=ERRORS, tags=["annotator"],
            summary="One of this annotator's tasks")
def get_task(task_id: str, request: Request):
    w = current_worker(request)
    db = request.app.state.site.db
    lease, pair = queue.get_lease(db, task_id, w.annotator_id)
    completed, quota, _ = queue.progress(db, w.study, w.session_id)
    return task_view(w.study, lease, pair, completed if lease.state == "active" else completed - 1, quota)


@router.post("/api/v1/tasks/{task_id}/heartbeat", response_model=HeartbeatOut, responses=ERRORS, tags=["annotator"],
             summary="Renew the reservation of a task while its annotator works on it (bounded by the study's "
                     "lease_max_seconds)")
def heartbeat(task_id: str, request: Request):
    w = worker_for_change(request)
    return queue.renew(request.app.state.site.db, w.study, w.annotator_id, task_id)


@router.post("/api/v1/tasks/{task_id}/submit", response_model=SubmitOut, status_code=201,
             responses={**ERRORS, 200: {"model": SubmitOut, "description": "already stored under this key, with "
                                                                          "this text (a retry)"},
                        409: {"model": SubmitConflictOut, "description": "saved before with another text or "
                                                                         "key (the stored text comes with it), "
                                                                         "or the task was lost"}},
             tags=["annotator"], summary="Store the instruction (and any re-selected box) of a task, once")
def submit(task_id: str, body: SubmitIn, request: Request, response: Response):
    w = worker_for_change(request)
    out, created = do_submit(request, w, task_id, body)
    if not created:
        response.status_code = 200
    return out


_PUB = re.compile(r"^[0-9a-f]{32}$")


@router.get("/img/{pub}/{side}/{name}", include_in_schema=False)
def image(pub: str, side: str, name: str, request: Request):
    m = re.fullmatch(r"([0-9]{3,4})\.jpg", name)
    if not _PUB.match(pub) or side not in ("target", "receptacle") or not m or int(m.group(1)) not in WIDTHS:
        raise QueueError(404, "no_such_image", "no such image")
    site = request.app.state.site
    with site.db.read() as s:
        row = s.execute(select(Pair.image_root, Pair.images_root, Pair.data).where(Pair.pub == pub)).first()
    if row is None:
        raise QueueError(404, "no_such_image", "no such image")
    got = site.images.get(row.image_root, row.data[side]["image"], int(m.group(1)), row.images_root)
    if got is None:
        raise QueueError(404, "no_such_image", "the image file is missing on the server")
    data, etag = got
    headers = {"ETag": etag, "Cache-Control": "public, max-age=86400"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=headers)
    return Response(data, media_type="image/jpeg", headers=headers)
