"""What a walk through the site as crowd workers and organisers found (issue 25), on one live server per database.

Chromium (Playwright, Debian's build), one page session per database: two tabs of one worker on one task (the
second text is not thrown away under a "Saved."), Ctrl+Enter with a candidate box focused, then a study with
3-second leases: the time left is shown, the page renews the reservation while the worker types (never past
lease_max_seconds), and when the task is lost the text stays on the page and in the browser with a copy button,
across a reload. Over HTTP: the plain form's answer to the same, a rejected annotator's refusal."""
from __future__ import annotations

import re
import time

import httpx
from sqlalchemy import select

from annotation_site import studies
from annotation_site.db import Database
from annotation_site.models import Annotation, Lease
from ltrrie.synth.site_builds import make_build
from site_helpers import TASK_URL, start_in_browser

KEPT = "Object.keys(localStorage).filter(k => k.startsWith('ltrrie:task:'))"


def _contrast(fg: str, bg: str) -> float:
    """WCAG contrast ratio of two CSS rgb() colours."""
    def lum(css):
        r, g, b = (int(v) / 255 for v in re.findall(r"[\d.]+", css)[:3])
        lin = [c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4 for c in (r, g, b)]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]
    hi, lo = sorted((lum(fg), lum(bg)), reverse=True)
    return (hi + 0.05) / (lo + 0.05)


