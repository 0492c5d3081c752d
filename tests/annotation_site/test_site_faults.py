"""The site when its database is unavailable for a while (issue 20), injected for real over HTTP against a real
server process: a SQLite database on a 6 MB tmpfs filled while annotators work, and the PostgreSQL server
restarted under 50 annotators. Both answer 503 with Retry-After and the site's error body (never a 500), /healthz
says "database unavailable" while it lasts and /admin shows it, and the server recovers without a restart; nothing
acknowledged is lost, no pair is over K or annotated twice by one annotator, every retry goes through. Chromium:
the task page keeps the text and sends it again by itself on a 503.

The restart is of the server at $LTRRIE_TEST_PG_URL, by $LTRRIE_TEST_PG_RESTART (default: the machine's cluster,
``pg_ctlcluster --skip-systemctl-redirect $(ls /etc/postgresql) main restart``, root only); the test checks the
server's start time changed, so a command that restarts another server fails the test rather than passing it."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import httpx
import pytest
from sqlalchemy import func, select

from annotation_site import loadgen, security
from annotation_site.db import Database, Outage
from annotation_site.models import Annotation, Lease
from annotation_site.web import unavailable_response
from ltrrie.synth.site_builds import make_build
from site_helpers import TASK_URL, make_site, start_in_browser

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # tests/: the build's fault fixtures
from fault_fixtures import Tmpfs  # noqa: E402

ADMIN = "admin-secret-token"
RESTART_ENV = "LTRRIE_TEST_PG_RESTART"
RESTART_DEFAULT = "pg_ctlcluster --skip-systemctl-redirect $(ls /etc/postgresql) main restart"


def _ci() -> bool:
    return os.environ.get("CI", "").lower() == "true"


def _skip_or_fail(why: str):
    if _ci():
        pytest.fail("CI=true but " + why)
    pytest.skip(why)


def _count(db: Database, model, *where) -> int:
    with db.read() as s:
        return s.scalar(select(func.count()).select_from(model).where(*where))


def _wait(cond, timeout: float, what: str, step: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _fill(folder: Path) -> Path:
    """A file that takes every free block of ``folder``'s disk (written until ENOSPC, big chunks then pages)."""
    path = folder / "filler"
    with open(path, "wb", buffering=0) as f:
        for chunk in (1 << 20, 1 << 16, 4096, 512):
            try:
                while True:
                    f.write(b"\0" * chunk)
            except OSError as e:
                assert e.errno == 28, e
    return path


def _health(base: str):
    r = httpx.get(base + "/healthz", timeout=10)
    return r.status_code, r.json(), r.headers.get("retry-after")


def _server_errors(result) -> dict:
    return {k: v for k, v in result.errors.items() if ":5" in k}


def _no_500_in_log(log: Path) -> None:
    text = log.read_text(errors="replace")
    assert "unhandled error" not in text, text[-3000:]
    assert "database unavailable on" in text  # the outage was logged, in one line a request


class _Load(threading.Thread):
    """``annotators`` simulated annotators on study s1 in the background, for at most ``seconds``; ``result`` (a
    ``loadgen.LoadResult``) once they are done (each finished a session, or the time is up)."""

    def __init__(self, base: str, annotators: int, seconds: float, think: tuple[float, float], ramp_s: float = 0.5):
        super().__init__(daemon=True)
        self.args = (base, "s1", annotators, seconds)
        self.kw = {"think": think, "double_rate": 0.1, "ramp_s": ramp_s}
        self.result = None

    def run(self):
        self.result = loadgen.run_simulation(*self.args, **self.kw)


def _fill_while_working(db: Database, base: str, folder: Path, stored: int) -> Path:
    """Once ``stored`` annotations are in, fill the disk of ``folder``; /healthz says so (503, Retry-After: 5)
    within 20 s. Returns the filler (remove it: space is back)."""
    _wait(lambda: _count(db, Annotation) >= stored, 20, f"{stored} annotations before the disk fills")
    filler = _fill(folder)
    _, body, retry = _wait(lambda: (h := _health(base))[0] == 503 and h, 20, "/healthz to say 503")
    assert body["error"] == "database_unavailable" and body["detail"] == "database unavailable: its disk is full"
    assert body["reason"] == "disk_full" and retry == "5", (body, retry)
    return filler


