"""Simulated annotators over HTTP (for the reliability tests and ``ltrrie bench annotate``), a server process
helper, and the integrity checks run against the database afterwards."""
from __future__ import annotations

import asyncio
import os
import random
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from typing import Optional

from sqlalchemy import func, select

from annotation_site.db import Database
from annotation_site.models import Annotation, Lease, Pair, Study, Task


# -- the server process ----------------------------------------------------------------------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``ltrrie annotate serve DB`` in a child process."""

    def __init__(self, db: str, port: Optional[int] = None, workers: int = 1, log_path: Optional[str] = None,
                 args: tuple[str, ...] = ()):
        self.db, self.port, self.workers = db, port or free_port(), workers
        self.log_path, self.args = log_path, tuple(args)
        self.proc: Optional[subprocess.Popen] = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 30.0) -> "Server":
        log = open(self.log_path, "ab") if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen([sys.executable, "-m", "ltrrie", "annotate", "serve", self.db, "--port",
                                      str(self.port), "--workers", str(self.workers), *self.args],
                                     stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + timeout
        import urllib.request

        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode} (log: {self.log_path})")
            try:
                with urllib.request.urlopen(self.url + "/healthz", timeout=1) as r:
                    if r.status == 200:
                        return self
            except OSError:
                time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"server did not come up in {timeout} s (log: {self.log_path})")

    def kill(self) -> None:
        """SIGKILL the server (its whole process group: uvicorn workers included)."""
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


# -- simulated annotators --------------------------------------------------------------------------------------
WORDS = ("red blue green small large wooden white black striped round old new shiny soft glass metal plastic "
         "left right near beside behind under above corner window door lamp rug sofa shelf").split()


def fake_instruction(rng: random.Random) -> str:
    a, b, c, d = (rng.choice(WORDS) for _ in range(4))
    return f"Please carry the {a} {b} object near the {c} to the {d} furniture, number {rng.randrange(10**6)}."


@dataclass
class Stored:
    annotation_id: str
    task_id: str
    annotator: str
    key: str


@dataclass
class LoadResult:
    stored: list[Stored] = field(default_factory=list)
    round_trips_ms: list[float] = field(default_factory=list)
    round_trip_starts: list[float] = field(default_factory=list)  # time.monotonic() when each round trip began
    requests: int = 0
    errors: dict[str, int] = field(default_factory=dict)
    double_submits: int = 0
    double_submit_mismatch: int = 0
    finished_annotators: int = 0
    sessions: int = 0  # sessions entered (201): the first workers and those who arrived in a finished one's place
    unavailable: int = 0  # 503 answers (the database unavailable for a while), each waited out and sent again
    seconds: float = 0.0

    def error(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1

    def percentile(self, q: float, after: Optional[float] = None) -> Optional[float]:
        """Percentile of the round-trip times, of those that began at or after ``after`` (monotonic) if given."""
        xs = self.round_trips_ms if after is None else [
            ms for ms, t in zip(self.round_trips_ms, self.round_trip_starts) if t >= after]
        if not xs:
            return None
        xs = sorted(xs)
        return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]


class NetworkDown(Exception):
    pass


async def _request(session, method: str, url: str, result: LoadResult, **kw):
    import aiohttp

    result.requests += 1
    try:
        async with session.request(method, url, **kw) as r:
            try:
                body = await r.json(content_type=None)
            except ValueError:
                body = None
            try:
                wait = min(60.0, max(0.0, float(r.headers.get("Retry-After", "1"))))
            except ValueError:
                wait = 1.0
            return r.status, body, wait
    except (aiohttp.ClientError, asyncio.TimeoutError, ConnectionError) as e:
        raise NetworkDown(type(e).__name__) from None


