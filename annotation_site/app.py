"""The web app (FastAPI): server-rendered pages for annotators and the study owner, a JSON API with an OpenAPI
spec at ``/openapi.json`` (docs at ``/api/docs``), resized images.

Authentication
  Annotators: a signed session token (HMAC, expires) set as an HttpOnly cookie by the entry link, or sent as
  ``Authorization: Bearer`` by API clients. Requests authenticated by the cookie that change anything must carry
  the session's CSRF token (``X-CSRF-Token`` header or ``csrf_token`` form field) and, when the browser sends
  one, an Origin of this site.
  Study owner: the admin token (printed by ``ltrrie annotate init``) as ``Authorization: Bearer``, or a login on
  ``/admin`` that sets a signed cookie (with its own CSRF token).
"""
from __future__ import annotations

import os
import threading
import time
import unicodedata
from dataclasses import dataclass
from pathlib import Path
from typing import Optional
from urllib.parse import urlsplit

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from sqlalchemy import select
from starlette.exceptions import HTTPException as StarletteHTTPException

from annotation_site.db import Database, current_revision, head_revision, redact
from annotation_site.images import ImageCache
from annotation_site.models import Study, WorkSession
from annotation_site.queue import QueueError
from annotation_site.security import Keys, load_keys
from annotation_site.studies import merged_config

HERE = Path(__file__).resolve().parent
SESSION_COOKIE = "ltrrie_session"
ADMIN_COOKIE = "ltrrie_admin"
MAX_BODY_BYTES = 64 * 1024
DB_ENV = "LTRRIE_ANNOTATE_DB"


@dataclass
class Worker:
    session_id: str
    annotator_id: int
    study: Study
    via_cookie: bool

    @property
    def csrf_scope(self) -> str:
        return "w|" + self.session_id


class Site:
    """What every request needs: the database, the keys, caches."""

    def __init__(self, db: Database):
        self.db = db
        self.images = ImageCache()
        self._keys: Optional[Keys] = None
        self._keys_at = 0.0
        self._studies: dict = {}
        self._sessions: dict[str, tuple[int, int]] = {}
        self._lock = threading.Lock()

    def keys(self) -> Keys:
        if self._keys is None or time.monotonic() - self._keys_at > 10:
            keys = self.db.run(load_keys)
            self._keys, self._keys_at = keys, time.monotonic()
        return self._keys

    def study(self, name_or_id) -> Optional[Study]:
        """A study by name or id (cached for two seconds, so `annotate init` changes reach a running server)."""
        hit = self._studies.get(name_or_id)
        if hit and time.monotonic() - hit[0] < 2.0:
            return hit[1]
        with self.db.read() as s:
            if isinstance(name_or_id, int):
                study = s.get(Study, name_or_id)
            else:
                study = s.scalar(select(Study).where(Study.name == name_or_id)) if len(name_or_id) <= 64 else None
        with self._lock:
            if len(self._studies) > 10_000:  # names nobody has (404s) must not pile up
                self._studies.clear()
            self._studies[name_or_id] = (time.monotonic(), study)
        return study

    def session_owner(self, session_id: str) -> Optional[tuple[int, int]]:
        """(annotator id, study id) of a session; never changes, so cached for good."""
        hit = self._sessions.get(session_id)
        if hit:
            return hit
        with self.db.read() as s:
            ws = s.get(WorkSession, session_id)
            if ws is None:
                return None
            hit = (ws.annotator_id, ws.study_id)
        with self._lock:
            if len(self._sessions) > 100_000:
                self._sessions.clear()
            self._sessions[session_id] = hit
        return hit


# -- request helpers -------------------------------------------------------------------------------------------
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
    host = request.headers.get("host", "")
    return urlsplit(origin).netloc == host


def current_worker(request: Request, required: bool = True) -> Optional[Worker]:
    site: Site = request.app.state.site
    token = bearer(request)
    via_cookie = token is None
    if via_cookie:
        token = request.cookies.get(SESSION_COOKIE)
    payload = site.keys().verify(token, "w")
    owner = site.session_owner(payload["sid"]) if payload and isinstance(payload.get("sid"), str) else None
    if owner is None:
        if not required:
            return None
        raise QueueError(401, "bad_session", "no valid session: the token is missing, forged or expired; open your "
                                             "study link again")
    study = site.study(owner[1])
    return Worker(payload["sid"], owner[0], study, via_cookie)


def check_csrf(request: Request, scope: str, form_token: Optional[str] = None) -> None:
    site: Site = request.app.state.site
    sent = request.headers.get("x-csrf-token") or form_token
    if not sent or not isinstance(sent, str) or sent != site.keys().csrf(scope) or not same_origin(request):
        raise QueueError(403, "csrf", "this request did not come from the site's own page (missing or wrong CSRF "
                                      "token); reload the page and try again")


def worker_for_change(request: Request, form_token: Optional[str] = None) -> Worker:
    w = current_worker(request)
    if w.via_cookie:
        check_csrf(request, w.csrf_scope, form_token)
    return w


CONTROL_OK = {"\n", "\t"}


def clean_instruction(text, study: Study) -> str:
    """The instruction as stored: NFC, newlines normalised, trimmed; a clear 422 for what can't be stored."""
    if not isinstance(text, str):
        raise QueueError(422, "bad_instruction", "the instruction must be text")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise QueueError(422, "bad_instruction", "the instruction is not valid Unicode text") from None
    text = unicodedata.normalize("NFC", text.replace("\r\n", "\n").replace("\r", "\n")).strip()
    bad = next((c for c in text if unicodedata.category(c) == "Cc" and c not in CONTROL_OK), None)
    if bad is not None:
        raise QueueError(422, "bad_instruction", f"the instruction contains a control character (U+{ord(bad):04X})")
    cfg = merged_config(study.config)
    if len(text) < max(1, int(cfg["min_chars"])):
        raise QueueError(422, "empty_instruction" if not text else "short_instruction",
                         "please write an instruction" if not text else
                         f"the instruction must have at least {cfg['min_chars']} characters")
    if len(text) > int(cfg["max_chars"]):
        raise QueueError(422, "long_instruction", f"the instruction is {len(text)} characters long; at most "
                                                  f"{cfg['max_chars']} are accepted")
    return text


