"""Rate limiting of failed authentication: per client address and credential kind (``admin``: the admin token or
an admin session cookie; ``worker``: an annotator's session token; ``invite``: an invite token).

Only failures count: a credential that was presented and was wrong, forged, expired or revoked. A request that
presents none, and every request that authenticates, is never counted, so any number of annotators working from
one address (a lab behind one router, the load test from 127.0.0.1) is never slowed. After ``limit`` failures of
one kind from one address within ``window`` seconds that address gets 429 with ``Retry-After`` for that kind,
without the credential being checked, until the oldest of those failures is ``window`` seconds old (a sliding
window: it resets by time alone).

The counts live in the server process (one check is a dictionary look-up, no database round trip); with
``--workers N`` an address can make up to N times ``limit`` attempts a window.
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from typing import Callable, Optional

DEFAULT_LIMIT = 10
DEFAULT_WINDOW_S = 300.0
LIMIT_ENV = "LTRRIE_AUTH_FAILURES"
WINDOW_ENV = "LTRRIE_AUTH_WINDOW"
MAX_ADDRESSES = 100_000  # past this many tracked (kind, address) keys, the ones with no recent failure are dropped


class FailureLimiter:
    def __init__(self, limit: int = DEFAULT_LIMIT, window: float = DEFAULT_WINDOW_S,
                 clock: Callable[[], float] = time.monotonic):
        if limit < 1 or not window > 0:
            raise ValueError(f"auth failure limit must be >= 1 and its window > 0 s (got {limit}, {window})")
        self.limit, self.window, self.clock = int(limit), float(window), clock
        self._failures: dict[tuple[str, str], deque] = {}
        self._lock = threading.Lock()

    @classmethod
    def from_env(cls) -> "FailureLimiter":
        """The limiter of a server process: ``$LTRRIE_AUTH_FAILURES`` and ``$LTRRIE_AUTH_WINDOW`` (seconds),
        which ``ltrrie annotate serve --auth-failures N --auth-window S`` sets."""
        def read(name, conv, default):
            raw = os.environ.get(name, "").strip()
            try:
                return conv(raw) if raw else default
            except ValueError:
                raise ValueError(f"${name}={raw!r} is not a number") from None

        return cls(read(LIMIT_ENV, int, DEFAULT_LIMIT), read(WINDOW_ENV, float, DEFAULT_WINDOW_S))

    def retry_after(self, kind: str, address: str) -> Optional[int]:
        """Seconds until ``address`` may try a ``kind`` credential again; None when it may now."""
        key = (kind, address)
        with self._lock:
            q = self._failures.get(key)
            if not q:
                return None
            now = self.clock()
            while q and q[0] <= now - self.window:
                q.popleft()
            if not q:
                del self._failures[key]
                return None
            if len(q) < self.limit:
                return None
            return max(1, math.ceil(q[0] + self.window - now))

    def failed(self, kind: str, address: str) -> None:
        """Count one failed attempt."""
        now = self.clock()
        with self._lock:
            if len(self._failures) >= MAX_ADDRESSES:
                self._prune(now)
            q = self._failures.setdefault((kind, address), deque(maxlen=self.limit))
            q.append(now)

    def _prune(self, now: float) -> None:
        for key in [k for k, q in self._failures.items() if not q or q[-1] <= now - self.window]:
            del self._failures[key]
        if len(self._failures) >= MAX_ADDRESSES:  # still full of recent failures: forget the oldest half
            for key in sorted(self._failures, key=lambda k: self._failures[k][-1])[:MAX_ADDRESSES // 2]:
                del self._failures[key]