async def _annotator(i: int, base: str, study: str, session, result: LoadResult, deadline: float, rng: random.Random,
                     think: tuple[float, float], double_rate: float, quit_on_error: bool, until_empty: bool,
                     start_at: float, prefix: str, arrivals: bool = False) -> None:
    async def call(method, path, **kw):
        """The request's status and body; a network error or a 503 (the database unavailable for a while) is
        sent again, the same request (claims and keyed submissions are idempotent), until the deadline: after
        the backoff, or the wait the 503's Retry-After asks (with up to a fifth more at random)."""
        delay = 0.05
        while True:
            try:
                status, body, wait = await _request(session, method, base + path, result, **kw)
            except NetworkDown as e:
                result.error("network:" + str(e))
                if quit_on_error or time.monotonic() > deadline:
                    raise
                await asyncio.sleep(delay)
                delay = min(delay * 2, 0.5)
                continue
            if status != 503 or time.monotonic() > deadline:
                return status, body
            result.unavailable += 1
            await asyncio.sleep(wait * rng.uniform(1.0, 1.2))

    await asyncio.sleep(max(0.0, start_at - time.monotonic()))
    worker = f"{prefix}{i}"
    try:
        status, body = await call("POST", "/api/v1/sessions", json={
            "study": study, "platform": "api", "worker_id": worker, "session": "s1"})
        if status != 201:
            result.error(f"session:{status}")
            return
        result.sessions += 1
        headers = {"Authorization": "Bearer " + body["token"]}
        annotator = body["annotator"]
        arrived = 0
        while time.monotonic() < deadline:
            t0 = time.perf_counter()
            started = time.monotonic()
            status, body = await call("POST", "/api/v1/tasks/claim", headers=headers)
            claim_ms = (time.perf_counter() - t0) * 1000
            if status != 200:
                result.error(f"claim:{status}")
                await asyncio.sleep(0.1)
                continue
            if body["task"] is None:
                if body["reason"] == "no_tasks" and until_empty:
                    await asyncio.sleep(0.3)
                    continue
                result.finished_annotators += 1
                if not (arrivals and body["reason"] != "no_tasks"):
                    return
                arrived += 1  # a finished worker's place is taken by a new one arriving
                status, body = await call("POST", "/api/v1/sessions", json={
                    "study": study, "platform": "api", "worker_id": f"{worker}-{arrived}", "session": "s1"})
                if status != 201:
                    result.error(f"session:{status}")
                    return
                result.sessions += 1
                headers = {"Authorization": "Bearer " + body["token"]}
                annotator = body["annotator"]
                continue
            task_id = body["task"]["task_id"]
            key = uuid.uuid4().hex
            payload = {"submission_key": key, "instruction": fake_instruction(rng)}
            if rng.random() < 0.2 and body["task"]["target"]["candidates"]:
                payload["target_candidate"] = body["task"]["target"]["candidates"][0]["index"]
            url = f"/api/v1/tasks/{task_id}/submit"
            if think[1] > 0:  # looking at the images and writing, the task leased meanwhile
                await asyncio.sleep(rng.uniform(*think))
            t1 = time.perf_counter()
            if rng.random() < double_rate:  # a double click: the same submission twice at once
                (s1, b1), (s2, b2) = await asyncio.gather(call("POST", url, json=payload, headers=headers),
                                                          call("POST", url, json=payload, headers=headers))
                result.double_submits += 1
                if not (s1 in (200, 201) and s2 in (200, 201) and b1["annotation_id"] == b2["annotation_id"]):
                    result.double_submit_mismatch += 1
                status, body = (s1, b1) if s1 in (200, 201) else (s2, b2)
            else:
                status, body = await call("POST", url, json=payload, headers=headers)
            if status in (200, 201):
                result.stored.append(Stored(body["annotation_id"], task_id, annotator, key))
                result.round_trips_ms.append(claim_ms + (time.perf_counter() - t1) * 1000)
                result.round_trip_starts.append(started)
            else:
                result.error(f"submit:{status}:{(body or {}).get('error')}")
    except NetworkDown:
        return


async def simulate(base: str, study: str, annotators: int, seconds: float, think: tuple[float, float] = (0.0, 0.0),
                   double_rate: float = 0.05, quit_on_error: float = 0.0, until_empty: bool = False,
                   seed: int = 0, prefix: Optional[str] = None, ramp_s: float = 0.5,
                   arrivals: bool = False) -> LoadResult:
    """``annotators`` simulated workers claiming and submitting for ``seconds``. Between a claim and its submit
    each one takes a ``think`` time (uniform in the range: looking at the images and writing, as a worker holds a
    task), then claims the next task at once. A round trip is the claim's time plus the submit's (the think time
    between them not counted). A share ``quit_on_error`` of them walks away at the first network error (their
    leases are left to expire); the others retry, as they do a 503 (after its Retry-After). With ``arrivals`` a
    worker who has done a session's tasks is replaced by a new worker (a new platform id), so ``annotators`` stay
    at work until ``seconds`` are over."""
    import aiohttp

    rng = random.Random(seed)
    prefix = prefix or f"sim{uuid.uuid4().hex[:6]}-"
    result = LoadResult()
    start = time.monotonic()
    deadline = start + seconds
    timeout = aiohttp.ClientTimeout(total=30, connect=5)
    # idle connections dropped after 2 s, before the server's keep-alive (uvicorn: 5 s) closes them: aiohttp keeps
    # them 15 s, and a request sent on one the server has just closed fails with ServerDisconnectedError (seen once
    # while the annotators waited out 503s of a full disk), a race of the client's pool, not a fault of the site
    connector = aiohttp.TCPConnector(limit=annotators * 2, force_close=False, keepalive_timeout=2.0)
    async with aiohttp.ClientSession(timeout=timeout, connector=connector) as session:
        await asyncio.gather(*(
            _annotator(i, base, study, session, result, deadline, random.Random(rng.random()), think, double_rate,
                       i < int(round(quit_on_error * annotators)), until_empty, start + ramp_s * i / annotators, prefix,
                       arrivals)
            for i in range(annotators)))
    result.seconds = time.monotonic() - start
    return result


