"""The web app (FastAPI): server-rendered pages for annotators and the study owner, a JSON API with an OpenAPI
spec at ``/openapi.json`` (docs at ``/api/docs``), resized images.

``create_app`` builds it: the routers (``routes_api``, ``routes_pages``, ``routes_admin``, ``routes_docs``),
the error handlers (every refusal is the site's error answer: ``{"error", "detail"}`` JSON on the API, the error
page elsewhere) and the middleware (:mod:`annotation_site.middleware`). Who may do what is in
:mod:`annotation_site.auth`.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Optional

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from starlette.exceptions import HTTPException as StarletteHTTPException

from annotation_site import routes_admin, routes_api, routes_docs, routes_pages
from annotation_site.auth import AuthError
from annotation_site.db import Database, current_revision, head_revision, redact
from annotation_site.limits import FailureLimiter
from annotation_site.middleware import BodyLimit, CatchAll, SecurityHeaders
from annotation_site.queue import QueueError
from annotation_site.site import Site
from annotation_site.studies import lease_max_seconds
from annotation_site.views import duration, utc
from annotation_site.web import error_response, wants_json

HERE = Path(__file__).resolve().parent
DB_ENV = "LTRRIE_ANNOTATE_DB"


class CachedStatic(StaticFiles):
    async def get_response(self, path, scope):
        response = await super().get_response(path, scope)
        if response.status_code == 200:
            response.headers["Cache-Control"] = "public, max-age=3600"
        return response


def static_version() -> str:
    h = hashlib.sha1()
    for p in sorted((HERE / "static").iterdir()):
        h.update(p.read_bytes())
    return h.hexdigest()[:10]


def create_app(db: str | Database, limiter: Optional[FailureLimiter] = None) -> FastAPI:
    database = db if isinstance(db, Database) else Database(db)
    rev, head = current_revision(database), head_revision()
    if rev != head:
        raise RuntimeError(f"database {redact(database.url)} is at schema revision {rev}, not {head}: run "
                           "`ltrrie annotate init DB` (it migrates)")
    app = FastAPI(title="ltrrie annotation site", version="1", docs_url=None, redoc_url=None,
                  openapi_url="/openapi.json",
                  description="Crowd workers write carry instructions for image pairs. Annotator endpoints take "
                              "the session token from POST /api/v1/sessions as a Bearer token; admin endpoints "
                              "take the admin token. Failed tokens are limited per client address (429 with "
                              "Retry-After).")
    app.state.site = Site(database, limiter or FailureLimiter.from_env())
    app.state.site.keys()
    templates = Jinja2Templates(directory=str(HERE / "templates"))
    templates.env.globals["static_v"] = static_version()
    templates.env.globals["lease_max_seconds"] = lease_max_seconds
    templates.env.filters["duration"] = duration
    templates.env.filters["utc"] = utc
    app.state.templates = templates

    def answer(request: Request, status: int, code: str, detail: str, extra: Optional[dict] = None,
               headers: Optional[dict] = None):
        return error_response(templates, request.url.path, status, code, detail, extra, headers)

    @app.exception_handler(QueueError)
    async def queue_error(request: Request, exc: QueueError):
        response = answer(request, exc.status, exc.code, exc.detail, exc.extra, getattr(exc, "headers", None))
        if isinstance(exc, AuthError) and exc.clear_cookie:
            response.delete_cookie(exc.clear_cookie, path="/")
        return response

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        html_404 = exc.status_code == 404 and not wants_json(request.url.path)
        detail = "Page not found." if html_404 else str(exc.detail)
        return answer(request, exc.status_code, "http_" + str(exc.status_code), detail,
                      headers=getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        status = 422 if request.method != "GET" or request.url.path.startswith("/api/") else 404
        return answer(request, status, "invalid_request", _summary(errors), {"errors": errors})

    app.mount("/static", CachedStatic(directory=str(HERE / "static")), name="static")
    for module in (routes_api, routes_pages, routes_admin, routes_docs):
        app.include_router(module.router)
    # the last added runs first: SecurityHeaders(CatchAll(BodyLimit(app)))
    app.add_middleware(BodyLimit)
    app.add_middleware(CatchAll)
    app.add_middleware(SecurityHeaders)
    return app


def _summary(errors: list[dict]) -> str:
    if not errors:
        return "invalid request"
    e = errors[0]
    loc = ".".join(str(x) for x in e["loc"] if x != "body")
    return f"{loc}: {e['msg']}" if loc else e["msg"]


def create_app_from_env():
    """Factory for ``uvicorn --factory`` (several workers): the database comes from $LTRRIE_ANNOTATE_DB, the
    failed-authentication limit from $LTRRIE_AUTH_FAILURES / $LTRRIE_AUTH_WINDOW."""
    db = os.environ.get(DB_ENV)
    if not db:
        raise RuntimeError(f"set {DB_ENV} to the database path or URL")
    return create_app(db)
