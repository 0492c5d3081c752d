"""Who is asking: annotators (a signed session token as cookie or Bearer), the study owner (the admin token as
Bearer, or a revocable admin session cookie), invite tokens; CSRF and Origin checks for cookie requests; the
limit on failed attempts per client address (:mod:`annotation_site.limits`).

Annotators: a signed session token (HMAC, expires) set as an HttpOnly cookie by the entry link, or sent as
``Authorization: Bearer`` by API clients. Requests authenticated by the cookie that change anything must carry
the session's CSRF token (``X-CSRF-Token`` header or ``csrf_token`` form field) and, when the browser sends one,
an Origin of this site.
Study owner: the admin token (printed by ``ltrrie annotate init``) as ``Authorization: Bearer``, or a login on
``/admin`` that starts an admin session (a row in ``admin_sessions``, named by a signed cookie, with its own CSRF
token); logging out ends that session on the server, "log out everywhere" ends all of them.
"""
from __future__ import annotations

import hmac
from dataclasses import dataclass
from typing import Optional
from urllib.parse import urlsplit

from fastapi import Request
from sqlalchemy import select

from annotation_site.models import Invite, Study
from annotation_site.queue import QueueError
from annotation_site.security import sha256_hex
from annotation_site.site import ADMIN_COOKIE, SESSION_COOKIE, Site


class AuthError(QueueError):
    """A refused credential; ``clear_cookie`` names a cookie the answer deletes (a stale one the browser keeps
    sending would only add failures)."""

    def __init__(self, status: int, code: str, detail: str, clear_cookie: Optional[str] = None,
                 headers: Optional[dict] = None):
        super().__init__(status, code, detail)
        self.clear_cookie, self.headers = clear_cookie, headers or {}


def site_of(request: Request) -> Site:
    return request.app.state.site


def client_address(request: Request) -> str:
    """The peer address (uvicorn puts a trusted proxy's X-Forwarded-For here; by default only from 127.0.0.1)."""
    return request.client.host if request.client else "unknown"


def guard(request: Request, kind: str) -> None:
    """429 with Retry-After when this address has had too many failed ``kind`` credentials lately."""
    wait = site_of(request).limiter.retry_after(kind, client_address(request))
    if wait is not None:
        raise AuthError(429, "too_many_failures", f"There were too many failed attempts from your address; please try again in "
                                                  f"{wait} s", headers={"Retry-After": str(wait)})


def failed(request: Request, kind: str) -> None:
    site_of(request).limiter.failed(kind, client_address(request))


def bearer(request: Request) -> Optional[str]:
    auth = request.headers.get("authorization", "")
    if auth[:7].lower() == "bearer ":
        return auth[7:].strip()
    return None


def is_https(request: Request) -> bool:
    return request.url.scheme == "https" or request.headers.get("x-forwarded-proto") == "https"


def same_origin(request: Request) -> bool:
    origin = request.headers.get("origin") or request.headers.get("referer")
    if not origin or origin == "null":
        return origin is None
    try:
        netloc = urlsplit(origin).netloc
    except ValueError:  # e.g. "http://[::1" (an unclosed IPv6 bracket)
        return False
    return netloc == request.headers.get("host", "")


def check_csrf(request: Request, scope: str, form_token: Optional[str] = None) -> None:
    sent = request.headers.get("x-csrf-token") or form_token
    want = site_of(request).keys().csrf(scope)
    if not (isinstance(sent, str) and sent.isascii() and hmac.compare_digest(sent.encode(), want.encode())
            and same_origin(request)):
        raise QueueError(403, "csrf", "This request did not come from the site's own page (a missing or wrong CSRF "
                                      "token); reload the page and try again")


# -- annotators ------------------------------------------------------------------------------------------------
@dataclass
class Worker:
    session_id: str
    annotator_id: int
    study: Study
    via_cookie: bool

    @property
    def csrf_scope(self) -> str:
        return "w|" + self.session_id


def current_worker(request: Request) -> Worker:
    site = site_of(request)
    token = bearer(request)
    via_cookie = token is None
    if via_cookie:
        token = request.cookies.get(SESSION_COOKIE)
    if token:
        guard(request, "worker")
        payload = site.keys().verify(token, "w")
        sid = payload.get("sid") if payload else None
        owner = site.session_owner(sid) if isinstance(sid, str) else None
        if owner is not None:
            return Worker(sid, owner[0], site.study(owner[1]), via_cookie)
        failed(request, "worker")
    raise AuthError(401, "bad_session", "Your session has ended or this link is not complete. Please open "
                                        "your study link again.", clear_cookie=SESSION_COOKIE if via_cookie and token else None)


def worker_for_change(request: Request, form_token: Optional[str] = None) -> Worker:
    w = current_worker(request)
    if w.via_cookie:
        check_csrf(request, w.csrf_scope, form_token)
    return w


def invite_study(request: Request, token: str) -> Optional[Study]:
    """The study an invite token belongs to; None (a counted failure) when it is no invite of this site."""
    guard(request, "invite")
    study = None
    if token and len(token) <= 200:
        site = site_of(request)
        with site.db.read() as s:
            sid = s.scalar(select(Invite.study_id).where(Invite.token_hash == sha256_hex(token)))
        study = site.study(sid) if sid is not None else None
    if study is None:
        failed(request, "invite")
    return study


# -- the study owner -------------------------------------------------------------------------------------------
@dataclass
class Admin:
    via_cookie: bool
    session_id: str = ""

    @property
    def csrf_scope(self) -> str:
        return "a|" + self.session_id


def current_admin(request: Request, required: bool = True) -> Optional[Admin]:
    """The admin, by Bearer admin token or admin session cookie. A wrong token or a cookie of an ended session is
    a counted failure; with ``required`` it is 401, else None (the login page)."""
    site = site_of(request)
    token = bearer(request)
    cookie = request.cookies.get(ADMIN_COOKIE) if token is None else None
    if token:
        guard(request, "admin")
        if site.admin_token_ok(token):
            return Admin(False)
        failed(request, "admin")
    elif cookie:
        guard(request, "admin")
        payload = site.keys().verify(cookie, "a")
        sid = payload.get("sid") if payload else None
        if isinstance(sid, str) and site.admin_session_active(sid):
            return Admin(True, sid)
        failed(request, "admin")
    if required:
        raise AuthError(401, "not_admin", "admin token missing or wrong, or the admin session has ended",
                        clear_cookie=ADMIN_COOKIE if cookie else None)
    return None


def admin_for_change(request: Request, form_token: Optional[str] = None) -> Admin:
    a = current_admin(request)
    if a.via_cookie:
        check_csrf(request, a.csrf_scope, form_token)
    return a