def test_two_tabs_lease_time_and_lost_text(live, browser, tmp_path, artifacts_dir):
    srv, url, _ = live
    base = srv.url
    lease_s, max_s = 3.0, 6.0
    studies.init_study(db := Database(url), "short", make_build(tmp_path / "b2", n_pairs=3), per_pair=1,
                       settings={"lease_seconds": lease_s, "lease_max_seconds": max_s, "qc.min_seconds": 0})
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    ctx.grant_permissions(["clipboard-read", "clipboard-write"], origin=base)
    errors = []
    tab1 = ctx.new_page()
    tab1.on("pageerror", lambda e: errors.append(str(e)))

    # -- 25.1: two tabs of one worker on one task ----------------------------------------------------------------
    start_in_browser(tab1, base, "s1", "two-tabs")
    hint = tab1.locator("#submit .kbd-hint")  # 25.11: the hint is readable on the button (it was 1.24:1)
    fg, bg = hint.evaluate("e => getComputedStyle(e).color"), tab1.locator("#submit").evaluate(
        "e => getComputedStyle(e).backgroundColor")
    assert hint.is_visible() and _contrast(fg, bg) >= 4.5, (fg, bg)
    tab2 = ctx.new_page()
    tab2.on("pageerror", lambda e: errors.append(str(e)))
    tab2.goto(f"{base}/s/s1?PROLIFIC_PID=two-tabs&STUDY_ID=st&SESSION_ID=se")
    assert "Continue my task" in tab2.locator("button.primary").inner_text()
    tab2.locator("button.primary").click()
    tab2.wait_for_url(tab1.url)
    text_a = "Carry the small object on the left to the big furniture in the corner please"
    text_b = "Bring the thing next to the wall over to the wooden table on the right side"
    tab2.locator("#instruction").fill(text_a)
    tab2.locator("#submit").click()
    tab2.wait_for_url(lambda u: u != tab1.url and "/task/" in u)
    task1 = tab1.url
    tab1.locator("#instruction").fill(text_b)
    tab1.locator("#submit").click()
    tab1.locator("#kept").wait_for(state="visible", timeout=10000)
    assert "another tab" in tab1.locator("#kept-title").inner_text()
    assert tab1.locator("#kept-stored").inner_text().strip() == text_a
    assert tab1.locator("#kept-text").input_value() == text_b
    assert "Saved" not in tab1.locator("#status").inner_text() and tab1.url == task1
    tab1.locator("#kept-copy").click()
    tab1.locator("#kept-copied", has_text="Copied").wait_for()
    assert tab1.evaluate("navigator.clipboard.readText()") == text_b
    with db.read() as s:
        texts = s.scalars(select(Annotation.instruction).where(Annotation.instruction.in_([text_a, text_b]))).all()
    assert texts == [text_a]
    tab1.screenshot(path=str(artifacts_dir / "task_saved_from_another_tab.png"))
    tab1.reload()  # the task page is now "Already saved" with the stored text, and this tab's text to copy
    assert tab1.locator("#stored-text").inner_text().strip() == text_a
    assert tab1.locator("#kept-text").input_value() == text_b and tab1.locator("#kept-copy").is_visible()
    tab1.close()

    # -- 25.6: Ctrl+Enter submits while a candidate box has the focus ---------------------------------------------
    task2 = tab2.url
    tab2.locator("#instruction").fill("Please take the object in the red box to the shelf by the window now")
    tab2.locator("figure[data-side=target] rect.cand").first.focus()
    tab2.keyboard.press("Control+Enter")
    tab2.wait_for_url(lambda u: u != task2)

    # -- 25.2: a 3 s lease, renewed while typing up to 6 s; then lost, the text kept ------------------------------
    page = tab2
    start_in_browser(page, base, "short", "lease-worker")
    task_id = page.url.rsplit("/", 1)[1]
    shown = page.locator("#time-left").inner_text()
    assert re.fullmatch(r"0:0[0-3] left|Time is up", shown), shown  # (a slow machine may take 3 s to get here)
    typed = "Carry the red object to the green furniture"
    page.locator("#instruction").press_sequentially(typed, delay=100)  # about 4.5 s of typing
    with db.read() as s:
        lease = s.get(Lease, task_id)
        created, expires = lease.created_at, lease.expires_at
    assert expires > created + lease_s + 0.5, "the page did not renew the lease while the worker typed"
    assert expires <= created + max_s + 1e-6
    time.sleep(max(0.0, created + max_s + 0.5 - time.time()))  # past the bound: no renewal can keep it
    page.locator("#time-left.warn", has_text="Time is up").wait_for(timeout=5000)
    assert "up" in page.locator("#status").inner_text()
    other = httpx.Client(base_url=base)  # another worker asks for a task and gets this one (its time is out)
    token = other.post("/api/v1/sessions", json={"study": "short", "platform": "api", "worker_id": "taker"}).json()["token"]
    got = other.post("/api/v1/tasks/claim", headers={"Authorization": "Bearer " + token}).json()
    with db.read() as s:
        assert s.get(Lease, task_id).state == "expired" and got["task"] is not None
    page.locator("#submit").click()
    page.locator("#kept").wait_for(state="visible", timeout=10000)
    assert "Time ran out" in page.locator("#kept-title").inner_text()
    assert page.locator("#kept-text").input_value() == typed and page.url.endswith(task_id)
    assert f"ltrrie:task:{task_id}" in page.evaluate(KEPT)  # still in the browser
    page.screenshot(path=str(artifacts_dir / "task_lost_text_kept.png"))
    page.reload()  # the "Time ran out" page shows it from the browser's storage
    assert "Time ran out" in page.locator("h1").inner_text()
    assert page.locator("#kept-text").input_value() == typed
    page.locator("#kept-copy").click()
    assert page.evaluate("navigator.clipboard.readText()") == typed
    page.locator("#next-form button").click()
    page.wait_for_url(TASK_URL)
    assert f"ltrrie:task:{task_id}" not in page.evaluate(KEPT)  # the worker moved on: forgotten

    # -- 25.5, 25.9 on /admin: a 950-character word wraps; a right-to-left override stays inside its text --------
    api = httpx.Client(base_url=base)
    who = api.post("/api/v1/sessions", json={"study": "s1", "platform": "api", "worker_id": "odd\u202eid"}).json()
    auth = {"Authorization": "Bearer " + who["token"]}
    odd = {"long": "Carry " + "x" * 950 + " to the table", "rtl": "Carry the \u202ecup on the left\u202c to the table"}
    for i, text in enumerate(odd.values()):
        t = api.post("/api/v1/tasks/claim", headers=auth).json()["task"]
        assert api.post(f"/api/v1/tasks/{t['task_id']}/submit", headers=auth,
                        json={"submission_key": f"odd-key-{i}", "instruction": text}).status_code == 201
    admin = ctx.new_page()
    admin.goto(base + "/admin")
    admin.fill("#token", live[2])
    admin.locator("button[type=submit]").click()
    admin.goto(base + "/admin/studies/s1")
    assert admin.evaluate("document.documentElement.scrollWidth") <= 1280
    rtl = admin.locator("article.annotation", has_text="to the table").filter(has=admin.locator(".flag", has_text="bidi_control"))
    assert rtl.count() == 1
    assert rtl.locator(".instruction bdi").evaluate("e => getComputedStyle(e).unicodeBidi") == "isolate"
    assert admin.locator("#annotators bdi", has_text="odd").evaluate("e => getComputedStyle(e).unicodeBidi") == "isolate"
    assert not errors, errors
    ctx.close()
    db.dispose()


