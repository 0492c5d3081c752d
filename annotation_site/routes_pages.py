"""Server-rendered pages for annotators: entry links, instructions, the task page (with a plain form fallback
when JavaScript is off), the completion page."""
from __future__ import annotations

import time
from typing import Optional

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from sqlalchemy import select

from annotation_site import queue
from annotation_site.auth import check_csrf, current_worker, invite_study, is_https
from annotation_site.db import outage_of
from annotation_site.models import Pair
from annotation_site.queue import QueueError, Submission
from annotation_site.security import SESSION_TTL_S, new_id
from annotation_site.site import SESSION_COOKIE
from annotation_site.studies import merged_config
from annotation_site.views import MTURK_PREVIEW, completion, mturk_submit, preview_pair, task_view
from annotation_site.web import (clean_instruction, form_box, form_index, in_thread, read_form, render,
                                 unavailable_response)

router = APIRouter(include_in_schema=False)

PROLIFIC = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
MTURK = ("workerId", "assignmentId", "hitId", "turkSubmitTo")


def _set_session(request: Request, response, session_id: str, framed: bool = False) -> None:
    """The session cookie. MTurk shows the site in an iframe on its own domain, where a SameSite=Lax cookie is not
    sent: there (over HTTPS, which SameSite=None needs) it is SameSite=None; CSRF tokens and the Origin check
    still guard every change."""
    keys = request.app.state.site.keys()
    secure = is_https(request)
    samesite = "none" if framed and secure else "lax"
    response.set_cookie(SESSION_COOKIE, keys.session_token(session_id), httponly=True, samesite=samesite,
                        secure=secure, max_age=SESSION_TTL_S, path="/")


@router.get("/", response_class=HTMLResponse)
def landing(request: Request):
    return render(request, "landing.html")


@router.get("/healthz")
def healthz(request: Request):
    """200 ``{"ok": true}``, or 503 ``database_unavailable`` with ``Retry-After`` while the database is unavailable
    (``Database.probe``: it looks again on every call)."""
    outage = request.app.state.site.db.probe()
    if outage is None:
        return {"ok": True}
    return JSONResponse({"ok": False, "error": "database_unavailable",
                         "detail": f"database unavailable: {outage.summary}", "reason": outage.kind,
                         "since": round(outage.since, 3)},
                        status_code=503, headers={"Retry-After": str(outage.retry_after)})


@router.get("/s/{study_name}", response_class=HTMLResponse)
def enter_study(study_name: str, request: Request):
    site = request.app.state.site
    study = site.study(study_name)
    if study is None:
        raise QueueError(404, "no_such_study", "There is no such study. Please check the link you were given.")
    q = request.query_params
    if q.get("assignmentId") == MTURK_PREVIEW:  # an MTurk worker looking at the HIT before accepting it
        return render(request, "instructions.html", study=study, cfg=merged_config(study.config), preview=True,
                      csrf="", resume=None, sample=_sample(request, study))
    if q.get("PROLIFIC_PID"):
        platform, pid, psession = "prolific", q["PROLIFIC_PID"], q.get("SESSION_ID", "")
        params = {k: q[k] for k in PROLIFIC if k in q}
    elif q.get("workerId"):
        platform, pid, psession = "mturk", q["workerId"], q.get("assignmentId", "")
        params = {k: q[k] for k in MTURK if k in q}
    else:
        raise QueueError(400, "missing_id", "This link is missing your participant id. Please open the study from "
                                            "Prolific or MTurk, or use the invite link you were sent.")
    entry = queue.enter(site.db, site.keys(), study, platform, pid, psession, params)
    response = RedirectResponse(f"/s/{study.name}/start", status_code=303)
    _set_session(request, response, entry.session_id, framed=platform == "mturk")
    return response


def _sample(request: Request, study) -> Optional[dict]:
    """The study's first pair, as the MTurk preview shows it (None for a study without pairs)."""
    with request.app.state.site.db.read() as s:
        pair = s.scalar(select(Pair).where(Pair.study_id == study.id, Pair.is_gold.is_(False))
                        .order_by(Pair.seq).limit(1))
    return preview_pair(pair) if pair is not None else None


@router.get("/i/{token}", response_class=HTMLResponse)
def enter_invite(token: str, request: Request):
    site = request.app.state.site
    study = invite_study(request, token)
    if study is None:
        raise QueueError(403, "bad_invite", "This invite link is not valid.")
    entry = queue.enter(site.db, site.keys(), study, "invite", "", "", {}, token)
    response = RedirectResponse(f"/s/{study.name}/start", status_code=303)
    _set_session(request, response, entry.session_id)
    return response


