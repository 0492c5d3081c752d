"""What every request of one server process shares: the database, the keys, small caches, the failed-login
limiter. One ``Site`` per app (``app.state.site``)."""
from __future__ import annotations

import threading
import time
from typing import Optional

from sqlalchemy import select

from annotation_site import security
from annotation_site.db import Database
from annotation_site.images import ImageCache
from annotation_site.limits import FailureLimiter
from annotation_site.models import Study, WorkSession
from annotation_site.security import Keys
from annotation_site.studies import STUDY_NAME

SESSION_COOKIE = "ltrrie_session"
ADMIN_COOKIE = "ltrrie_admin"


class Site:
    def __init__(self, db: Database, limiter: Optional[FailureLimiter] = None):
        self.db = db
        self.images = ImageCache()
        self.limiter = limiter or FailureLimiter()
        self._keys: Optional[Keys] = None
        self._keys_at = 0.0
        self._studies: dict = {}
        self._sessions: dict[str, tuple[int, int]] = {}
        self._lock = threading.Lock()

    def keys(self) -> Keys:
        if self._keys is None or time.monotonic() - self._keys_at > 10:
            keys = self.db.run(security.load_keys)
            self._keys, self._keys_at = keys, time.monotonic()
        return self._keys

    def study(self, name_or_id) -> Optional[Study]:
        """A study by name or id (cached for two seconds, so `annotate init` changes reach a running server).
        A name that no study can have (see ``STUDY_NAME``) is None without a database look-up."""
        if isinstance(name_or_id, str) and not STUDY_NAME.match(name_or_id):
            return None
        hit = self._studies.get(name_or_id)
        if hit and time.monotonic() - hit[0] < 2.0:
            return hit[1]
        with self.db.read() as s:
            if isinstance(name_or_id, int):
                study = s.get(Study, name_or_id)
            else:
                study = s.scalar(select(Study).where(Study.name == name_or_id))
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

    def admin_token_ok(self, token: str) -> bool:
        """Whether ``token`` is the admin token (read from the database on every call, like sessions)."""
        with self.db.read() as s:
            return security.check_admin_token(s, token)

    def admin_session_active(self, session_id: str) -> bool:
        """Whether an admin session is live: read from the database on every request (never cached), so a logout
        in one server process ends the session in all of them at once."""
        with self.db.read() as s:
            return security.admin_session_active(s, session_id)