def _form_fields(html: str) -> dict:
    return dict(re.findall(r'<input type="hidden" name="([a-z_]+)" value="([^"]*)"', html))


def test_sqlite_disk_full_while_annotators_work(tmp_path):
    """SQLite on a 6 MB tmpfs, filled once annotators are at work (20 over the JSON API, one on the plain form,
    an admin on /admin); 4 s later the filler is removed. Measured on issue 20's code: new sessions got 500."""
    disk = Tmpfs(tmp_path / "disk", 6 << 20)
    srv = db = None
    try:
        url = str(disk.path / "site.db")
        pairs = make_build(tmp_path / "build", n_pairs=80, n_views=6)  # the images live off the small disk
        db = make_site(url, pairs, per_pair=2, tasks_per_session=6, **{"qc.min_seconds": 0})
        db.run(lambda s: (security.load_keys(s), security.set_admin_token(s, ADMIN)))
        srv = loadgen.Server(url, log_path=str(tmp_path / "server.log")).start()
        admin = httpx.Client(base_url=srv.url, timeout=20)
        assert admin.post("/admin/login", data={"token": ADMIN}).status_code == 303
        plain = httpx.Client(base_url=srv.url, follow_redirects=True, timeout=20)  # a worker without script
        csrf = re.search(r'name="csrf_token" value="([^"]+)"',
                         plain.get("/s/s1?PROLIFIC_PID=plain&STUDY_ID=st&SESSION_ID=se").text).group(1)
        task_url = str(plain.post("/next", data={"csrf_token": csrf}).url)
        fields = _form_fields(plain.get(task_url).text)
        load = _Load(srv.url, 20, 45.0, think=(0.2, 0.5))
        load.start()
        filler = _fill_while_working(db, srv.url, disk.path, 10)
        full_at = time.monotonic()
        r = httpx.post(srv.url + "/api/v1/sessions", json={"study": "s1", "platform": "api", "worker_id": "late"})
        assert r.status_code == 503 and r.headers["retry-after"] == "5", r.text  # the 500 of issue 20
        assert r.json()["error"] == "database_unavailable" and "nothing was stored" in r.json()["detail"]
        page = admin.get("/admin")
        assert page.status_code == 200 and 'id="db-outage"' in page.text and "its disk is full" in page.text
        text = "Carry the striped cup on the left to the wooden shelf on the right, please"
        sent = {**fields, "instruction": text}
        r = plain.post(task_url, data=sent)  # the plain form: a 503 page that holds the form again, text in it
        assert r.status_code == 503 and r.headers["retry-after"] == "5" and 'id="resend-form"' in r.text
        assert f">{text}</textarea>" in r.text and _form_fields(r.text) == fields
        page = httpx.get(srv.url + "/s/s1?PROLIFIC_PID=late&STUDY_ID=st&SESSION_ID=se")  # an entry link (a write)
        assert page.status_code == 503 and '<meta http-equiv="refresh" content="5">' in page.text  # reloads itself
        assert "The server is busy" in page.text
        time.sleep(max(0.0, full_at + 4.0 - time.monotonic()))
        assert load.is_alive(), "the annotators should still be at work while the disk is full"
        stored_by_then = _count(db, Annotation)

        filler.unlink()  # space is back: the same server takes writes again, no restart
        assert _wait(lambda: _health(srv.url)[0] == 200, 10, "/healthz to say 200 again")
        assert 'id="db-outage"' not in admin.get("/admin").text
        r = plain.post(task_url, data=sent)  # the kept form sent again
        assert r.status_code == 200 and TASK_URL.match(str(r.url)) and str(r.url) != task_url
        load.join(60)
        result = load.result
        assert srv.proc.poll() is None
        srv.stop()
        check = loadgen.integrity(db, "s1", result.stored)
        n_texts = _count(db, Annotation, Annotation.instruction == text)
    finally:
        if srv is not None:
            srv.stop()
        if db is not None:
            db.dispose()
        disk.unmount()
    assert result.unavailable > 0, "the annotators should have met 503s"
    assert not _server_errors(result), result.errors  # every 503 was sent again and went through
    assert result.finished_annotators == 20 == result.sessions and len(result.stored) == 20 * 6, result
    assert not result.errors, result.errors
    assert check["lost"] == 0 and check["over_k"] == 0 and check["duplicates"] == 0, check
    assert check["distinct_2xx_ids"] == check["stored_2xx"] > stored_by_then
    assert n_texts == 1
    _no_500_in_log(tmp_path / "server.log")
    print(f"sqlite disk full: {result.unavailable} 503s waited out, {len(result.stored)} stored, "
          f"{result.seconds:.1f} s")


