"""The adversarial probe of the site (issue 16) kept as regression tests, against real server processes on SQLite
and PostgreSQL: what did not hold then (500s on Unicode digits and non-ASCII tokens, a link out of the pairs
folder, logout that did not end an admin session, unlimited guessing, blank API docs) and what held (escaping,
CSRF with a foreign Origin, a worker using another's task, forged tokens, '../' in image URLs, CRLF in entry
parameters).

Each test sends its requests with an ``X-Forwarded-For`` address of its own (the server trusts that header from
127.0.0.1 only, as uvicorn does by default), so the failed-token limit of one test never blocks another; all
traffic goes to 127.0.0.1."""
from __future__ import annotations

import base64
import http.client
import itertools
import json
import re
import shutil
import threading
import time
from urllib.parse import quote, urlencode

import httpx
import pytest
from sqlalchemy import func, select, update

from annotation_site import loadgen, security, studies
from annotation_site.db import Database
from annotation_site.models import Annotation, Lease, Pair
from annotation_site.security import Keys, load_keys
from ltrrie.cli import main
from ltrrie.synth.site_builds import make_build
from site_helpers import make_site

TEXT = "Please carry the red cup next to the lamp to the wooden table by the window"
FORM = "application/x-www-form-urlencoded"
_addresses = itertools.count(1)


def fresh_address() -> str:
    """A client address of the IPv6 documentation prefix, only ever sent as a header value."""
    return f"2001:db8::{next(_addresses):x}"


def client(srv, address: str, **kw) -> httpx.Client:
    return httpx.Client(base_url=srv.url, timeout=20, headers={"X-Forwarded-For": address}, **kw)


def api_token(srv, address: str, who: str) -> str:
    r = client(srv, address).post("/api/v1/sessions", json={"study": "s1", "platform": "api", "worker_id": who,
                                                             "session": "1"})
    assert r.status_code == 201, r.text
    return r.json()["token"]


def browser_worker(srv, address: str, who: str):
    c = client(srv, address, follow_redirects=True)
    r = c.get(f"/s/s1?PROLIFIC_PID={who}&STUDY_ID=st&SESSION_ID=se")
    assert r.status_code == 200 and "ltrrie_session" in c.cookies
    return c, re.search(r'name="csrf_token" value="([^"]+)"', r.text).group(1)