def test_form_without_script_keeps_a_text_the_task_cannot_take(live):
    """The plain form (JavaScript off): a task saved from another tab with another text, or lost, answers 409 with
    a page that shows the saved text and keeps the one sent (it used to go on to the next task silently)."""
    srv, url, _ = live
    c = httpx.Client(base_url=srv.url, follow_redirects=True, timeout=20)
    r = c.get("/s/s1?PROLIFIC_PID=no-script&STUDY_ID=st&SESSION_ID=se")
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', r.text).group(1)
    page = c.post("/next", data={"csrf_token": csrf})
    task = str(page.url)
    keys = [re.search(r'name="submission_key" value="([^"]+)"', c.get(task).text).group(1) for _ in range(2)]
    saved = "Carry the cup from the left photo to the table in the right photo please"
    assert "/task/" in str(c.post(task, data={"csrf_token": csrf, "instruction": saved, "submission_key": keys[0]}).url)
    other = "Take the <b>bottle</b> by the sink to the white cabinet near the door"
    r = c.post(task, data={"csrf_token": csrf, "instruction": other, "submission_key": keys[1]})
    assert r.status_code == 409 and "Already saved" in r.text
    assert saved in r.text and "Take the &lt;b&gt;bottle&lt;/b&gt;" in r.text and 'id="kept"' in r.text
    r = c.post(task, data={"csrf_token": csrf, "instruction": saved, "submission_key": keys[1]})  # the same text
    assert r.status_code == 200 and "/task/" in str(r.url) and str(r.url) != task


def _admin(base, token):
    a = httpx.Client(base_url=base, timeout=20)
    assert a.post("/admin/login", data={"token": token}).status_code == 303
    return a, re.search(r'name="csrf_token" value="([^"]+)"', a.get("/admin").text).group(1)


def test_a_rejected_annotator_is_asked_about_and_then_refused(live):
    """Issue 25.4 on the admin page: rejecting an annotator with accepted work asks first, saying how many accepted
    annotations it changes; afterwards the worker's entry link (a new session) is a 403 page saying so, and the
    API refuses a claim; the row's Reject button works again while anything of theirs is pending."""
    srv, url, token = live
    w = httpx.Client(base_url=srv.url, timeout=20)
    r = w.post("/api/v1/sessions", json={"study": "s1", "platform": "prolific", "worker_id": "to-reject",
                                         "session": "one"})
    worker = {"Authorization": "Bearer " + r.json()["token"]}
    hash_ = r.json()["annotator"]
    made = []
    for i in range(2):
        task = w.post("/api/v1/tasks/claim", headers=worker).json()["task"]
        made.append(w.post(f"/api/v1/tasks/{task['task_id']}/submit", headers=worker,
                           json={"submission_key": f"rej-key-{i}", "instruction": f"Carry the cup to the table {i}"}
                           ).json()["annotation_id"])
    admin, csrf = _admin(srv.url, token)
    bearer = {"Authorization": "Bearer " + token}
    assert admin.post(f"/api/v1/admin/studies/s1/annotations/{made[0]}/review", headers=bearer,
                      json={"status": "accepted"}).status_code == 200
    action = f"/admin/studies/s1/annotators/{hash_}/review"
    r = admin.post(action, data={"csrf_token": csrf, "status": "rejected"})
    assert r.status_code == 200 and "Reject this annotator?" in r.text and "<b>1</b> accepted annotation" in r.text
    assert "1 pending" in r.text
    with Database(url).read() as s:  # nothing changed yet
        assert s.get(Annotation, made[0]).status == "accepted"
    r = admin.post(action, data={"csrf_token": csrf, "status": "rejected", "confirm": "yes"})
    assert r.status_code == 303
    r = w.get("/s/s1?PROLIFIC_PID=to-reject&STUDY_ID=st&SESSION_ID=two", follow_redirects=True)
    assert r.status_code == 403 and "not accepted" in r.text and "no more tasks" in r.text
    r = w.post("/api/v1/tasks/claim", headers=worker)
    assert r.status_code == 403 and r.json()["error"] == "annotator_rejected"
    row = lambda: re.search(rf"<tr[^>]*>(?:(?!</tr>).)*{hash_}(?:(?!</tr>).)*</tr>",  # noqa: E731
                            admin.get("/admin/studies/s1").text, re.S).group(0)
    assert re.search(r'value="rejected" class="reject" disabled', row())
    assert admin.post(f"/api/v1/admin/studies/s1/annotations/{made[1]}/review", headers=bearer,
                      json={"status": "pending"}).status_code == 200
    assert not re.search(r'value="rejected" class="reject" disabled', row())