def test_postgresql_disk_full_while_annotators_work(pg_server, tmp_path):
    """The test's PostgreSQL database in a tablespace of its own on a 16 MB tmpfs (the server must run on this
    machine), filled while 10 annotators work: writes that need a new page fail with SQLSTATE 53100 (disk_full),
    which the site answers 503 disk_full; once the filler is removed everything goes through."""
    import psycopg
    from sqlalchemy.engine import make_url

    if make_url(pg_server).host not in (None, "", "127.0.0.1", "localhost", "::1"):
        pytest.skip(f"the PostgreSQL server at {pg_server} is not on this machine: its disk cannot be filled here")
    try:
        import pwd

        postgres = pwd.getpwnam("postgres")
    except (ImportError, KeyError):
        _skip_or_fail("no postgres user here to own a tablespace folder")
    top = Path(tempfile.mkdtemp(prefix="ltrrie-pgdisk-"))  # not under pytest's folder, which postgres cannot enter
    top.chmod(0o711)
    try:
        disk = Tmpfs(top / "disk", 16 << 20)
    except BaseException:  # skipped (no mounting here) or failed
        top.rmdir()
        raise
    name = "ltrrie_full_" + uuid.uuid4().hex[:10]
    admin = psycopg.connect(pg_server, autocommit=True, connect_timeout=5)
    srv = None
    try:
        os.chown(disk.path, postgres.pw_uid, postgres.pw_gid)
        disk.path.chmod(0o700)
        admin.execute(f"CREATE TABLESPACE {name} LOCATION '{disk.path}'")
        admin.execute(f'CREATE DATABASE "{name}" TABLESPACE {name}')
        url = make_url(pg_server).set(database=name).render_as_string(hide_password=False)
        pairs = make_build(tmp_path / "build", n_pairs=40, n_views=6)
        db = make_site(url, pairs, per_pair=2, tasks_per_session=6, **{"qc.min_seconds": 0})
        srv = loadgen.Server(url, log_path=str(tmp_path / "server.log")).start()
        load = _Load(srv.url, 10, 60.0, think=(0.1, 0.3))
        load.start()
        filler = _fill_while_working(db, srv.url, disk.path, 6)
        refused = _wait(lambda: next((r for r in (httpx.post(srv.url + "/api/v1/sessions", json={
            "study": "s1", "platform": "api", "worker_id": uuid.uuid4().hex}, timeout=20) for _ in range(20))
            if r.status_code != 201), None), 20, "a refused new session")
        assert refused.status_code == 503 and refused.json()["reason"] == "disk_full", refused.text
        time.sleep(2.0)
        assert load.is_alive(), "the annotators should still be at work while the disk is full"
        filler.unlink()
        load.join(60)
        result = load.result
        assert _wait(lambda: _health(srv.url)[0] == 200, 30, "/healthz to say 200 again")
        srv.stop()
        check = loadgen.integrity(db, "s1", result.stored)
        db.dispose()
    finally:
        if srv is not None:
            srv.stop()
        admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.execute(f"DROP TABLESPACE IF EXISTS {name}")
        admin.close()
        disk.unmount()
        shutil.rmtree(top, ignore_errors=True)
    assert result.unavailable > 0 and not result.errors, (result.unavailable, result.errors)
    assert result.finished_annotators == 10 == result.sessions and len(result.stored) == 10 * 6
    assert check["lost"] == 0 and check["over_k"] == 0 and check["duplicates"] == 0, check
    assert "disk_full" in (tmp_path / "server.log").read_text()
    _no_500_in_log(tmp_path / "server.log")
    print(f"postgresql disk full: {result.unavailable} 503s waited out, {len(result.stored)} stored, "
          f"{result.seconds:.1f} s")