def run_simulation(*args, **kwargs) -> LoadResult:
    return asyncio.run(simulate(*args, **kwargs))


# -- integrity ---------------------------------------------------------------------------------------------------
def integrity(db: Database, study_name: str, stored: list[Stored]) -> dict:
    """lost: 2xx submissions not in the database; over_k: pairs with more live annotations than K (or leases +
    live annotations over K now); duplicates: (pair, annotator) with more than one annotation or lease."""
    with db.read() as s:
        study = s.scalar(select(Study).where(Study.name == study_name))
        ids = set(s.scalars(select(Annotation.id).where(Annotation.study_id == study.id)))
        lost = sum(1 for x in stored if x.annotation_id not in ids)
        live = (select(Annotation.pair_id, func.count().label("n")).where(
            Annotation.study_id == study.id, Annotation.status != "rejected", Annotation.is_gold.is_(False))
            .group_by(Annotation.pair_id).subquery())
        over_k = s.scalar(select(func.count()).select_from(live).where(live.c.n > study.per_pair)) or 0
        now = time.time()
        busy = (select(Task.pair_id, func.count().label("n")).where(
            Task.study_id == study.id, (Task.state == "done") | ((Task.state == "leased") & (Task.lease_expires_at >= now)))
            .group_by(Task.pair_id).subquery())
        over_k += s.scalar(select(func.count()).select_from(busy).where(busy.c.n > study.per_pair)) or 0
        dup_ann = (select(Annotation.pair_id, Annotation.annotator_id).where(Annotation.study_id == study.id)
                   .group_by(Annotation.pair_id, Annotation.annotator_id).having(func.count() > 1).subquery())
        dup_lease = (select(Lease.pair_id, Lease.annotator_id).where(Lease.study_id == study.id)
                     .group_by(Lease.pair_id, Lease.annotator_id).having(func.count() > 1).subquery())
        duplicates = (s.scalar(select(func.count()).select_from(dup_ann)) or 0) + \
                     (s.scalar(select(func.count()).select_from(dup_lease)) or 0)
        dup_ids = len(stored) - len({x.annotation_id for x in stored})
        pairs = s.scalar(select(func.count()).select_from(Pair).where(Pair.study_id == study.id)) or 0
    return {"lost": lost, "over_k": over_k, "duplicates": duplicates, "stored_2xx": len(stored),
            "distinct_2xx_ids": len(stored) - dup_ids, "annotations_in_db": len(ids), "pairs": pairs}


# -- throwaway PostgreSQL databases (tests, benchmark) ------------------------------------------------------------
def create_pg_database(admin_url: str, prefix: str = "ltrrie_site") -> str:
    """CREATE DATABASE <prefix>_<random> on the server of ``admin_url``; returns its URL."""
    import psycopg
    from sqlalchemy.engine import make_url

    name = f"{prefix}_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(admin_url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True,
                         connect_timeout=5) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    url = make_url(admin_url.replace("postgresql+psycopg://", "postgresql://")).set(database=name)
    return url.render_as_string(hide_password=False)


def drop_pg_database(admin_url: str, url: str) -> None:
    import psycopg
    from sqlalchemy.engine import make_url

    name = make_url(url).database
    with psycopg.connect(admin_url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True,
                         connect_timeout=5) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def pg_available(admin_url: str) -> Optional[str]:
    """None when a PostgreSQL server answers at ``admin_url``, else why not."""
    try:
        import psycopg

        with psycopg.connect(admin_url.replace("postgresql+psycopg://", "postgresql://"), connect_timeout=3) as c:
            c.execute("SELECT 1")
        return None
    except Exception as e:  # noqa: BLE001 - any reason is reported
        return f"{type(e).__name__}: {str(e).strip().splitlines()[0] if str(e).strip() else ''}"