# -- middleware ------------------------------------------------------------------------------------------------
class BodyLimit:
    """Refuse request bodies over ``limit`` bytes with 413 before the app reads them (chunked ones included)."""

    def __init__(self, app, limit: int = MAX_BODY_BYTES):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        send = _with_headers(scope, send)
        if scope["method"] in ("GET", "HEAD", "OPTIONS"):
            return await self.app(scope, receive, send)
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            return await _too_large(send, self.limit)
        chunks, total, more = [], 0, True
        while more:
            msg = await receive()
            if msg["type"] == "http.disconnect":
                return
            chunks.append(msg.get("body", b""))
            total += len(chunks[-1])
            if total > self.limit:
                return await _too_large(send, self.limit)
            more = msg.get("more_body", False)
        body = b"".join(chunks)
        sent = False

        async def replay():
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)


_NO_STORE = ("/api/", "/task", "/admin", "/done", "/s/", "/i/", "/next")
_SECURITY = [(k.lower().encode(), v.encode()) for k, v in {
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; "
                               "frame-ancestors 'self' https://*.mturk.com https://*.amazon.com",
}.items()]


def _with_headers(scope, send):
    """Security headers on every response; no-store on pages and API answers (images and static files cache)."""
    extra = list(_SECURITY)
    if scope.get("path", "").startswith(_NO_STORE):
        extra.append((b"cache-control", b"no-store"))

    async def wrapped(message):
        if message["type"] == "http.response.start":
            have = {k.lower() for k, _ in message.get("headers", [])}
            message["headers"] = list(message.get("headers", [])) + [(k, v) for k, v in extra if k not in have]
        await send(message)

    return wrapped


async def _too_large(send, limit: int):
    import json

    data = json.dumps({"error": "too_large", "detail": f"request body over the limit of {limit} bytes"}).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(data)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": data})


class CachedStatic(StaticFiles):
    async def get_response(self, path, scope):
        response = await super().get_response(path, scope)
        if response.status_code == 200:
            response.headers["Cache-Control"] = "public, max-age=3600"
        return response


def static_version() -> str:
    import hashlib

    h = hashlib.sha1()
    for p in sorted((HERE / "static").iterdir()):
        h.update(p.read_bytes())
    return h.hexdigest()[:10]


# -- the app ---------------------------------------------------------------------------------------------------
def create_app(db: str | Database) -> FastAPI:
    database = db if isinstance(db, Database) else Database(db)
    rev, head = current_revision(database), head_revision()
    if rev != head:
        raise RuntimeError(f"database {redact(database.url)} is at schema revision {rev}, not {head}: run "
                           "`ltrrie annotate init DB` (it migrates)")
    app = FastAPI(title="ltrrie annotation site", version="1", docs_url="/api/docs", redoc_url=None,
                  openapi_url="/openapi.json",
                  description="Crowd workers write carry instructions for image pairs. Annotator endpoints take "
                              "the session token from POST /api/v1/sessions as a Bearer token; admin endpoints "
                              "take the admin token.")
    app.state.site = Site(database)
    app.state.site.keys()
    templates = Jinja2Templates(directory=str(HERE / "templates"))
    templates.env.globals["static_v"] = static_version()
    app.state.templates = templates

    def wants_json(request: Request) -> bool:
        return request.url.path.startswith("/api/") or request.url.path == "/openapi.json"

    @app.exception_handler(QueueError)
    async def queue_error(request: Request, exc: QueueError):
        if wants_json(request):
            return JSONResponse({"error": exc.code, "detail": exc.detail, **exc.extra}, status_code=exc.status)
        return error_page(request, exc.status, exc.detail)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        if wants_json(request):
            return JSONResponse({"error": "http_" + str(exc.status_code), "detail": str(exc.detail)},
                                status_code=exc.status_code, headers=getattr(exc, "headers", None))
        return error_page(request, exc.status_code, "Page not found." if exc.status_code == 404 else str(exc.detail))

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        if wants_json(request):
            return JSONResponse({"error": "invalid_request", "detail": _summary(errors), "errors": errors},
                                status_code=422)
        return error_page(request, 422 if request.method != "GET" else 404, _summary(errors))

    def error_page(request: Request, status: int, message: str):
        return templates.TemplateResponse(request, "error.html", {"status": status, "message": message},
                                          status_code=status)

    app.state.error_page = error_page
    app.mount("/static", CachedStatic(directory=str(HERE / "static")), name="static")
    from annotation_site import routes_admin, routes_api, routes_pages

    app.include_router(routes_api.router)
    app.include_router(routes_pages.router)
    app.include_router(routes_admin.router)
    app.add_middleware(BodyLimit)
    return app


def _summary(errors: list[dict]) -> str:
    if not errors:
        return "invalid request"
    e = errors[0]
    loc = ".".join(str(x) for x in e["loc"] if x != "body")
    return f"{loc}: {e['msg']}" if loc else e["msg"]


def create_app_from_env():
    """Factory for ``uvicorn --factory`` (several workers): the database comes from $LTRRIE_ANNOTATE_DB."""
    db = os.environ.get(DB_ENV)
    if not db:
        raise RuntimeError(f"set {DB_ENV} to the database path or URL")
    return create_app(db)