def _restart_command(admin_url: str) -> str:
    cmd = os.environ.get(RESTART_ENV)
    if cmd:
        return cmd
    if not shutil.which("pg_ctlcluster") or os.geteuid() != 0 or not os.path.isdir("/etc/postgresql"):
        _skip_or_fail(f"cannot restart the PostgreSQL server at {admin_url} here (needs root and pg_ctlcluster): set "
                      f"{RESTART_ENV} to a command that restarts it")
    return RESTART_DEFAULT


def _started_at(admin_url: str) -> str:
    import psycopg

    with psycopg.connect(admin_url, connect_timeout=5) as c:
        return str(c.execute("SELECT pg_postmaster_start_time()").fetchone()[0])


class _HealthWatch(threading.Thread):
    """/healthz every 0.1 s until stopped: the answers seen (status, body)."""

    def __init__(self, base: str):
        super().__init__(daemon=True)
        self.base, self.seen, self.done = base, [], threading.Event()

    def run(self):
        while not self.done.is_set():
            try:
                status, body, retry = _health(self.base)
                self.seen.append((status, body, retry))
            except httpx.HTTPError as e:  # the site itself never goes away: a failure here is a finding
                self.seen.append((None, str(e), None))
            time.sleep(0.1)


def test_postgresql_restarted_under_50_annotators(pg_server, tmp_path):
    """The PostgreSQL server restarted while 50 annotators claim and submit (each a session of 5 tasks): every
    annotator finishes, nothing acknowledged is lost, nothing is stored twice."""
    restart = _restart_command(pg_server)
    url = loadgen.create_pg_database(pg_server, "ltrrie_restart")
    try:
        result, seen, restart_s, (check, in_db) = _restart_under_load(pg_server, url, restart, tmp_path)
    finally:
        loadgen.drop_pg_database(pg_server, url)
    down = [(s, b, ra) for s, b, ra in seen if s != 200]
    assert down, f"/healthz never saw the restart ({restart_s:.1f} s)"
    assert all(s == 503 and b["error"] == "database_unavailable" and ra == "2" and
               b["detail"] == "database unavailable: it cannot be reached or is restarting" for s, b, ra in down), down
    assert result.unavailable > 0, "the annotators should have met 503s during the restart"
    assert not result.errors, result.errors  # no 500, no failed submit: every retry went through
    assert result.finished_annotators == 50 == result.sessions, (result.finished_annotators, result.sessions)
    assert len(result.stored) == 50 * 5 == in_db
    assert check["lost"] == 0 and check["over_k"] == 0 and check["duplicates"] == 0, check
    assert check["distinct_2xx_ids"] == check["stored_2xx"]
    _no_500_in_log(tmp_path / "server.log")
    print(f"postgresql restart ({restart_s:.1f} s): {result.unavailable} 503s waited out, {len(result.stored)} "
          f"stored, {len(down)} of {len(seen)} /healthz answers 503, {result.seconds:.1f} s")