@router.get("/s/{study_name}/start", response_class=HTMLResponse)
def instructions(study_name: str, request: Request):
    w = current_worker(request)
    if w.study.name != study_name:
        return RedirectResponse(f"/s/{w.study.name}/start", status_code=303)
    st = _state(request, w)
    return render(request, "instructions.html", study=w.study, cfg=merged_config(w.study.config), preview=False,
                  csrf=request.app.state.site.keys().csrf(w.csrf_scope), completed=st.completed, quota=st.quota,
                  resume=st.active_lease, finished=st.completed_at is not None)


def _state(request: Request, w) -> queue.SessionState:
    st = queue.session_state(request.app.state.site.db, w.study, w.session_id)
    if st is None:  # the session row is gone (current_worker found it moments ago)
        raise QueueError(401, "bad_session", "Your session has ended. Please open your study link again.")
    return st


def _next_redirect(request: Request, w) -> RedirectResponse:
    r = queue.claim(request.app.state.site.db, w.study, w.session_id, w.annotator_id)
    if r.lease is not None:
        return RedirectResponse(f"/task/{r.lease.id}", status_code=303)
    return RedirectResponse("/done" + ("?r=no_tasks" if r.reason == "no_tasks" else ""), status_code=303)


@router.post("/next")
async def next_task(request: Request):
    form = await read_form(request)
    w = current_worker(request)
    check_csrf(request, w.csrf_scope, form.get("csrf_token"))
    return await in_thread(_next_redirect, request, w)


@router.get("/task/{task_id}", response_class=HTMLResponse)
def task_page(task_id: str, request: Request):
    w = current_worker(request)
    site = request.app.state.site
    lease, pair = queue.get_lease(site.db, task_id, w.annotator_id)
    csrf = site.keys().csrf(w.csrf_scope)
    if lease.state != "active":
        return _state_page(request, w, lease.id, lease.state)
    completed, quota, _ = queue.progress(site.db, w.study, w.session_id)
    view = task_view(w.study, lease, pair, completed, quota)
    cfg = merged_config(w.study.config)
    return render(request, "task.html", task=view, csrf=csrf, study=w.study, cfg=cfg, fallback_key=new_id(),
                  server_now=round(time.time(), 3))


def _state_page(request: Request, w, task_id: str, state: str, yours: str = "", status_code: int = 200):
    """A task that takes no text: saved already (its stored text shown) or lost; ``yours``: the text the worker
    sent that could not be stored (kept on the page to copy)."""
    stored = queue.stored_instruction(request.app.state.site.db, task_id) if state == "submitted" else None
    return render(request, "task_state.html", status_code=status_code, state=state, task_id=task_id, stored=stored,
                  yours=yours if yours != stored else "", csrf=request.app.state.site.keys().csrf(w.csrf_scope),
                  study=w.study)


def _form_submit(request: Request, w, task_id: str, form: dict):
    key = form.get("submission_key", "")
    if not (8 <= len(key) <= 128) or not key.isascii() or not all(c.isalnum() or c in "_.:-" for c in key):
        raise QueueError(422, "bad_key", "This form is missing its submission key. Please reload the page.")
    text = clean_instruction(form.get("instruction", ""), w.study)
    sub = Submission(key, text, form_index(form, "target_candidate"), form_box(form, "target_bbox"),
                     form_index(form, "receptacle_candidate"), form_box(form, "receptacle_bbox"))
    try:
        queue.submit(request.app.state.site.db, w.study, w.session_id, w.annotator_id, task_id, sub)
    except QueueError as e:
        if e.code not in ("already_submitted", "lease_lost"):
            raise
        if e.extra.get("instruction") != text:  # saved before with another text, or lost: keep this one to copy
            return _state_page(request, w, task_id, "submitted" if e.code == "already_submitted" else "expired",
                               text, 409)
    return _next_redirect(request, w)


@router.post("/task/{task_id}")
async def task_form(task_id: str, request: Request):
    form = await read_form(request)
    try:
        w = current_worker(request)
        check_csrf(request, w.csrf_scope, form.get("csrf_token"))
        return await in_thread(_form_submit, request, w, task_id, form)
    except Exception as e:
        outage = outage_of(e)
        if outage is None:
            raise
        # the form without script: its 503 page holds the form again, the text in it, to send once more
        return unavailable_response(request.app.state.templates, request.url.path, "POST", outage, form)


@router.get("/done", response_class=HTMLResponse)
def done(request: Request):
    w = current_worker(request)
    site = request.app.state.site
    st = _state(request, w)
    if st.active_lease:
        return RedirectResponse(f"/task/{st.active_lease}", status_code=303)
    finished = st.completed_at is not None
    code, url = completion(w.study, st.params, st.completed, finished)
    mturk = mturk_submit(st.params) if finished and st.completed else None
    if url and mturk is None:
        return RedirectResponse(url, status_code=303)
    return render(request, "done.html", study=w.study, code=code, completed=st.completed, quota=st.quota,
                  finished=finished, no_tasks=request.query_params.get("r") == "no_tasks", mturk=mturk,
                  csrf=site.keys().csrf(w.csrf_scope))