def claimed_task(c, csrf) -> tuple[str, str]:
    """(task id, submission key of its form) of a cookie worker."""
    r = c.post("/next", data={"csrf_token": csrf}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/task/"), r.text
    task_id = r.headers["location"].rsplit("/", 1)[1]
    page = c.get(f"/task/{task_id}").text
    return task_id, re.search(r'name="submission_key" value="([^"]+)"', page).group(1)


def admin_login(srv, address: str, token: str) -> tuple[httpx.Client, str]:
    c = client(srv, address)
    r = c.post("/admin/login", data={"token": token})
    assert r.status_code == 303, r.text
    return c, re.search(r'name="csrf_token" value="([^"]+)"', c.get("/admin").text).group(1)


def stored(url) -> tuple:
    db = Database(url)
    with db.read() as s:
        n = s.scalar(select(func.count()).select_from(Annotation))
        leases = sorted((x.id, x.state) for x in s.scalars(select(Lease)))
    db.dispose()
    return n, leases


def assert_site_error(status: int, headers, body: bytes, path: str, want: int, label: str) -> None:
    """The site's own error answer: the status, the security headers, its JSON or its error page."""
    assert status == want, (label, status, body[:300])
    assert "default-src 'self'" in (headers.get("content-security-policy") or ""), label
    assert headers.get("x-content-type-options") == "nosniff", label
    if path.startswith("/api/"):
        doc = json.loads(body)
        assert doc["error"] and doc["detail"], (label, doc)
    else:
        assert f"(error {want})".encode() in body, (label, body[:300])


class OneConnection:
    """One keep-alive HTTP/1.1 connection (http.client sends paths and header bytes as given). ``send`` fails if
    the server closed the connection after answering."""

    def __init__(self, port: int, address: str):
        self.conn = http.client.HTTPConnection("127.0.0.1", port, timeout=20)
        self.conn.connect()
        self.local = self.conn.sock.getsockname()
        self.address = address

    def send(self, method: str, path: str, headers: dict | None = None, body: bytes | None = None):
        self.conn.putrequest(method, path, skip_accept_encoding=True)
        for k, v in {"X-Forwarded-For": self.address, **(headers or {})}.items():
            self.conn.putheader(k, v)
        if body is not None:
            self.conn.putheader("Content-Length", str(len(body)))
        self.conn.endheaders(body)
        r = self.conn.getresponse()
        data = r.read()
        assert not r.will_close and self.conn.sock is not None, f"{method} {path}: the server closed the connection"
        assert self.conn.sock.getsockname() == self.local
        return r.status, {k.lower(): v for k, v in r.getheaders()}, data

    def close(self):
        self.conn.close()


# -- what did not hold: 500s, and the connection dropped after them -----------------------------------------------
def test_malformed_values_are_4xx_and_the_connection_goes_on(live):
    srv, url, admin_token = live
    address = fresh_address()
    c, csrf = browser_worker(srv, address, "malformed")
    task_id, key = claimed_task(c, csrf)
    cookie = "ltrrie_session=" + c.cookies["ltrrie_session"]
    token = api_token(srv, address, "malformed-api")
    head = token.split(".")[0].encode()
    pub = c.get(f"/api/v1/tasks/{task_id}", headers={"X-CSRF-Token": csrf}).json()["target"]["image_url"].split("/")[2]
    admin = "Bearer " + admin_token

    def form(**fields) -> bytes:
        return urlencode({"csrf_token": csrf, "instruction": TEXT, "submission_key": key, **fields}).encode()

    page = {"Cookie": cookie, "Content-Type": FORM}
    cases = [  # label, method, path, headers, body, status
        ("superscript two as a candidate", "POST", f"/task/{task_id}", page, form(target_candidate="²"), 422),
        ("a Devanagari digit as a candidate", "POST", f"/task/{task_id}", page, form(target_candidate="०"), 422),
        ("an Arabic-Indic digit as a candidate", "POST", f"/task/{task_id}", page, form(receptacle_candidate="١"), 422),
        ("a fullwidth digit as a candidate", "POST", f"/task/{task_id}", page, form(target_candidate="１"), 422),
        ("Unicode digits in a drawn box", "POST", f"/task/{task_id}", page, form(target_bbox="١,٢,٣٠,٤٠"), 422),
        ("a non-ASCII submission key", "POST", f"/task/{task_id}", page, form(submission_key="schlüssel-1234"), 422),
        ("a form that is not UTF-8", "POST", f"/task/{task_id}", page,
         b"csrf_token=" + csrf.encode() + b"&instruction=caf%E9", 400),
        ("non-ASCII after the dot of a Bearer token", "GET", "/api/v1/me",
         {"Authorization": b"Bearer " + head + b".\xc3\xa9\xc3\xa9"}, None, 401),
        ("a non-ASCII session cookie", "GET", "/api/v1/me", {"Cookie": b"ltrrie_session=" + head + b".\xe9t\xe9"},
         None, 401),
        ("a non-ASCII session cookie on a page", "GET", f"/task/{task_id}",
         {"Cookie": b"ltrrie_session=" + head + b".\xe2\x82\xac"}, None, 401),
        ("a non-ASCII admin cookie", "GET", "/api/v1/admin/studies", {"Cookie": b"ltrrie_admin=abc.\xe2\x82\xac"},
         None, 401),
        ("a non-ASCII admin Bearer token", "GET", "/api/v1/admin/studies", {"Authorization": b"Bearer \xe9"}, None,
         401),
        ("a non-ASCII CSRF token", "POST", "/api/v1/tasks/claim", {"Cookie": cookie, "X-CSRF-Token": b"\xc3\xa9" * 20},
         None, 403),
        ("an Origin with an unclosed IPv6 bracket", "POST", "/next",
         {"Cookie": cookie, "Origin": "http://[::1", "Content-Type": FORM}, urlencode({"csrf_token": csrf}).encode(),
         403),
        ("a Referer with an unclosed IPv6 bracket", "POST", "/api/v1/tasks/claim",
         {"Cookie": cookie, "X-CSRF-Token": csrf, "Referer": "http://[x/"}, None, 403),
        ("NUL in a study name", "GET", "/s/s1%00x?PROLIFIC_PID=w", {}, None, 404),
        ("NUL in a task id", "GET", "/api/v1/tasks/" + "0" * 31 + "%00", {"Authorization": "Bearer " + token}, None,
         404),
        ("NUL in a task page id", "GET", "/task/a%00b", {"Cookie": cookie}, None, 404),
        ("NUL in an admin study URL", "GET", "/api/v1/admin/studies/s%00", {"Authorization": admin}, None, 404),
        ("NUL in an annotation id", "POST", "/api/v1/admin/studies/s1/annotations/%00/review",
         {"Authorization": admin, "Content-Type": "application/json"}, b'{"status": "accepted"}', 404),
        ("NUL in an annotator hash", "POST", "/api/v1/admin/studies/s1/annotators/%00/review",
         {"Authorization": admin, "Content-Type": "application/json"}, b'{"status": "accepted"}', 404),
        ("NUL in the study of a new session", "POST", "/api/v1/sessions", {"Content-Type": "application/json"},
         json.dumps({"study": "s\u0000", "worker_id": "x"}).encode(), 404),
        ("NUL in entry parameters (API)", "POST", "/api/v1/sessions", {"Content-Type": "application/json"},
         json.dumps({"study": "s1", "worker_id": "x", "params": {"STUDY_ID": "a\u0000"}}).encode(), 400),
        ("NUL in entry parameters (link)", "GET", "/s/s1?PROLIFIC_PID=w&STUDY_ID=%00&SESSION_ID=z", {}, None, 400),
        ("Unicode digits as an image width", "GET", f"/img/{pub}/target/{quote('६४०')}.jpg", {}, None, 404),
        ("a Unicode digit as a limit", "GET", "/api/v1/admin/studies/s1/annotations?limit=%C2%B2",
         {"Authorization": admin}, None, 422),
        ("a Unicode digit as a page number", "GET", "/admin/studies/s1?page=%D9%A1", {"Authorization": admin}, None,
         404),
    ]
    before = stored(url)
    conn = OneConnection(srv.port, address)
    for label, method, path, headers, body, want in cases:
        status, got, data = conn.send(method, path, headers, body)
        assert_site_error(status, got, data, path, want, label)
        status, got, data = conn.send("GET", "/healthz")  # the same connection still answers
        assert status == 200 and json.loads(data) == {"ok": True}, label
    assert stored(url) == before  # none of them stored anything
    status, got, _ = conn.send("POST", f"/task/{task_id}", page, form(target_candidate="0"))
    assert status == 303 and stored(url)[0] == before[0] + 1  # and the plain form still works, on that connection
    conn.close()


def test_an_unexpected_error_is_the_sites_500_with_headers_and_the_connection_goes_on(db_url, build):
    """No route here fails by itself (the probe's 500s are fixed above), so a route that raises stands in for
    the next bug; it runs in a real uvicorn server in this process."""
    import uvicorn

    from annotation_site.app import create_app

    db = make_site(db_url, build)
    app = create_app(db)

    def boom():
        raise RuntimeError("a bug stand-in")

    app.add_api_route("/api/v1/boom", boom)
    app.add_api_route("/boom", boom)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=loadgen.free_port(), log_level="critical"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        conn = OneConnection(server.config.port, fresh_address())
        for path in ("/api/v1/boom", "/boom"):
            status, headers, data = conn.send("GET", path)
            assert_site_error(status, headers, data, path, 500, path)
            assert b"a bug stand-in" not in data  # no internals in the answer
            assert conn.send("GET", "/healthz")[0] == 200
        status, headers, data = conn.send("GET", "/no/such/page")
        assert_site_error(status, headers, data, "/no/such/page", 404, "404")
        status, headers, data = conn.send("DELETE", "/api/v1/me")
        assert_site_error(status, headers, data, "/api/v1/me", 405, "405")
        conn.close()
    finally:
        server.should_exit = True
        thread.join(10)
        db.dispose()


def test_security_headers_on_errors_and_oversize_bodies(live):
    srv, url, _ = live
    address = fresh_address()
    c = client(srv, address)
    r = c.post("/api/v1/sessions", content=iter([b"x" * 40_000, b"x" * 40_000]),
               headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and r.json()["error"] == "too_large"
    assert "default-src 'self'" in r.headers["content-security-policy"] and r.headers["x-content-type-options"]
    for path in ("/nope", "/api/nope", "/api/v1/me", "/static/nope.js", "/img/x/y/z.jpg"):
        r = c.get(path)
        assert 400 <= r.status_code < 500 and "default-src 'self'" in r.headers["content-security-policy"], path


# -- images: links resolved at init and when served ----------------------------------------------------------------
def _link_line(pairs, line: int, side: str, name: str, target) -> str:
    """Point ``side`` of pairs-file line ``line`` (1-based) at a new link ``scenes/<name>`` -> target."""
    rows = pairs.read_text().splitlines()
    rec = json.loads(rows[line - 1])
    link = pairs.parent / "scenes" / name
    link.symlink_to(target)
    rec[side]["image"] = f"scenes/{name}"
    rows[line - 1] = json.dumps(rec)
    pairs.write_text("\n".join(rows) + "\n")
    return rec["pair_id"]


def test_a_link_out_of_the_pairs_folder_is_an_init_error_naming_the_line(db_url, tmp_path, capsys):
    pairs = make_build(tmp_path / "build", n_pairs=4)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    secret = outside / "secret.jpg"
    shutil.copy(next((pairs.parent / "scenes").rglob("*.jpg")), secret)  # a readable image, outside the folder
    _link_line(pairs, 3, "receptacle", "linked-out.jpg", secret)
    assert main(["annotate", "init", db_url, "--pairs", str(pairs), "--study", "s1"]) == 2
    err = capsys.readouterr().err
    assert f"{pairs}:3" in err and "receptacle.image 'scenes/linked-out.jpg' resolves to" in err, err
    assert str(secret) in err and "--images-root" in err
    db = Database(db_url)
    with db.read() as s:
        assert s.scalar(select(func.count()).select_from(Pair)) == 0  # nothing of the file imported
    db.dispose()
    # --images-root must name a folder that exists
    assert main(["annotate", "init", db_url, "--pairs", str(pairs), "--study", "s1", "--images-root",
                 str(tmp_path / "no-such-folder")]) == 2
    assert "no such folder" in capsys.readouterr().err
    # allowed explicitly: the outside folder given as --images-root
    assert main(["annotate", "init", db_url, "--pairs", str(pairs), "--study", "s1", "--images-root",
                 str(outside)]) == 0
    assert json.loads(capsys.readouterr().out)["pairs_added"] == 4
    # pairs stored before (a database from before --images-root) get it on the next init that gives it
    db = Database(db_url)
    db.run(lambda s: s.execute(update(Pair).values(images_root=None)))
    assert main(["annotate", "init", db_url, "--pairs", str(pairs), "--study", "s1", "--images-root",
                 str(outside)]) == 0
    assert json.loads(capsys.readouterr().out)["pairs_unchanged"] == 4
    with db.read() as s:
        assert set(s.scalars(select(Pair.images_root))) == {str(outside.resolve())}
    db.dispose()


def test_a_link_inside_the_folder_is_fine_and_a_link_swapped_in_later_is_not_served(db_url, tmp_path):
    pairs = make_build(tmp_path / "build", n_pairs=3)
    inside = next((pairs.parent / "scenes").rglob("*.jpg"))
    _link_line(pairs, 1, "target", "linked-in.jpg", inside.resolve())
    db = make_site(db_url, pairs, per_pair=1, **{"qc.min_seconds": 0})
    db.dispose()
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    secret = outside / "secret.jpg"
    shutil.copy(inside, secret)
    with loadgen.Server(db_url, log_path=str(tmp_path / "server.log")) as srv:
        address = fresh_address()
        c = client(srv, address)
        c.headers["Authorization"] = "Bearer " + api_token(srv, address, "images")
        db = Database(db_url)
        with db.read() as s:
            pub = s.scalar(select(Pair.pub).where(Pair.pair_id == "p00000"))
            other = s.scalar(select(Pair).where(Pair.pair_id == "p00001"))
        db.dispose()
        r = c.get(f"/img/{pub}/target/320.jpg")
        assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"  # the link inside: served
        # after init, the image of another pair is replaced by a link out of the folder: checked again, refused
        victim = pairs.parent / other.data["receptacle"]["image"]
        victim.unlink()
        victim.symlink_to(secret)
        r = c.get(f"/img/{other.pub}/receptacle/480.jpg")
        assert r.status_code == 404 and "(error 404)" in r.text
        assert "default-src 'self'" in r.headers["content-security-policy"]


# -- admin sessions end on the server ------------------------------------------------------------------------------
def test_logout_ends_the_admin_session_a_copied_cookie_gets_401(live):
    srv, url, admin_token = live
    address = fresh_address()
    admin, csrf = admin_login(srv, address, admin_token)
    copied = admin.cookies["ltrrie_admin"]
    thief = client(srv, fresh_address(), cookies={"ltrrie_admin": copied})
    assert thief.get("/api/v1/admin/studies").status_code == 200  # a copy works while the session lasts
    r = admin.post("/admin/logout", data={"csrf_token": csrf}, follow_redirects=False)
    assert r.status_code == 303 and "ltrrie_admin=" in r.headers["set-cookie"]
    r = thief.get("/api/v1/admin/studies")
    assert r.status_code == 401 and r.json()["error"] == "not_admin"
    assert "ltrrie_admin=" in r.headers.get("set-cookie", "")  # told to drop it
    r = thief.get("/admin")
    assert r.status_code == 200 and 'name="token"' in r.text  # the login page, not the studies
    thief.cookies.set("ltrrie_admin", copied)
    assert thief.post("/admin/studies/s1/annotators/" + "0" * 20 + "/review",
                      data={"status": "rejected", "csrf_token": csrf}).status_code == 401


def test_log_out_everywhere_ends_every_admin_session(live):
    srv, url, admin_token = live
    first, csrf1 = admin_login(srv, fresh_address(), admin_token)
    second, _ = admin_login(srv, fresh_address(), admin_token)
    page = first.get("/admin").text
    n = int(re.search(r"(\d+) browsers? logged in", page).group(1))
    assert n >= 2 and 'id="logout-everywhere"' in page
    r = first.post("/admin/logout-everywhere", data={"csrf_token": csrf1}, follow_redirects=False)
    assert r.status_code == 303
    assert second.get("/api/v1/admin/studies").status_code == 401
    third, csrf3 = admin_login(srv, fresh_address(), admin_token)
    assert re.search(r"\b1 browser logged in", third.get("/admin").text)
    # the Bearer admin token itself is not a session: still valid
    assert client(srv, fresh_address()).get("/api/v1/admin/studies", headers={
        "Authorization": "Bearer " + admin_token}).status_code == 200
    # a foreign Origin cannot log everyone out
    r = third.post("/admin/logout-everywhere", data={"csrf_token": csrf3}, headers={"Origin": "https://evil.example"})
    assert r.status_code == 403 and third.get("/api/v1/admin/studies").status_code == 200


def test_a_new_admin_token_ends_the_admin_sessions(db_url, build):
    db = make_site(db_url, build)
    db.run(lambda s: security.set_admin_token(s, "first-token"))
    sid, _ = db.run(security.start_admin_session)
    db.run(lambda s: security.set_admin_token(s, "first-token"))  # the same token again: nothing ends
    with db.read() as s:
        assert security.admin_session_active(s, sid)
    db.run(lambda s: security.set_admin_token(s, "second-token"))
    with db.read() as s:
        assert not security.admin_session_active(s, sid) and security.admin_session_count(s) == 0
        # read from the database on every check (no cached keys): the old token is refused at once
        assert security.check_admin_token(s, "second-token") and not security.check_admin_token(s, "first-token")
    db.dispose()


# -- guessing is limited -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def limited(request, tmp_path_factory):
    """A server that allows 3 failed tokens of a kind per address within 3 s; yields (Server, db URL, admin
    token, invite tokens)."""
    tmp = tmp_path_factory.mktemp("limited")
    admin = None
    if request.param == "sqlite":
        url = str(tmp / "site.db")
    else:
        admin = request.getfixturevalue("pg_server")
        url = loadgen.create_pg_database(admin, "ltrrie_limited")
    db = make_site(url, make_build(tmp / "build", n_pairs=6), per_pair=2, **{"qc.min_seconds": 0})
    db.run(lambda s: (security.load_keys(s), security.set_admin_token(s, "admin-secret-token")))
    invites = studies.create_invites(db, "s1", 4)
    db.dispose()
    srv = loadgen.Server(url, log_path=str(tmp / "server.log"), args=("--auth-failures", "3", "--auth-window",
                                                                      "3")).start()
    yield srv, url, "admin-secret-token", invites
    srv.stop()
    if admin:
        loadgen.drop_pg_database(admin, url)


def _is_429(r, window: float = 3.0) -> bool:
    if r.status_code != 429:
        return False
    assert 1 <= int(r.headers["retry-after"]) <= window, r.headers
    assert "default-src 'self'" in r.headers["content-security-policy"]
    if r.request.url.path.startswith("/api/"):
        assert r.json()["error"] == "too_many_failures"
    else:
        assert "too many failed attempts" in r.text
    return True


def test_failed_tokens_are_limited_per_address_and_kind_and_reset_by_time(limited):
    srv, url, admin_token, invites = limited
    a, b = fresh_address(), fresh_address()
    good_a, good_b = api_token(srv, a, "limit-a"), api_token(srv, b, "limit-b")
    forged = good_a[:-1] + ("0" if good_a[-1] != "0" else "1")
    ca, cb = client(srv, a), client(srv, b)

    # session tokens: 3 failures, then 429 for this address, even with a good token (it is not checked)
    assert [ca.get("/api/v1/me", headers={"Authorization": "Bearer " + forged}).status_code for _ in range(3)] == [401] * 3
    assert _is_429(ca.get("/api/v1/me", headers={"Authorization": "Bearer " + forged}))
    assert _is_429(ca.get("/api/v1/me", headers={"Authorization": "Bearer " + good_a}))
    assert cb.get("/api/v1/me", headers={"Authorization": "Bearer " + good_b}).status_code == 200  # another address
    assert ca.get("/api/v1/admin/studies", headers={"Authorization": "Bearer " + admin_token}).status_code == 200
    # the admin login form
    assert [ca.post("/admin/login", data={"token": "guess"}).status_code for _ in range(3)] == [401] * 3
    assert _is_429(ca.post("/admin/login", data={"token": "guess"}))
    assert _is_429(ca.post("/admin/login", data={"token": admin_token}))
    assert _is_429(ca.get("/api/v1/admin/studies", headers={"Authorization": "Bearer " + admin_token}))
    assert cb.post("/admin/login", data={"token": admin_token}).status_code == 303
    # invite tokens, by link and by API
    assert [ca.get(f"/i/not-an-invite-{i}").status_code for i in range(3)] == [403] * 3
    assert _is_429(ca.get(f"/i/{invites[0]}"))
    assert _is_429(ca.post("/api/v1/sessions", json={"study": "s1", "platform": "invite",
                                                      "invite_token": invites[0]}))
    assert cb.get(f"/i/{invites[1]}").status_code == 303
    # reset by time alone
    time.sleep(3.2)
    assert ca.get("/api/v1/me", headers={"Authorization": "Bearer " + good_a}).status_code == 200
    assert ca.post("/admin/login", data={"token": admin_token}).status_code == 303
    assert ca.get(f"/i/{invites[0]}").status_code == 303


def test_successful_requests_are_never_counted(limited):
    srv, url, admin_token, _ = limited
    address = fresh_address()
    c = client(srv, address)
    good = {"Authorization": "Bearer " + api_token(srv, address, "busy")}
    assert all(c.get("/api/v1/me", headers=good).status_code == 200 for _ in range(100))
    assert all(c.get("/api/v1/admin/studies", headers={"Authorization": "Bearer " + admin_token}).status_code == 200
               for _ in range(20))
    assert c.get("/api/v1/me").status_code == 401  # no token presented: nothing guessed, not counted
    bad = {"Authorization": "Bearer x.y"}
    assert [c.get("/api/v1/me", headers=bad).status_code for _ in range(3)] == [401] * 3
    assert _is_429(c.get("/api/v1/me", headers=bad))


def test_a_burst_of_guesses_meets_the_default_limit(live):
    """The probe's burst (hundreds of wrong tokens in a fraction of a second): the default limit, 10 failures
    per address in 5 minutes, then 429 with Retry-After."""
    srv, url, _ = live
    for kind, send in [
        ("admin login", lambda c: c.post("/admin/login", data={"token": "password123"})),
        ("admin Bearer", lambda c: c.get("/api/v1/admin/studies", headers={"Authorization": "Bearer password123"})),
        ("session Bearer", lambda c: c.get("/api/v1/me", headers={"Authorization": "Bearer a.b"})),
        ("invite", lambda c: c.get("/i/guessed-invite-token")),
    ]:
        c = client(srv, fresh_address())
        codes = [send(c).status_code for _ in range(40)]
        assert codes[:10] == [codes[0]] * 10 and codes[0] in (401, 403) and codes[10:] == [429] * 30, (kind, codes)
        r = send(c)
        assert 290 <= int(r.headers["retry-after"]) <= 300, kind


# -- what held then, kept ----------------------------------------------------------------------------------------
def test_script_in_pair_data_and_instructions_is_shown_escaped(live, tmp_path):
    srv, url, admin_token = live
    evil_class = '<script>alert("c")</script>'
    pairs = make_build(tmp_path / "xss-build", n_pairs=2, prefix="xss")
    rows = [json.loads(x) for x in pairs.read_text().splitlines()]
    for rec in rows:
        rec["target"]["class"] = evil_class
        rec["target"]["candidates"][0]["class"] = '"><img src=x onerror=alert(2)>'
    pairs.write_text("".join(json.dumps(r) + "\n" for r in rows))
    db = Database(url)
    studies.init_study(db, "xss", pairs, 1, settings={"qc.min_seconds": 0})
    db.dispose()
    address = fresh_address()
    c = client(srv, address, follow_redirects=True)
    r = c.get("/s/xss?PROLIFIC_PID=xss-worker&STUDY_ID=a&SESSION_ID=b")
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', r.text).group(1)
    page = c.post("/next", data={"csrf_token": csrf})
    assert "/task/" in str(page.url)
    assert "<script>alert" not in page.text and "<img src=x" not in page.text
    assert "&lt;script&gt;" in page.text
    evil_text = 'Carry it </textarea><script>alert("t")</script> to the "shelf" & table'
    key = re.search(r'name="submission_key" value="([^"]+)"', page.text).group(1)
    r = c.post(str(page.url), data={"csrf_token": csrf, "instruction": evil_text, "submission_key": key})
    assert r.status_code == 200
    admin, _ = admin_login(srv, fresh_address(), admin_token)
    html = admin.get("/admin/studies/xss").text
    assert "<script>alert" not in html and "&lt;/textarea&gt;&lt;script&gt;" in html


def test_csrf_with_a_foreign_origin_changes_nothing(live):
    srv, url, admin_token = live
    address = fresh_address()
    c, csrf = browser_worker(srv, address, "csrf-probe")
    task_id, key = claimed_task(c, csrf)
    admin, admin_csrf = admin_login(srv, fresh_address(), admin_token)
    evil = {"Origin": "https://evil.example"}
    before = stored(url)
    body = {"submission_key": key, "instruction": TEXT}
    for r in [
        c.post("/api/v1/tasks/claim", headers={"X-CSRF-Token": csrf, **evil}),
        c.post(f"/api/v1/tasks/{task_id}/submit", json=body, headers={"X-CSRF-Token": csrf, **evil}),
        c.post(f"/api/v1/tasks/{task_id}/submit", json=body, headers={"X-CSRF-Token": csrf,
                                                                      "Referer": "https://evil.example/x"}),
        c.post("/next", data={"csrf_token": csrf}, headers=evil, follow_redirects=False),
        c.post(f"/task/{task_id}", data={"csrf_token": csrf, **body}, headers=evil, follow_redirects=False),
        c.post(f"/task/{task_id}", data={"csrf_token": csrf, **body}, headers={"Origin": "null"},
               follow_redirects=False),
        admin.post("/admin/studies/s1/annotators/" + "0" * 20 + "/review",
                   data={"status": "rejected", "csrf_token": admin_csrf}, headers=evil),
        admin.post("/api/v1/admin/studies/s1/annotators/" + "0" * 20 + "/review", json={"status": "rejected"},
                   headers={"X-CSRF-Token": admin_csrf, **evil}),
        admin.post("/admin/logout", data={"csrf_token": admin_csrf}, headers=evil),
    ]:
        assert r.status_code == 403, (r.request.method, r.request.url, r.status_code, r.text[:200])
    assert stored(url) == before
    assert admin.get("/api/v1/admin/studies").status_code == 200  # still logged in


def test_a_worker_cannot_use_another_workers_task(live):
    srv, url, _ = live
    address = fresh_address()
    owner, owner_csrf = browser_worker(srv, address, "task-owner")
    task_id, key = claimed_task(owner, owner_csrf)
    other, other_csrf = browser_worker(srv, fresh_address(), "task-thief")
    api = client(srv, fresh_address())
    api.headers["Authorization"] = "Bearer " + api_token(srv, fresh_address(), "task-thief-api")
    before = stored(url)
    body = {"submission_key": "thief-key-1", "instruction": TEXT}
    for r in [
        api.get(f"/api/v1/tasks/{task_id}"),
        api.post(f"/api/v1/tasks/{task_id}/submit", json=body),
        other.get(f"/task/{task_id}"),
        other.post(f"/task/{task_id}", data={"csrf_token": other_csrf, **body}, follow_redirects=False),
        other.post(f"/api/v1/tasks/{task_id}/submit", json=body, headers={"X-CSRF-Token": other_csrf}),
    ]:
        assert r.status_code == 403, (r.request.url, r.status_code, r.text[:200])
    # the owner's CSRF token is bound to the owner's session: useless with another cookie
    assert other.post("/next", data={"csrf_token": owner_csrf}, follow_redirects=False).status_code == 403
    assert stored(url) == before


def test_forged_tokens_are_refused(live):
    srv, url, admin_token = live
    address = fresh_address()
    good = api_token(srv, address, "forger")
    victim = api_token(srv, address, "forger-victim")
    body, mac = good.split(".")
    db = Database(url)
    keys: Keys = db.run(load_keys)
    db.dispose()
    sid = json.loads(base64.urlsafe_b64decode(body + "=="))["sid"]
    victim_body = victim.split(".")[0]
    admin_cookie = keys.admin_session_token("0" * 32, time.time() + 100)  # signed, but no such admin session
    forged = [
        body + "." + ("0" if mac[0] != "0" else "1") + mac[1:],  # one character of the MAC changed
        victim_body + "." + mac,  # another session's payload under this MAC
        Keys("ab" * 32, "salt").session_token(sid),  # signed with another key
        keys.sign({"k": "w", "sid": sid, "exp": int(time.time()) - 10}),  # expired
        keys.sign({"k": "a", "sid": sid, "exp": int(time.time()) + 100}),  # the admin kind
        body + ".",
        "." + mac,
    ]
    for i, token in enumerate(forged):
        c = client(srv, fresh_address())  # each on an address of its own: none of them meets the limit
        r = c.post("/api/v1/tasks/claim", headers={"Authorization": "Bearer " + token})
        assert r.status_code == 401 and r.json()["error"] == "bad_session", i
        c.cookies.set("ltrrie_session", token)
        assert c.get("/api/v1/me").status_code == 401, i
    for cookie in (good, admin_cookie, keys.sign({"k": "a", "n": "0" * 16, "exp": int(time.time()) + 100})):
        c = client(srv, fresh_address(), cookies={"ltrrie_admin": cookie})
        assert c.get("/api/v1/admin/studies").status_code == 401
    assert client(srv, address).get("/api/v1/admin/studies", headers={
        "Authorization": "Bearer " + good}).status_code == 401  # a session token is not the admin token


@pytest.mark.parametrize("path", [
    "/img/../../../../etc/passwd",
    "/img/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "/img/{pub}/..%2f..%2f..%2fetc%2fpasswd/640.jpg",
    "/img/{pub}/target/..%2F..%2F..%2Fetc%2Fpasswd",
    "/img/{pub}/target/640.jpg%00.png",
    "/static/..%2f..%2f..%2fapp.py",
    "/docs-assets/..%2fcore.py",
    "/docs-assets/redoc.standalone.js",
])
def test_dot_dot_in_image_urls(live, path):
    srv, url, _ = live
    address = fresh_address()
    c = client(srv, address)
    c.headers["Authorization"] = "Bearer " + api_token(srv, address, "dotdot")
    pub = c.post("/api/v1/tasks/claim").json()["task"]["target"]["image_url"].split("/")[2]
    conn = OneConnection(srv.port, address)
    status, headers, data = conn.send("GET", path.format(pub=pub))  # sent as is: no client-side normalisation
    assert 400 <= status < 500, (path, status)
    assert b"root:" not in data and b"import " not in data
    conn.close()


def test_crlf_in_entry_parameters(live):
    srv, url, _ = live
    c = client(srv, fresh_address())
    for query in ("PROLIFIC_PID=a%0d%0aSet-Cookie:%20evil=1&STUDY_ID=s&SESSION_ID=x",
                  "PROLIFIC_PID=crlf-ok&STUDY_ID=s%0d%0aLocation:%20https://evil.example&SESSION_ID=x",
                  "workerId=w%0aX-Evil:%201&assignmentId=a&hitId=h",
                  "PROLIFIC_PID=crlf-ok&STUDY_ID=s&SESSION_ID=x%0d%0aX-Evil:%201"):
        r = c.get(f"/s/s1?{query}", follow_redirects=False)
        assert r.status_code == 400, (query, r.status_code)
        assert "evil" not in json.dumps(dict(r.headers)).lower() and "x-evil" not in r.headers
    # the same with the entry link's API twin
    r = c.post("/api/v1/sessions", json={"study": "s1", "worker_id": "w\r\nX-Evil: 1"})
    assert r.status_code == 400 and r.json()["error"] == "bad_id"


# -- the API docs render under the site's CSP ------------------------------------------------------------------
def test_api_docs_show_the_endpoints_in_chromium(live, browser, artifacts_dir):
    srv, url, _ = live
    ctx = browser.new_context(viewport={"width": 1280, "height": 900})
    page = ctx.new_page()
    problems, requests = [], []
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
    page.on("request", lambda r: requests.append(r.url))
    page.add_init_script("document.addEventListener('securitypolicyviolation', e => "
                         "console.error('CSP violation: ' + e.violatedDirective + ' ' + e.blockedURI));")
    r = page.goto(srv.url + "/api/docs")
    assert "script-src 'self'" in r.headers["content-security-policy"]  # the site's own CSP, not a looser one
    page.wait_for_selector(".opblock", timeout=30000)
    text = page.locator("#swagger-ui").inner_text()
    for endpoint in ("/api/v1/sessions", "/api/v1/tasks/claim", "/api/v1/tasks/{task_id}/submit",
                     "/api/v1/admin/studies"):
        assert endpoint in text, endpoint
    assert page.locator(".opblock").count() >= 11
    page.locator(".opblock-summary", has_text="/api/v1/sessions").first.click()  # an operation opens
    page.wait_for_selector(".opblock.is-open", timeout=10000)
    assert not problems, problems
    assert requests and all(u.startswith(srv.url) for u in requests), requests  # no CDN
    page.screenshot(path=str(artifacts_dir / "api_docs.png"))
    ctx.close()
