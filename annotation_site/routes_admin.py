"""The study owner's side: the admin page (login with the admin token starts a server-side admin session; log
out, or log out everywhere) and its JSON API (Bearer admin token)."""
from __future__ import annotations

import re
from typing import Literal, Optional
from urllib.parse import quote

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select

from annotation_site import queue, review, security
from annotation_site.auth import admin_for_change, current_admin, failed, guard, is_https
from annotation_site.models import Study
from annotation_site.queue import QueueError
from annotation_site.site import ADMIN_COOKIE
from annotation_site.web import ERRORS, in_thread, read_form, render

router = APIRouter()


def _study(request: Request, name: str) -> Study:
    study = request.app.state.site.study(name)
    if study is None:
        raise QueueError(404, "no_such_study", f"no study {name!r}")
    return study


def _read(request: Request, study: str, query, **kw):
    """``query(session, study, **kw)`` in one read transaction, for an admin (the JSON API's study reads)."""
    current_admin(request)
    st = _study(request, study)
    with request.app.state.site.db.read() as s:
        return query(s, st, **kw)


def _overviews(s) -> list[dict]:
    """The progress of every study, in the order they were made."""
    return [review.overview(s, st) for st in s.scalars(select(Study).order_by(Study.id)).all()]


# -- JSON API --------------------------------------------------------------------------------------------------
class ReviewIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    status: Literal["accepted", "rejected", "pending"]


class ReviewOut(BaseModel):
    annotation_id: str
    status: str


class AnnotatorReviewOut(BaseModel):
    annotator: str
    status: str
    changed: int = Field(description="annotations whose status changed")
    changed_accepted: int = Field(description="of them, accepted ones (now rejected or pending)")
    kept: list[str] = Field(description="rejected annotations that stay so: their tasks were handed out again")
    released: int = Field(description="tasks the annotator held that went back to the queue (a rejection: a "
                                      "rejected annotator gets no more tasks)")


@router.get("/api/v1/admin/studies", responses=ERRORS, tags=["admin"], summary="Progress of every study")
def api_studies(request: Request) -> list[dict]:
    current_admin(request)
    with request.app.state.site.db.read() as s:
        return _overviews(s)


@router.get("/api/v1/admin/studies/{study}", responses=ERRORS, tags=["admin"], summary="Progress of one study")
def api_study(study: str, request: Request) -> dict:
    return _read(request, study, review.overview)


@router.get("/api/v1/admin/studies/{study}/annotators", responses=ERRORS, tags=["admin"],
            summary="Per-annotator figures and QC flags")
def api_annotators(study: str, request: Request) -> list[dict]:
    return _read(request, study, review.annotators)


@router.get("/api/v1/admin/studies/{study}/annotations", responses=ERRORS, tags=["admin"],
            summary="Annotations, newest first, with QC flags")
def api_annotations(study: str, request: Request, status: Optional[Literal["pending", "accepted", "rejected"]] = None,
                    limit: int = Query(50, ge=1, le=1000), offset: int = Query(0, ge=0, le=10_000_000)) -> list[dict]:
    return _read(request, study, review.annotation_rows, limit=limit, offset=offset, status=status)


@router.post("/api/v1/admin/studies/{study}/annotations/{annotation_id}/review", response_model=ReviewOut,
             responses=ERRORS, tags=["admin"], summary="Accept or reject one annotation (rejected: back to the queue)")
def api_review_annotation(study: str, annotation_id: str, body: ReviewIn, request: Request):
    admin_for_change(request)
    st = _study(request, study)
    ann = queue.review_annotation(request.app.state.site.db, st.id, annotation_id, body.status)
    return {"annotation_id": ann.id, "status": ann.status}


@router.post("/api/v1/admin/studies/{study}/annotators/{annotator}/review", response_model=AnnotatorReviewOut,
             responses=ERRORS, tags=["admin"], summary="Accept or reject all annotations of one annotator")
def api_review_annotator(study: str, annotator: str, body: ReviewIn, request: Request):
    admin_for_change(request)
    st = _study(request, study)
    return queue.review_annotator(request.app.state.site.db, st.id, annotator, body.status)


# -- pages -----------------------------------------------------------------------------------------------------
@router.get("/admin", response_class=HTMLResponse, include_in_schema=False)
def admin_index(request: Request):
    a = current_admin(request, required=False)
    if a is None:
        response = render(request, "admin_login.html", error=None)
        if request.cookies.get(ADMIN_COOKIE):  # a session that has ended: the browser need not send it again
            response.delete_cookie(ADMIN_COOKIE, path="/")
        return response
    with request.app.state.site.db.read() as s:
        studies = _overviews(s)
        sessions = security.admin_session_count(s)
    return render(request, "admin_index.html", studies=studies, sessions=sessions, via_cookie=a.via_cookie,
                  csrf=request.app.state.site.keys().csrf(a.csrf_scope), outage=request.app.state.site.db.probe())


