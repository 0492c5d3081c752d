"""ASGI middleware of the app, outermost first:

- ``SecurityHeaders``: CSP, nosniff, Referrer-Policy on every response (errors, 413s and last-resort 500s
  included) and ``Cache-Control: no-store`` on pages and API answers; a route that sets its own header keeps it.
  Only the worker's pages (``FRAMED``) may be framed, by MTurk's sites (an ExternalQuestion HIT); everything else
  says ``frame-ancestors 'none'`` and ``X-Frame-Options: DENY``.
- ``CatchAll``: an exception no handler took becomes the site's 500 answer (JSON on the API, the error page
  elsewhere), logged with its traceback, and the keep-alive connection stays usable (an exception that reaches
  the server would make it drop the connection). A database that is unavailable for a while (a full disk, a
  server restarting: :func:`annotation_site.db.outage_of`) is the site's 503 with ``Retry-After`` instead,
  logged in one line.
- ``BodyLimit``: request bodies over 64 KiB are refused with 413 before the app reads them (chunked ones too).
"""
from __future__ import annotations

import json
import logging

from annotation_site.db import outage_of
from annotation_site.web import error_response, unavailable_response

MAX_BODY_BYTES = 64 * 1024
CSP_BASE = ("default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; object-src 'none'; "
            "base-uri 'self'; ")
# MTurk shows an ExternalQuestion HIT in a frame on its own sites: the pages of the worker's way through a study
# (entry link, instructions, tasks, completion) may be framed there, nothing else anywhere
FRAMED = ("/s/", "/task", "/next", "/done")
CSP_FRAMED = CSP_BASE + "frame-ancestors 'self' https://*.mturk.com"
CSP = CSP_BASE + "frame-ancestors 'none'"
SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "same-origin",
}
NO_STORE = ("/api/", "/task", "/admin", "/done", "/s/", "/i/", "/next", "/openapi.json")

log = logging.getLogger("annotation_site")


class SecurityHeaders:
    def __init__(self, app):
        self.app = app
        self.headers = [(k.lower().encode(), v.encode()) for k, v in SECURITY_HEADERS.items()]

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        extra = list(self.headers)
        path = scope.get("path", "")
        if path.startswith(FRAMED):
            extra.append((b"content-security-policy", CSP_FRAMED.encode()))
        else:
            extra += [(b"content-security-policy", CSP.encode()), (b"x-frame-options", b"DENY")]
        if path.startswith(NO_STORE):
            extra.append((b"cache-control", b"no-store"))

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                have = {k.lower() for k, _ in headers}
                message["headers"] = headers + [(k, v) for k, v in extra if k not in have]
            await send(message)

        return await self.app(scope, receive, send_with_headers)


class CatchAll:
    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        started = False

        async def tracking_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as e:  # noqa: BLE001 - the last resort: every other error has its handler
            outage = outage_of(e)
            if outage is not None:
                log.warning("database unavailable on %s %s: %s: %s", scope.get("method"), scope.get("path"),
                            outage.kind, outage.detail)
            else:
                log.exception("unhandled error on %s %s", scope.get("method"), scope.get("path"))
            if started:  # part of an answer went out: nothing sensible can follow it on this connection
                raise
            templates, path = scope["app"].state.templates, scope.get("path", "")
            if outage is not None:
                response = unavailable_response(templates, path, scope.get("method", ""), outage)
            else:
                response = error_response(templates, path, 500, "server_error",
                                          "something went wrong on the server; please try again in a moment")
            await response(scope, receive, send)


class BodyLimit:
    def __init__(self, app, limit: int = MAX_BODY_BYTES):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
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


async def _too_large(send, limit: int):
    """413, and the connection closed: the rest of the body is never read, so nothing else can follow on it."""
    data = json.dumps({"error": "too_large", "detail": f"request body over the limit of {limit} bytes"}).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(data)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": data})