def _swipe(page, x, y, dy, dx=0.0, steps=8):
    """A finger swipe (Chrome DevTools touch events, as a phone sends them): from (x, y) by (dx, dy) pixels."""
    cdp = page.context.new_cdp_session(page)
    cdp.send("Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [{"x": x, "y": y}]})
    for i in range(1, steps + 1):
        cdp.send("Input.dispatchTouchEvent", {"type": "touchMove",
                                              "touchPoints": [{"x": x + dx * i / steps, "y": y + dy * i / steps}]})
        page.wait_for_timeout(16)
    cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
    page.wait_for_timeout(150)
    cdp.detach()


def test_phone_swipe_scrolls_drawing_is_deliberate_words_follow_layout(live, browser):
    """Issue 25.3 (and the phone half of 25.11) at 390x844 with touch: a swipe over a photo scrolls the page and
    draws nothing; "Draw a box" then a drag draws one; a tap picks a candidate; the words say upper / lower photo
    and tap, not left / right and hover; no Ctrl+Enter hint. The page only: one database is enough."""
    srv, url, _ = live
    if url.startswith("postgresql"):
        import pytest

        pytest.skip("the phone layout does not depend on the database: the SQLite run checks it")
    ctx = browser.new_context(viewport={"width": 390, "height": 844}, has_touch=True, is_mobile=True,
                              device_scale_factor=2)
    page = ctx.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{srv.url}/s/s1?PROLIFIC_PID=phone&STUDY_ID=st&SESSION_ID=se")
    words = page.locator("main").inner_text()
    assert "in the upper one an object" in words and "on the left an object" not in words
    assert "tap one of the dashed boxes" in words and "hover over the photo" not in words
    page.locator("button.primary").tap()
    page.wait_for_url(TASK_URL)
    page.wait_for_load_state("networkidle")
    lead = page.locator(".lead").inner_text()
    assert "(upper photo)" in lead and "(left)" not in lead and "Hover" not in lead and "Tap" in lead
    assert not page.locator("#submit .kbd-hint").is_visible()
    target = page.locator("figure[data-side=target]")
    box = target.locator("svg").bounding_box()
    assert page.evaluate("document.documentElement.scrollHeight") > 844 + 60, "the page must be able to scroll"
    _swipe(page, box["x"] + box["width"] / 2, box["y"] + box["height"] * 0.8, -250)
    assert page.evaluate("window.scrollY") > 50, "a swipe over the photo did not scroll the page"
    assert "reselected" not in (target.get_attribute("class") or "")
    # a tap on a candidate box picks it
    cand = target.locator("rect.cand").last
    cand.scroll_into_view_if_needed()
    c = cand.bounding_box()
    page.touchscreen.tap(c["x"] + c["width"] / 2, c["y"] + c["height"] / 2)
    assert "(your choice)" in target.locator(".choice").inner_text()
    # drawing: deliberate ("Draw a box"), then a drag draws and the page stays where it is
    receptacle = page.locator("figure[data-side=receptacle]")
    receptacle.locator("button.draw").tap()
    assert receptacle.locator("button.draw").get_attribute("aria-pressed") == "true"
    r = receptacle.locator("svg").bounding_box()
    before = page.evaluate("window.scrollY")
    _swipe(page, r["x"] + r["width"] * 0.2, r["y"] + r["height"] * 0.2, r["height"] * 0.5, r["width"] * 0.4)
    assert receptacle.locator(".choice").inner_text() == "your own box"
    assert abs(page.evaluate("window.scrollY") - before) < 2
    assert receptacle.locator("button.draw").get_attribute("aria-pressed") == "false"  # one box, then back
    assert not errors, errors
    ctx.close()


def test_words_a_worker_reads(live, tmp_path):
    """Issue 25.11: "reserved for you for 1 minute" (not "1 minutes"), and errors in plain sentences."""
    srv, url, _ = live
    db = Database(url)
    studies.init_study(db, "oneminute", make_build(tmp_path / "b3", n_pairs=1), per_pair=1,
                       settings={"lease_seconds": 60, "tasks_per_session": 1})
    db.dispose()
    c = httpx.Client(base_url=srv.url, follow_redirects=True, timeout=20)
    page = c.get("/s/oneminute?PROLIFIC_PID=reader&STUDY_ID=st&SESSION_ID=se").text
    assert "reserved for you for 1 minute, and for" in page and "up to 4 minutes" in page and "1 minutes" not in page
    assert "up to 1 task;" in page
    r = httpx.get(srv.url + "/s/s1/start")  # no session cookie
    assert r.status_code == 401 and "Your session has ended or this link is not complete." in r.text
    assert "forged" not in r.text


def test_admin_study_page_says_how_workers_enter_and_finish(live, tmp_path):
    """Issue 25.12: the study page shows the completion URL (and code) and whether the study is invite-only."""
    srv, url, token = live
    db = Database(url)
    studies.init_study(db, "closed", make_build(tmp_path / "b4", n_pairs=1), per_pair=1,
                       settings={"entry": "invite", "completion_code": "C0DE42",
                                 "completion_url": "https://app.prolific.com/submissions/complete?cc={code}"})
    db.dispose()
    admin, _ = _admin(srv.url, token)
    html = admin.get("/admin/studies/closed").text
    assert "invite links only" in html and "https://app.prolific.com/submissions/complete?cc={code}" in html
    assert "C0DE42" in html
    assert "open: Prolific and MTurk links" in admin.get("/admin/studies/s1").text


def test_mturk_external_question(live, tmp_path):
    """Issue 25.10: in an MTurk HIT (ExternalQuestion) the completion page posts the assignment back to
    {turkSubmitTo}/mturk/externalSubmit (MTurk's own sites only); the preview (ASSIGNMENT_ID_NOT_AVAILABLE) shows a
    task without taking input or starting a session; only the worker's pages may be framed, by MTurk."""
    srv, url, _ = live
    db = Database(url)
    studies.init_study(db, "hit", make_build(tmp_path / "b5", n_pairs=3), per_pair=1,
                       settings={"tasks_per_session": 1, "completion_code": "HITC0DE", "qc.min_seconds": 0,
                                 "completion_url": "https://app.prolific.com/submissions/complete?cc={code}"})
    db.dispose()

    def finish(worker, submit_to):
        c = httpx.Client(base_url=srv.url, follow_redirects=True, timeout=20)
        r = c.get(f"/s/hit?workerId={worker}&assignmentId=ASG-{worker}&hitId=HIT1&turkSubmitTo={submit_to}")
        assert "frame-ancestors 'self' https://*.mturk.com" in r.headers["content-security-policy"]
        csrf = re.search(r'name="csrf_token" value="([^"]+)"', r.text).group(1)
        task = c.post("/next", data={"csrf_token": csrf})
        key = re.search(r'name="submission_key" value="([^"]+)"', task.text).group(1)
        r = c.post(str(task.url), data={"csrf_token": csrf, "submission_key": key,
                                         "instruction": "Carry the cup on the left to the table on the right"},
                   follow_redirects=False)
        assert r.status_code == 303 and r.headers["location"] == "/done"
        return c.get("/done", follow_redirects=False)

    done = finish("W1", "https://workersandbox.mturk.com/")
    form = re.search(r'<form method="post" action="([^"]+)" id="mturk-form">(.*?)</form>', done.text, re.S)
    assert form and form.group(1) == "https://workersandbox.mturk.com/mturk/externalSubmit"
    assert 'name="assignmentId" value="ASG-W1"' in form.group(2) and 'value="HITC0DE"' in form.group(2)
    other = finish("W2", "https://evil.example/")  # not MTurk: no form posting there, the usual redirect
    assert other.status_code == 303 and "mturk-form" not in other.text
    assert other.headers["location"] == "https://app.prolific.com/submissions/complete?cc=HITC0DE"

    preview = httpx.get(srv.url + "/s/hit?assignmentId=ASSIGNMENT_ID_NOT_AVAILABLE&hitId=HIT1&workerId=W3")
    assert preview.status_code == 200 and "This is a preview" in preview.text and 'id="preview-pair"' in preview.text
    assert "set-cookie" not in preview.headers and "<textarea" not in preview.text and "/next" not in preview.text
    img = re.search(r'<image href="(/img/[^"]+)"', preview.text).group(1)
    assert httpx.get(srv.url + img).status_code == 200
    admin = httpx.get(srv.url + "/admin")
    assert "frame-ancestors 'none'" in admin.headers["content-security-policy"]
    assert admin.headers["x-frame-options"] == "DENY"