@router.post("/admin/login", include_in_schema=False)
async def admin_login(request: Request):
    form = await read_form(request)
    guard(request, "admin")
    site = request.app.state.site
    keys = site.keys()
    if not await in_thread(site.admin_token_ok, form.get("token", "").strip()):
        failed(request, "admin")
        return render(request, "admin_login.html", status_code=401, error="That admin token is not right.")
    sid, expires = await in_thread(site.db.run, security.start_admin_session)
    response = RedirectResponse("/admin", status_code=303)
    response.set_cookie(ADMIN_COOKIE, keys.admin_session_token(sid, expires), httponly=True, samesite="strict",
                        secure=is_https(request), max_age=security.ADMIN_TTL_S, path="/")
    return response


@router.post("/admin/logout", include_in_schema=False)
async def admin_logout(request: Request):
    """End this admin session on the server (a copy of its cookie is refused from now on)."""
    form = await read_form(request)
    a = admin_for_change(request, form.get("csrf_token"))
    if a.via_cookie:
        await in_thread(request.app.state.site.db.run, lambda s: security.end_admin_sessions(s, a.session_id))
    return _logged_out()


@router.post("/admin/logout-everywhere", include_in_schema=False)
async def admin_logout_everywhere(request: Request):
    """End every admin session (all browsers); the admin token itself stays valid (change it with
    ``ltrrie annotate init DB --admin-password``)."""
    form = await read_form(request)
    admin_for_change(request, form.get("csrf_token"))
    await in_thread(request.app.state.site.db.run, security.end_admin_sessions)
    return _logged_out()


def _logged_out() -> RedirectResponse:
    """Back to the admin page, the browser told to forget the session cookie."""
    response = RedirectResponse("/admin", status_code=303)
    response.delete_cookie(ADMIN_COOKIE, path="/")
    return response


@router.get("/admin/studies/{study}", response_class=HTMLResponse, include_in_schema=False)
def admin_study(study: str, request: Request, status: Optional[str] = None, page: int = 0):
    a = current_admin(request, required=False)
    if a is None:
        return RedirectResponse("/admin", status_code=303)
    st = _study(request, study)
    status = status if status in ("pending", "accepted", "rejected") else None
    page = max(0, min(page, 100000))
    per_page = 20
    with request.app.state.site.db.read() as s:
        overview = review.overview(s, st)
        result = review.study_qc(s, st)  # once for the page: the annotators' rows and the annotations' flags
        annotators = review.annotators(s, st, result)
        recent = review.annotation_rows(s, st, per_page, page * per_page, status, result=result, for_admin_page=True)
    return render(request, "admin_study.html", study=st, overview=overview, annotators=annotators, recent=recent,
                  status=status, page=page, per_page=per_page, csrf=request.app.state.site.keys().csrf(a.csrf_scope),
                  outage=request.app.state.site.db.probe())


@router.post("/admin/studies/{study}/annotations/{annotation_id}/review", include_in_schema=False)
async def admin_review_annotation(study: str, annotation_id: str, request: Request):
    return await _review_form(request, study, queue.review_annotation, annotation_id)


@router.post("/admin/studies/{study}/annotators/{annotator}/review", include_in_schema=False)
async def admin_review_annotator(study: str, annotator: str, request: Request):
    return await _review_form(request, study, queue.review_annotator, annotator, confirm_accepted=True)


async def _review_form(request: Request, study: str, review_fn, subject: str, confirm_accepted: bool = False):
    """The admin page's accept / reject form: ``review_fn(db, study id, subject, status)``, then back to the page
    (and the filter and page it was on). ``confirm_accepted``: rejecting an annotator who has accepted annotations
    asks first (a page saying how many it changes), until the form comes back with ``confirm=yes``."""
    form = await read_form(request)
    a = admin_for_change(request, form.get("csrf_token"))
    st = _study(request, study)
    if confirm_accepted and form.get("status") == "rejected" and form.get("confirm") != "yes":
        who = await in_thread(_annotator_row, request, st, subject)
        if who is not None and who["accepted"]:
            return render(request, "admin_confirm.html", study=st, who=who, back=_back(study, form),
                          action=str(request.url.path), back_status=form.get("back_status", ""),
                          back_page=form.get("back_page", ""), csrf=request.app.state.site.keys().csrf(a.csrf_scope))
    await in_thread(review_fn, request.app.state.site.db, st.id, subject, form.get("status", ""))
    return RedirectResponse(_back(study, form), status_code=303)


def _annotator_row(request: Request, st: Study, annotator: str) -> Optional[dict]:
    """The admin page's row of one annotator (by hash), None when there is none."""
    with request.app.state.site.db.read() as s:
        return next((r for r in review.annotators(s, st) if r["annotator"] == annotator), None)


def _back(study: str, form: dict) -> str:
    q = []
    if form.get("back_status") in ("pending", "accepted", "rejected"):
        q.append("status=" + form["back_status"])
    if re.fullmatch(r"[0-9]{1,6}", form.get("back_page", "")):
        q.append("page=" + form["back_page"])
    return f"/admin/studies/{quote(study)}" + ("?" + "&".join(q) if q else "")
