"""The site when its database is unavailable for a while (issue 20), injected for real over HTTP against a real
server process: a SQLite database on a 6 MB tmpfs filled while annotators work; a PostgreSQL database in a
tablespace on a 16 MB tmpfs filled likewise; a PostgreSQL server restarted, and later killed with SIGKILL and
started again, under 50 annotators. All answer 503 with Retry-After and the site's error body (never a 500),
/healthz says "database unavailable" while it lasts and /admin shows it, and the server recovers without a restart;
nothing acknowledged is lost, no pair is over K or annotated twice by one annotator, every retry goes through.
Chromium: the task page keeps the text and sends it again by itself on a 503.

The PostgreSQL faults are of a private cluster the test starts (``PrivatePostgres``: the installed server binaries,
a temporary data folder, a free port), never of the shared server at $LTRRIE_TEST_PG_URL, which the tests on the
other xdist worker are using; the restart test checks the server's start time changed after each fault."""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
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


PG_BINARIES = ("initdb", "pg_ctl", "postgres")


def _pg_bindir() -> Path | None:
    """The newest installed PostgreSQL's server binaries: Debian's /usr/lib/postgresql/N/bin, else pg_ctl's folder
    on PATH."""
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin"),
                   key=lambda d: (d.parent.name.isdigit() and int(d.parent.name), d.parent.name), reverse=True)
    on_path = shutil.which("pg_ctl")
    for d in [*found, *([Path(on_path).resolve().parent] if on_path else [])]:
        if all((d / name).is_file() for name in PG_BINARIES):
            return d
    return None


