"""Bad input over HTTP against a real server: a clear 4xx, nothing stored, nothing else affected."""
from __future__ import annotations

import http.client
import json
import re
import time

import httpx
import pytest
from sqlalchemy import func, select

from annotation_site.db import Database
from annotation_site.models import Annotation, Lease
from annotation_site.security import Keys, load_keys

TEXT = "Please carry the red cup next to the lamp to the wooden table by the window"


def api_worker(srv, who):
    c = httpx.Client(base_url=srv.url, timeout=20)
    r = c.post("/api/v1/sessions", json={"study": "s1", "platform": "api", "worker_id": who, "session": "1"})
    assert r.status_code == 201, r.text
    c.headers["Authorization"] = "Bearer " + r.json()["token"]
    return c


def browser_worker(srv, who):
    c = httpx.Client(base_url=srv.url, timeout=20, follow_redirects=True)
    r = c.get(f"/s/s1?PROLIFIC_PID={who}&STUDY_ID=st&SESSION_ID=se")
    assert r.status_code == 200 and "ltrrie_session" in c.cookies
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', r.text).group(1)
    return c, csrf


def state(url):
    db = Database(url)
    with db.read() as s:
        n = s.scalar(select(func.count()).select_from(Annotation))
        leases = sorted((l.id, l.state, l.expires_at) for l in s.scalars(select(Lease)))
    db.dispose()
    return n, leases


