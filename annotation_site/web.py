"""Helpers every route module uses: pages, the site's error answers (JSON for the API, an HTML page
otherwise), form bodies, values read from forms, the instruction as stored."""
from __future__ import annotations

import re
import unicodedata
from typing import Optional
from urllib.parse import parse_qsl

from fastapi import Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from annotation_site.db import Outage
from annotation_site.models import Study
from annotation_site.queue import QueueError
from annotation_site.studies import merged_config

MAX_FORM_FIELDS = 40


class ErrorOut(BaseModel):
    error: str = Field(description="a short code")
    detail: str = Field(description="what was wrong, for a person")


# the error answers every API route documents (429: too many failed tokens from this address, see limits; 503:
# the database is unavailable for a while, see unavailable_response)
ERRORS = {s: {"model": ErrorOut} for s in (400, 401, 403, 404, 409, 413, 422, 429, 503)}


def render(request: Request, name: str, status_code: int = 200, **ctx) -> HTMLResponse:
    return request.app.state.templates.TemplateResponse(request, name, ctx, status_code=status_code)


def wants_json(path: str) -> bool:
    return path.startswith("/api/") or path == "/openapi.json"


def error_response(templates, path: str, status: int, code: str, detail: str, extra: Optional[dict] = None,
                   headers: Optional[dict] = None, **page) -> Response:
    """The site's error answer: ``{"error": code, "detail": ...}`` on the API, the error page elsewhere (``page``:
    more of its template's values). Built from the template alone (no request), so the last-resort handler of the
    middleware can use it too."""
    if wants_json(path):
        return JSONResponse({"error": code, "detail": detail, **(extra or {})}, status_code=status, headers=headers)
    html = templates.get_template("error.html").render(status=status, message=detail, **page)
    return HTMLResponse(html, status_code=status, headers=headers)


def unavailable_response(templates, path: str, method: str, outage: Outage, form: Optional[dict] = None) -> Response:
    """503 with ``Retry-After`` while the database is unavailable (a full disk, a server restarting): nothing of
    the request was stored, and the same request may be sent again (claims and keyed submissions are idempotent).
    The page of a GET reloads itself after the wait; the page of a form post (``form``: its fields) holds the form
    again, the text in it, to send once more."""
    wait = outage.retry_after
    if wants_json(path):
        detail = (f"the database is unavailable for a moment ({outage.summary}): nothing was stored; send the same "
                  f"request again after {wait} s")
    else:
        detail = ("The server is busy for a moment: its database is unavailable. Nothing you saved before is lost"
                  + ("; your text is kept below: send it again in a few seconds." if form else
                     "; this page tries again by itself in a few seconds."))
    return error_response(templates, path, 503, "database_unavailable", detail,
                          {"reason": outage.kind, "retry_after": wait}, {"Retry-After": str(wait)},
                          refresh=wait if method in ("GET", "HEAD") else None,
                          resend={"action": path, "fields": form} if form else None)


async def read_form(request: Request) -> dict:
    """An application/x-www-form-urlencoded body as a dict; 400 when it is not UTF-8 form encoding."""
    body = await request.body()
    try:
        return dict(parse_qsl(body.decode("ascii"), keep_blank_values=True, encoding="utf-8", errors="strict",
                              max_num_fields=MAX_FORM_FIELDS))
    except (UnicodeDecodeError, ValueError):
        raise QueueError(400, "bad_form", "the form data is not valid UTF-8 form encoding") from None


async def in_thread(fn, *args):
    return await run_in_threadpool(fn, *args)


_ASCII_INT = re.compile(r"[0-9]{1,6}")
_ASCII_NUMBER = re.compile(r"[-+]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][-+]?[0-9]{1,3})?")


def form_index(form: dict, name: str) -> Optional[int]:
    """A small non-negative number from a form field, ASCII digits only ("²" and other Unicode digits, which
    ``str.isdigit`` accepts, are refused); None when the field is empty."""
    raw = form.get(name, "").strip()
    if not raw:
        return None
    if not _ASCII_INT.fullmatch(raw):
        raise QueueError(422, "bad_candidate", f"{name}: expected a candidate number (digits 0-9)")
    return int(raw)


def form_box(form: dict, name: str) -> Optional[list[float]]:
    """Four finite numbers ``x0,y0,x1,y1`` from a form field; None when the field is empty."""
    raw = form.get(name, "").strip()
    if not raw:
        return None
    parts = raw.split(",")
    if len(parts) != 4 or not all(_ASCII_NUMBER.fullmatch(p.strip()) for p in parts):
        raise QueueError(422, "bad_box", f"{name}: expected four numbers x0,y0,x1,y1")
    return [float(p) for p in parts]


CONTROL_OK = {"\n", "\t"}


def clean_instruction(text, study: Study) -> str:
    """The instruction as stored: NFC, newlines normalised, trimmed; a clear 422 for what can't be stored."""
    if not isinstance(text, str):
        raise QueueError(422, "bad_instruction", "The instruction must be text.")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise QueueError(422, "bad_instruction", "The instruction is not valid Unicode text.") from None
    text = unicodedata.normalize("NFC", text.replace("\r\n", "\n").replace("\r", "\n")).strip()
    bad = next((c for c in text if unicodedata.category(c) == "Cc" and c not in CONTROL_OK), None)
    if bad is not None:
        raise QueueError(422, "bad_instruction", f"The instruction contains a control character (U+{ord(bad):04X}); please remove it.")
    cfg = merged_config(study.config)
    if len(text) < max(1, int(cfg["min_chars"])):
        raise QueueError(422, "empty_instruction" if not text else "short_instruction",
                         "Please write an instruction." if not text else
                         f"The instruction must have at least {cfg['min_chars']} characters.")
    if len(text) > int(cfg["max_chars"]):
        raise QueueError(422, "long_instruction", f"The instruction is {len(text)} characters long; at most "
                                                  f"{cfg['max_chars']} are accepted.")
    return text