def _state(pid: int) -> str | None:
    """The process's state letter (``Z``: exited, not yet reaped by its parent), None when there is none."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def _gone(pid: int) -> bool:
    return _state(pid) in (None, "Z")


def _children(pid: int) -> list[int]:
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    return kids


class PrivatePostgres:
    """A PostgreSQL cluster of the test's own, so that its faults reach no other test (the suite runs on two xdist
    workers, and the server at $LTRRIE_TEST_PG_URL is shared): the installed server binaries, a fresh data folder
    under /tmp/ltrrie-pg-*, a free port on 127.0.0.1 (no Unix socket), trust authentication, as the ``postgres``
    user when run as root. ``remove()`` stops it (immediate), unmounts the disks made by ``tmpfs()`` and deletes
    the folder. Skipped with the reason without server binaries (or, as root, without a postgres user); a failure
    with CI=true."""

    def __init__(self):
        self.bindir = _pg_bindir()
        if self.bindir is None:
            _skip_or_fail("no PostgreSQL server binaries (" + ", ".join(PG_BINARIES) + ") in "
                          "/usr/lib/postgresql/*/bin or on PATH for a private cluster")
        self.owner, self.as_owner = None, []
        if os.geteuid() == 0:  # initdb and postgres refuse to run as root
            import pwd

            try:
                self.owner = pwd.getpwnam("postgres")
            except KeyError:
                _skip_or_fail("running as root and no postgres user to run a private PostgreSQL cluster as")
            self.as_owner = ["runuser", "-u", "postgres", "--"]
        self.top = Path(tempfile.mkdtemp(prefix="ltrrie-pg-"))  # not under pytest's folder (root's, mode 700)
        self.top.chmod(0o711)
        self.data, self.log = self.top / "data", self.top / "server.log"
        self.disks: list[Tmpfs] = []
        self.port = None
        try:
            self.data.mkdir(mode=0o700)
            self.log.touch()
            self._own(self.data, self.log)
            self._run("initdb", "-D", self.data, "-A", "trust", "-U", "postgres", "-E", "UTF8", "--locale=C",
                      "-N", timeout=120)
        except BaseException:
            self.remove()
            raise

    @property
    def url(self) -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/postgres"

    def _own(self, *paths: Path) -> None:
        for p in paths:
            if self.owner is not None:
                os.chown(p, self.owner.pw_uid, self.owner.pw_gid)

    def _run(self, tool: str, *args, timeout: float = 60, check: bool = True) -> subprocess.CompletedProcess:
        r = subprocess.run([*self.as_owner, str(self.bindir / tool), *map(str, args)], capture_output=True,
                           text=True, timeout=timeout)
        if check and r.returncode != 0:
            tail = self.log.read_text(errors="replace")[-2000:] if self.log.exists() else ""
            raise AssertionError(f"{tool} {' '.join(map(str, args))}: exit {r.returncode}: "
                                 f"{(r.stderr or r.stdout).strip()}\n{tail}")
        return r

    def _pg_ctl(self, action: str, *opts: str, check: bool = True) -> subprocess.CompletedProcess:
        return self._run("pg_ctl", "-D", self.data, "-l", self.log, "-w", "-t", "60", *opts, action, timeout=90,
                         check=check)

    def start(self) -> "PrivatePostgres":
        """Starts it, on the port it had; the first time on a free port (another, should that one be taken before
        the server binds it)."""
        for _ in range(5):
            first = self.port is None
            port = loadgen.free_port() if first else self.port
            if first:
                with open(self.data / "postgresql.conf", "a") as f:  # the last setting wins; kept over restarts
                    f.write(f"\nlisten_addresses = '127.0.0.1'\nport = {port}\nunix_socket_directories = ''\n")
            r = self._pg_ctl("start", check=False)
            if r.returncode == 0:
                self.port = port
                return self
            if not first or "already in use" not in self.log.read_text(errors="replace"):
                break
        raise AssertionError(f"pg_ctl start: exit {r.returncode}: {(r.stderr or r.stdout).strip()}\n"
                             f"{self.log.read_text(errors='replace')[-2000:]}")

    def postmaster_pid(self) -> int:
        return int((self.data / "postmaster.pid").read_text().split()[0])

    def started_at(self) -> str:
        import psycopg

        with psycopg.connect(self.url, connect_timeout=5) as c:
            return str(c.execute("SELECT pg_postmaster_start_time()").fetchone()[0])

    def restart_fast(self, down_s: float = 1.0) -> None:
        """A restart as an administrator does it: ``pg_ctl stop -m fast`` (the clients' connections are ended, a
        shutdown checkpoint), the server down for ``down_s`` (a bare ``pg_ctl restart`` of this small cluster is
        down for 0.2 s at times, less than /healthz's look every 0.1 s under load can be sure to catch), a start."""
        self._pg_ctl("stop", "-m", "fast")
        time.sleep(down_s)
        self.start()

    def kill_and_start(self) -> int:
        """SIGKILL of the postmaster by its PID (as the OOM killer does), then, once the backends it left have
        seen it die and exited (till then the old shared memory is in use and a new postmaster refuses to start),
        a start: crash recovery from the WAL. Returns the PID killed."""
        pid = self.postmaster_pid()
        left = _children(pid)
        os.kill(pid, signal.SIGKILL)
        _wait(lambda: all(_gone(p) for p in [pid, *left]), 30, f"the backends of the killed postmaster {pid} to exit")
        try:  # a new postmaster refuses to start while the PID in postmaster.pid exists, an unreaped one too
            _wait(lambda: _state(pid) is None, 10, f"the killed postmaster {pid} to be reaped", step=0.02)
        except AssertionError:  # an init that does not reap: it is dead all the same, as its lock file's owner
            (self.data / "postmaster.pid").unlink()
        self.start()
        return pid

    def tmpfs(self, name: str, size: int) -> Tmpfs:
        """A tmpfs of ``size`` bytes at TOP/``name``, owned by the server's user (a tablespace's folder)."""
        disk = Tmpfs(self.top / name, size)
        self.disks.append(disk)
        self._own(disk.path)
        disk.path.chmod(0o700)
        return disk

    def _is_ours(self, pid: int) -> bool:
        try:
            return str(self.data) in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            return False

    def remove(self) -> None:
        try:
            if (self.data / "postmaster.pid").exists():
                try:
                    pid = self.postmaster_pid()
                except (OSError, ValueError, IndexError):
                    pid = None
                try:
                    self._pg_ctl("stop", "-m", "immediate", check=False)
                finally:
                    if pid is not None and not _gone(pid) and self._is_ours(pid):  # a stop that failed
                        os.kill(pid, signal.SIGKILL)
        finally:
            for disk in reversed(self.disks):
                disk.unmount()
            shutil.rmtree(self.top, ignore_errors=True)


@pytest.fixture
def pg_private():
    """A private PostgreSQL cluster, started; stopped and removed after the test, whether it passed or not."""
    cluster = PrivatePostgres()
    try:
        yield cluster.start()
    finally:
        cluster.remove()


def test_postgresql_disk_full_while_annotators_work(pg_private, tmp_path):
    """The site's database in a tablespace of its own on a 16 MB tmpfs, in a private cluster (its WAL on the
    ordinary disk), filled while 10 annotators work: writes that need a new page fail with SQLSTATE 53100
    (disk_full), which the site answers 503 disk_full; once the filler is removed everything goes through."""
    import psycopg

    disk = pg_private.tmpfs("disk", 16 << 20)
    with psycopg.connect(pg_private.url, autocommit=True, connect_timeout=5) as admin:
        admin.execute(f"CREATE TABLESPACE full_disk LOCATION '{disk.path}'")
        admin.execute("CREATE DATABASE site TABLESPACE full_disk")
    url = pg_private.url.rsplit("/", 1)[0] + "/site"
    pairs = make_build(tmp_path / "build", n_pairs=40, n_views=6)
    db = make_site(url, pairs, per_pair=2, tasks_per_session=6, **{"qc.min_seconds": 0})
    srv = loadgen.Server(url, log_path=str(tmp_path / "server.log")).start()
    try:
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
    finally:
        srv.stop()
        db.dispose()
    assert result.unavailable > 0 and not result.errors, (result.unavailable, result.errors)
    assert result.finished_annotators == 10 == result.sessions and len(result.stored) == 10 * 6
    assert check["lost"] == 0 and check["over_k"] == 0 and check["duplicates"] == 0, check
    assert "disk_full" in (tmp_path / "server.log").read_text()
    _no_500_in_log(tmp_path / "server.log")
    print(f"postgresql disk full: {result.unavailable} 503s waited out, {len(result.stored)} stored, "
          f"{result.seconds:.1f} s")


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


FAULTS = (("pg_ctl stop -m fast, 1 s down, start", PrivatePostgres.restart_fast),
          ("SIGKILL of the postmaster, then a start", PrivatePostgres.kill_and_start))
ANNOTATORS, TASKS = 50, 8


def test_postgresql_restarted_and_killed_under_50_annotators(pg_private, tmp_path):
    """The site's PostgreSQL server (a private cluster) stopped (``pg_ctl stop -m fast``) and started 1 s later,
    and later its postmaster killed with SIGKILL and started again (crash recovery), while 50 annotators claim and submit (each
    a session of 8 tasks): every annotator finishes, nothing acknowledged is lost, nothing is stored twice."""
    url = loadgen.create_pg_database(pg_private.url, "ltrrie_restart")
    result, seen, outages, (check, in_db) = _faults_under_load(pg_private, url, tmp_path)
    down = [(s, b, ra) for s, b, ra in seen if s != 200]
    for name, seconds, first, last in outages:
        assert any(s != 200 for s, _, _ in seen[first:last]), f"/healthz never saw the {name} ({seconds:.1f} s)"
    assert all(s == 503 and b["error"] == "database_unavailable" and ra == "2" and
               b["detail"] == "database unavailable: it cannot be reached or is restarting" for s, b, ra in down), down
    assert result.unavailable > 0, "the annotators should have met 503s during the outages"
    assert not result.errors, result.errors  # no 500, no failed submit: every retry went through
    assert result.finished_annotators == ANNOTATORS == result.sessions, (result.finished_annotators, result.sessions)
    assert len(result.stored) == ANNOTATORS * TASKS == in_db
    assert check["lost"] == 0 and check["over_k"] == 0 and check["duplicates"] == 0, check
    assert check["distinct_2xx_ids"] == check["stored_2xx"]
    _no_500_in_log(tmp_path / "server.log")
    print("postgresql " + ", ".join(f"{n} ({s:.1f} s)" for n, s, _, _ in outages) + f": {result.unavailable} 503s "
          f"waited out, {len(result.stored)} stored, {len(down)} of {len(seen)} /healthz answers 503, "
          f"{result.seconds:.1f} s")


def _faults_under_load(cluster: PrivatePostgres, url: str, tmp_path: Path):
    """50 annotators on ``url``; once work is under way each of FAULTS in turn, the next once the server is back
    and more work is done. Returns the load's result, what /healthz answered meanwhile, per fault (name, seconds
    until the server answered again, the first and the last /healthz answer of it) and (integrity check,
    annotations in the database)."""
    pairs = make_build(tmp_path / "build", n_pairs=ANNOTATORS * TASKS // 2 + 20, n_views=8)
    db = make_site(url, pairs, per_pair=2, tasks_per_session=TASKS, **{"qc.min_seconds": 0})
    srv = loadgen.Server(url, log_path=str(tmp_path / "server.log")).start()
    watch = _HealthWatch(srv.url)
    outages = []
    try:
        pid = srv.proc.pid
        load = _Load(srv.url, ANNOTATORS, 90.0, think=(0.3, 0.8), ramp_s=1.0)
        load.start()
        watch.start()
        for i, (name, fault) in enumerate(FAULTS):
            stored = 20 + 80 * i
            _wait(lambda: _count(db, Annotation) >= stored and _count(db, Lease, Lease.state == "active") >= 20, 30,
                  f"work under way before the {name} ({stored} annotations, 20 tasks in progress)")
            db.dispose()  # this test's own connections: the fault drops them
            assert load.is_alive(), f"the annotators should still be at work at the {name}"
            before, first = cluster.started_at(), len(watch.seen)
            t0 = time.monotonic()
            fault(cluster)
            _wait(lambda: loadgen.pg_available(url) is None, 60, f"the PostgreSQL server to be back after the {name}")
            outages.append((name, time.monotonic() - t0, first, len(watch.seen) + 5))
            assert cluster.started_at() != before, f"the {name} did not restart the server"
        load.join(120)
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
    return result, watch.seen, outages, (check, in_db)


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
