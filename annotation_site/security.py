"""Ids, signed tokens, CSRF tokens and the salted annotator hash. Secrets live in the database (site_settings),
created on first use, so every server process of one database agrees on them."""
from __future__ import annotations

import base64
import hashlib
import hmac
import json
import re
import secrets
import time
from typing import Optional

from sqlalchemy import func, select, update

from annotation_site.models import AdminSession, SiteSetting

SESSION_TTL_S = 7 * 24 * 3600
ADMIN_TTL_S = 12 * 3600


def new_id() -> str:
    return secrets.token_hex(16)


_ID = re.compile(r"[0-9a-f]{32}")
_ANNOTATOR = re.compile(r"[0-9a-f]{20}")


def is_id(value) -> bool:
    """Whether ``value`` looks like an id ``new_id`` makes (task, annotation, session ids): anything else (a NUL,
    which PostgreSQL refuses in text, included) is known to name nothing without asking the database."""
    return isinstance(value, str) and _ID.fullmatch(value) is not None


def is_annotator_hash(value) -> bool:
    return isinstance(value, str) and _ANNOTATOR.fullmatch(value) is not None


def sha256_hex(s: str) -> str:
    return hashlib.sha256(s.encode("utf-8", "surrogatepass")).hexdigest()


class Keys:
    """The site's HMAC key and annotator salt (they never change; the admin token does, see
    ``check_admin_token``)."""

    def __init__(self, secret: str, salt: str):
        self._key = bytes.fromhex(secret)
        self.salt = salt

    # -- signed tokens -------------------------------------------------------------------------------------------
    def sign(self, payload: dict) -> str:
        body = base64.urlsafe_b64encode(json.dumps(payload, separators=(",", ":")).encode()).rstrip(b"=").decode()
        return f"{body}.{self._mac(body)}"

    def verify(self, token: Optional[str], kind: str, now: Optional[float] = None) -> Optional[dict]:
        """The payload of a token of ``kind`` signed by this site and not expired; None otherwise (a token that
        is not ASCII, as a header or cookie may carry, included)."""
        if not token or not isinstance(token, str) or len(token) > 2048 or token.count(".") != 1 \
                or not token.isascii():
            return None
        body, mac = token.split(".")
        if not hmac.compare_digest(mac.encode(), self._mac(body).encode()):
            return None
        try:
            payload = json.loads(base64.urlsafe_b64decode(body + "=" * (-len(body) % 4)))
        except (ValueError, UnicodeDecodeError):
            return None
        if not isinstance(payload, dict) or payload.get("k") != kind:
            return None
        if float(payload.get("exp", 0)) < (time.time() if now is None else now):
            return None
        return payload

    def session_token(self, session_id: str, ttl: float = SESSION_TTL_S) -> str:
        return self.sign({"k": "w", "sid": session_id, "exp": int(time.time() + ttl)})

    def admin_session_token(self, session_id: str, expires_at: float) -> str:
        return self.sign({"k": "a", "sid": session_id, "exp": int(expires_at)})

    def csrf(self, scope: str) -> str:
        return self._mac("csrf|" + scope)

    # -- annotator identity --------------------------------------------------------------------------------------
    def annotator_hash(self, platform: str, platform_id: str) -> str:
        """Stable for one database (its salt), never reversible to the platform id."""
        return hashlib.sha256(f"{self.salt}|{platform}|{platform_id}".encode()).hexdigest()[:20]

    def _mac(self, s: str) -> str:
        return hmac.new(self._key, s.encode(), hashlib.sha256).hexdigest()[:40]


def load_keys(session, create: bool = True) -> Keys:
    values = {r.key: r.value for r in session.scalars(select(SiteSetting))}
    if create:
        for key, make in (("secret", lambda: secrets.token_hex(32)), ("salt", lambda: secrets.token_hex(16))):
            if key not in values:
                values[key] = make()
                session.add(SiteSetting(key=key, value=values[key]))
    return Keys(values["secret"], values["salt"])


def set_admin_token(session, token: str) -> None:
    row = session.get(SiteSetting, "admin_token_sha256")
    if row is None:
        session.add(SiteSetting(key="admin_token_sha256", value=sha256_hex(token)))
    elif row.value != sha256_hex(token):
        row.value = sha256_hex(token)
        end_admin_sessions(session)  # a new token: whoever logged in with the old one is out


def check_admin_token(session, token: Optional[str]) -> bool:
    """Whether ``token`` is the admin token now (read from the database, not from cached keys, so a new
    ``--admin-password`` refuses the old one at once in every server process)."""
    row = session.get(SiteSetting, "admin_token_sha256")
    if not token or row is None:
        return False
    return hmac.compare_digest(sha256_hex(token).encode(), row.value.encode())


def has_admin_token(session) -> bool:
    return session.get(SiteSetting, "admin_token_sha256") is not None


# -- admin sessions ----------------------------------------------------------------------------------------------
def start_admin_session(session, ttl: float = ADMIN_TTL_S) -> tuple[str, float]:
    """A new admin session: (id, expiry). Sessions that ended or expired a day ago are deleted meanwhile."""
    now = time.time()
    session.execute(AdminSession.__table__.delete().where(
        func.coalesce(AdminSession.ended_at, AdminSession.expires_at) < now - 86400))
    sid = new_id()
    session.add(AdminSession(id=sid, created_at=now, expires_at=now + ttl))
    return sid, now + ttl


def admin_session_active(session, session_id: str) -> bool:
    row = session.get(AdminSession, session_id) if is_id(session_id) else None
    return row is not None and row.ended_at is None and row.expires_at > time.time()


def end_admin_sessions(session, session_id: Optional[str] = None) -> int:
    """End one admin session, or all of them (``session_id`` None); how many were live."""
    now = time.time()
    q = update(AdminSession).where(AdminSession.ended_at.is_(None), AdminSession.expires_at > now)
    if session_id is not None:
        q = q.where(AdminSession.id == session_id)
    return session.execute(q.values(ended_at=now)).rowcount or 0


def admin_session_count(session) -> int:
    """Admin sessions live now (browsers logged in to /admin)."""
    return session.scalar(select(func.count()).select_from(AdminSession).where(
        AdminSession.ended_at.is_(None), AdminSession.expires_at > time.time())) or 0