def _restart_under_load(pg_server: str, url: str, restart: str, tmp_path: Path):
    """50 annotators on ``url``; once work is under way the server is restarted. Returns the load's result,
    what /healthz answered meanwhile, the restart's seconds and (integrity check, annotations in the database)."""
    pairs = make_build(tmp_path / "build", n_pairs=150, n_views=8)
    db = make_site(url, pairs, per_pair=2, tasks_per_session=5, **{"qc.min_seconds": 0})
    srv = loadgen.Server(url, log_path=str(tmp_path / "server.log")).start()
    watch = _HealthWatch(srv.url)
    try:
        pid = srv.proc.pid
        load = _Load(srv.url, 50, 60.0, think=(0.3, 0.8), ramp_s=1.0)
        load.start()
        _wait(lambda: _count(db, Annotation) >= 20 and _count(db, Lease, Lease.state == "active") >= 20, 30,
              "work under way (20 annotations, 20 tasks in progress)")
        db.dispose()  # this test's own connections: the restart drops them
        before = _started_at(pg_server)
        watch.start()
        t0 = time.monotonic()
        r = subprocess.run(restart, shell=True, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{restart}: {r.stderr or r.stdout}"
        _wait(lambda: loadgen.pg_available(pg_server) is None, 60, "the PostgreSQL server to be back")
        restart_s = time.monotonic() - t0
        assert _started_at(pg_server) != before, \
            f"{restart!r} did not restart the server at {pg_server}: set {RESTART_ENV}"
        load.join(90)
        _wait(lambda: watch.seen and watch.seen[-1][0] == 200, 10, "/healthz to say 200 again")
        assert srv.proc.poll() is None and srv.proc.pid == pid  # recovered without a restart of the site
    finally:
        watch.done.set()
        if watch.is_alive():
            watch.join(5)
        srv.stop()
        db.dispose()
    result = load.result
    check = loadgen.integrity(db, "s1", result.stored)
    in_db = _count(db, Annotation)
    db.dispose()
    return result, watch.seen, restart_s, (check, in_db)


def test_task_page_keeps_the_text_and_retries_on_503(browser, tmp_path, artifacts_dir):
    """Chromium: the first three submits of a task answered 503 with Retry-After: 1 and the site's own body, by a
    Playwright route: a stand-in for the database fault, which the two tests above inject for real over HTTP. The
    page says the server is busy and the text is kept, keeps it in the browser, sends the same submission (same
    key) after each wait, and goes on once it is stored: stored once."""
    url = str(tmp_path / "site.db")
    make_site(url, make_build(tmp_path / "build", n_pairs=4), per_pair=1, **{"qc.min_seconds": 0}).dispose()
    answer = unavailable_response(None, "/api/v1/tasks/x/submit", "POST", Outage("unavailable", "stand-in"))
    assert answer.status_code == 503
    answer_headers = {"Retry-After": "1", "Content-Type": "application/json"}
    tries, seen = [], []
    with loadgen.Server(url, log_path=str(tmp_path / "server.log")) as srv:
        ctx = browser.new_context(viewport={"width": 1280, "height": 800})
        page = ctx.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))

        def submit(route):
            tries.append((time.monotonic(), json.loads(route.request.post_data)))
            if len(tries) <= 3:
                route.fulfill(status=503, headers=answer_headers, body=answer.body)
            else:
                route.continue_()

        page.route("**/api/v1/tasks/*/submit", submit)
        start_in_browser(page, srv.url, "s1", "busy-worker")
        task_url = page.url
        task_id = task_url.rsplit("/", 1)[1]
        text = "Carry the green bottle on the left to the white cabinet on the right"
        page.locator("#instruction").fill(text)
        page.locator("#submit").click()
        status = page.locator("#status", has_text="The server is busy")
        status.wait_for(timeout=5000)
        seen.append(status.inner_text())
        page.screenshot(path=str(artifacts_dir / "task_server_busy.png"))
        kept = page.evaluate(f"JSON.parse(localStorage.getItem('ltrrie:task:{task_id}'))")
        assert kept["text"] == text and page.locator("#instruction").input_value() == text
        page.wait_for_url(lambda u: u != task_url, timeout=20000)
        assert TASK_URL.match(page.url)
        assert page.evaluate(f"localStorage.getItem('ltrrie:task:{task_id}')") is None  # stored: forgotten
        assert not errors, errors
        ctx.close()
    assert re.fullmatch(r"The server is busy: your text is kept in this browser, retrying in 1 second…", seen[0])
    assert len(tries) == 4 and len({t[1]["submission_key"] for t in tries}) == 1 == len({t[1]["instruction"]
                                                                                          for t in tries})
    gaps = [b[0] - a[0] for a, b in zip(tries, tries[1:])]
    assert all(0.95 <= g < 3.0 for g in gaps), gaps  # the Retry-After asked for (plus up to a fifth)
    db = Database(url)
    with db.read() as s:
        stored = s.scalars(select(Annotation).where(Annotation.instruction == text)).all()
    db.dispose()
    assert len(stored) == 1 and stored[0].submission_key == tries[0][1]["submission_key"] == kept["key"]