def test_bad_instructions_are_refused_and_nothing_stored(live):
    srv, url, _ = live
    c = api_worker(srv, "bad-input")
    other = api_worker(srv, "bystander")
    task = c.post("/api/v1/tasks/claim").json()["task"]
    other_task = other.post("/api/v1/tasks/claim").json()["task"]
    submit = f"/api/v1/tasks/{task['task_id']}/submit"
    before = state(url)
    cases = [
        (json.dumps({"submission_key": "key-empty-1", "instruction": ""}), 422, "empty_instruction"),
        (json.dumps({"submission_key": "key-blank-1", "instruction": " \n\t "}), 422, "empty_instruction"),
        (json.dumps({"submission_key": "key-long-1", "instruction": "word " * 400}), 422, "long_instruction"),
        (json.dumps({"submission_key": "key-huge-1", "instruction": "x" * 100_000}), 413, "too_large"),
        (json.dumps({"submission_key": "key-nul-1", "instruction": "carry the\u0000 cup"}), 422, "bad_instruction"),
        ('{"submission_key": "key-surr-1", "instruction": "cup \\ud800 table"}', 422, "invalid_request"),
        (b'{"submission_key": "key-utf-1", "instruction": "caf\xe9 \xff\xfe"}', 400, None),
        ('{"submission_key": "key-json-1", "instruction": ', 422, "invalid_request"),
        ("[1, 2, 3]", 422, "invalid_request"),
        (json.dumps({"submission_key": "key-type-1", "instruction": 42}), 422, "invalid_request"),
        (json.dumps({"submission_key": "key-extra-1", "instruction": TEXT, "annotator": "me"}), 422, "invalid_request"),
        (json.dumps({"submission_key": "bad key!", "instruction": TEXT}), 422, "invalid_request"),
        (json.dumps({"submission_key": "key-box-1", "instruction": TEXT, "target_bbox": [0, 0, 1e9, 5]}), 422, "bad_box"),
        (json.dumps({"submission_key": "key-cand-1", "instruction": TEXT, "target_candidate": 77}), 422, "bad_candidate"),
    ]
    for body, status, code in cases:
        r = c.post(submit, content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == status, (body[:60], r.status_code, r.text[:200])
        if code:
            assert r.json()["error"] == code and r.json()["detail"], (body[:60], r.text[:200])
    r = c.post(submit, content=iter([b"x" * 40_000, b"x" * 40_000]),  # chunked: no Content-Length
               headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    assert state(url) == before  # nothing stored, the bystander's lease untouched
    ok = c.post(submit, json={"submission_key": "key-good-1", "instruction": TEXT})
    assert ok.status_code == 201
    assert other.get(f"/api/v1/tasks/{other_task['task_id']}").status_code == 200


def test_script_injection_is_stored_as_text_and_shown_escaped(live):
    srv, url, admin_token = live
    c = api_worker(srv, "injector")
    task = c.post("/api/v1/tasks/claim").json()["task"]
    evil = 'Carry the cup <script>alert("x")</script><img src=x onerror=alert(1)> to the "table" & shelf'
    r = c.post(f"/api/v1/tasks/{task['task_id']}/submit", json={"submission_key": "evil-key-1", "instruction": evil})
    assert r.status_code == 201
    db = Database(url)
    with db.read() as s:
        assert s.scalar(select(Annotation.instruction).where(Annotation.id == r.json()["annotation_id"])) == evil
    db.dispose()
    admin = httpx.Client(base_url=srv.url, timeout=20)
    assert admin.post("/admin/login", data={"token": admin_token}).status_code == 303
    page = admin.get("/admin/studies/s1").text
    assert "<script>alert" not in page and "onerror=alert(1)>" not in page
    assert "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt;" in page
    api = admin.get("/api/v1/admin/studies/s1/annotations", headers={"Authorization": f"Bearer {admin_token}"})
    assert evil in [a["instruction"] for a in api.json()]


def test_tokens(live):
    srv, url, admin_token = live
    c = api_worker(srv, "tokens")
    good = c.headers["Authorization"].split()[1]
    body, mac = good.split(".")
    db = Database(url)
    keys: Keys = db.run(load_keys)
    db.dispose()
    sid = json.loads(__import__("base64").urlsafe_b64decode(body + "=="))["sid"]
    expired = keys.sign({"k": "w", "sid": sid, "exp": int(time.time()) - 10})
    other_kind = keys.sign({"k": "a", "sid": sid, "exp": int(time.time()) + 100})
    forged = body + "." + ("0" if mac[0] != "0" else "1") + mac[1:]
    foreign = Keys("ab" * 32, "salt").session_token(sid)
    for token in (forged, expired, other_kind, foreign, "garbage", "a.b.c", "x" * 5000):
        r = httpx.post(srv.url + "/api/v1/tasks/claim", headers={"Authorization": f"Bearer {token}"})
        assert r.status_code in (401, 431) and (r.status_code == 431 or r.json()["error"] == "bad_session"), token[:20]
    assert httpx.post(srv.url + "/api/v1/tasks/claim").status_code == 401
    for token in ("wrong", good):
        r = httpx.get(srv.url + "/api/v1/admin/studies", headers={"Authorization": f"Bearer {token}"})
        assert r.status_code == 401
    assert httpx.get(srv.url + "/api/v1/admin/studies", headers={"Authorization": f"Bearer {admin_token}"}).status_code == 200
    r = httpx.post(srv.url + "/admin/login", data={"token": "nope"})
    assert r.status_code == 401 and "not right" in r.text


def test_other_workers_task(live):
    srv, url, _ = live
    a, b = api_worker(srv, "owner-a"), api_worker(srv, "owner-b")
    ta = a.post("/api/v1/tasks/claim").json()["task"]
    before = state(url)
    r = b.post(f"/api/v1/tasks/{ta['task_id']}/submit", json={"submission_key": "steal-key1", "instruction": TEXT})
    assert r.status_code == 403 and r.json()["error"] == "not_your_task"
    assert b.get(f"/api/v1/tasks/{ta['task_id']}").status_code == 403
    assert b.post("/api/v1/tasks/" + "0" * 32 + "/submit", json={"submission_key": "nope-key1", "instruction": TEXT}).status_code == 404
    assert state(url) == before


def test_csrf(live):
    srv, url, admin_token = live
    c, csrf = browser_worker(srv, "csrf-victim")
    before = state(url)
    assert c.post("/api/v1/tasks/claim").status_code == 403  # cookie, no token
    assert c.post("/api/v1/tasks/claim", headers={"X-CSRF-Token": "0" * 40}).status_code == 403
    assert c.post("/api/v1/tasks/claim", headers={"X-CSRF-Token": csrf, "Origin": "https://evil.example"}).status_code == 403
    assert c.post("/next", data={"csrf_token": "wrong"}, follow_redirects=False).status_code == 403
    assert c.post("/next", data={"csrf_token": csrf}, headers={"Origin": "https://evil.example"},
                  follow_redirects=False).status_code == 403
    assert state(url) == before
    r = c.post("/next", data={"csrf_token": csrf}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/task/")
    task_id = r.headers["location"].rsplit("/", 1)[1]
    assert c.post(f"/api/v1/tasks/{task_id}/submit", json={"submission_key": "csrf-key-1", "instruction": TEXT}
                  ).status_code == 403
    r = c.post(f"/api/v1/tasks/{task_id}/submit", json={"submission_key": "csrf-key-1", "instruction": TEXT},
               headers={"X-CSRF-Token": csrf, "Origin": srv.url})
    assert r.status_code == 201
    # the admin forms too
    adm = httpx.Client(base_url=srv.url)
    adm.post("/admin/login", data={"token": admin_token})
    ann = r.json()["annotation_id"]
    assert adm.post(f"/admin/studies/s1/annotations/{ann}/review", data={"status": "rejected"}).status_code == 403
    page = adm.get("/admin/studies/s1").text
    admin_csrf = re.search(r'name="csrf_token" value="([^"]+)"', page).group(1)
    assert admin_csrf != csrf
    r = adm.post(f"/admin/studies/s1/annotations/{ann}/review", data={"status": "accepted", "csrf_token": admin_csrf},
                 follow_redirects=False)
    assert r.status_code == 303


def test_form_fallback_and_non_utf8_form(live):
    srv, url, _ = live
    c, csrf = browser_worker(srv, "no-js")
    task_id = c.post("/next", data={"csrf_token": csrf}, follow_redirects=False).headers["location"].rsplit("/", 1)[1]
    page = c.get(f"/task/{task_id}").text
    key = re.search(r'name="submission_key" value="([^"]+)"', page).group(1)
    before = state(url)
    r = c.post(f"/task/{task_id}", content=b"csrf_token=" + csrf.encode() + b"&instruction=caf%E9%FF&submission_key="
               + key.encode(), headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert r.status_code == 400
    r = c.post(f"/task/{task_id}", data={"csrf_token": csrf, "instruction": "", "submission_key": key})
    assert r.status_code == 422 and "write an instruction" in r.text
    assert state(url) == before
    form = {"csrf_token": csrf, "instruction": TEXT, "submission_key": key, "target_candidate": "0",
            "receptacle_bbox": "1,2,100,90"}
    r = c.post(f"/task/{task_id}", data=form, follow_redirects=False)
    assert r.status_code == 303
    r = c.post(f"/task/{task_id}", data=form, follow_redirects=False)  # a resent form: no second annotation
    assert r.status_code == 303
    assert state(url)[0] == before[0] + 1


@pytest.mark.parametrize("path", [
    "/img/../../../../etc/passwd",
    "/img/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "/img/{pub}/../../../../etc/passwd",
    "/img/{pub}/..%2f..%2f..%2fetc%2fpasswd/640.jpg",
    "/img/{pub}/target/..%2F..%2F..%2Fetc%2Fpasswd",
    "/img/{pub}/target/640.jpg%00.png",
    "/img/{pub}/target/641.jpg",
    "/img/../{pub}/target/640.jpg",
    "/img/{pub}%2f..%2f..%2fsite.db/target/640.jpg",
    "/static/../../../../etc/passwd",
    "/static/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "/static/..%2f..%2f..%2fapp.py",
])
def test_path_traversal_in_image_urls(live, path):
    srv, url, _ = live
    c = api_worker(srv, "traveller")
    task = c.post("/api/v1/tasks/claim").json()["task"]
    good = task["target"]["image_url"]
    pub = good.split("/")[2]
    assert httpx.get(srv.url + good).headers["content-type"] == "image/jpeg"
    conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
    conn.request("GET", path.format(pub=pub))  # sent as is: no client-side normalisation
    r = conn.getresponse()
    body = r.read()
    assert 400 <= r.status < 500, (path, r.status)
    assert b"root:" not in body and b"import " not in body


def test_headers_and_entry_links(live):
    srv, url, _ = live
    c = api_worker(srv, "headers")
    r = c.post("/api/v1/tasks/claim")
    assert r.headers["cache-control"] == "no-store" and "default-src 'self'" in r.headers["content-security-policy"]
    assert r.headers["x-content-type-options"] == "nosniff"
    img = httpx.get(srv.url + r.json()["task"]["target"]["image_url"])
    assert img.headers["cache-control"].startswith("public, max-age=") and img.headers["etag"]
    assert httpx.get(srv.url + r.json()["task"]["target"]["image_url"],
                     headers={"If-None-Match": img.headers["etag"]}).status_code == 304
    assert "max-age" in httpx.get(srv.url + "/static/task.js").headers["cache-control"]
    # MTurk entry (and its preview), a link with no id, an unknown study
    m = httpx.Client(base_url=srv.url)
    r = m.get("/s/s1?workerId=W1&assignmentId=A1&hitId=H1&turkSubmitTo=https://www.mturk.com", follow_redirects=False)
    assert r.status_code == 303 and "ltrrie_session" in r.headers["set-cookie"] and "samesite=lax" in r.headers["set-cookie"].lower()
    r = httpx.get(srv.url + "/s/s1?assignmentId=ASSIGNMENT_ID_NOT_AVAILABLE&hitId=H1")
    assert r.status_code == 200 and "preview" in r.text and "set-cookie" not in r.headers
    assert httpx.get(srv.url + "/s/s1").status_code == 400
    assert httpx.get(srv.url + "/s/nosuch?PROLIFIC_PID=x").status_code == 404
    assert httpx.get(srv.url + "/i/not-a-real-invite").status_code == 403
