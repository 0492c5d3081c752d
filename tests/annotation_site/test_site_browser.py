"""Playwright with Debian's chromium: a worker does three tasks (one with a clicked candidate box, one with a drawn
box, one through a failed network call and a double click), gets the completion code; the admin page shows them.
The task page's screenshot is kept in tests/artifacts/ (or $LTRRIE_TEST_ARTIFACTS)."""
from __future__ import annotations

import re

import httpx

BOX_JS = """(sel) => { const r = document.querySelector(sel); const svg = r.ownerSVGElement;
  const a = r.getBoundingClientRect(), s = svg.getBoundingClientRect(), vb = svg.viewBox.baseVal;
  const k = Math.min(s.width / vb.width, s.height / vb.height);
  const ox = s.left + (s.width - vb.width * k) / 2, oy = s.top + (s.height - vb.height * k) / 2;
  return [(a.left - ox) / k, (a.top - oy) / k, (a.right - ox) / k, (a.bottom - oy) / k]; }"""


def close(a, b, tol=3.0):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


def test_worker_does_three_tasks_and_admin_sees_them(live, browser, artifacts_dir):
    srv, url, admin_token = live
    ctx = browser.new_context(viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{srv.url}/s/s1?PROLIFIC_PID=browser-worker&STUDY_ID=st1&SESSION_ID=se1")
    assert "Good" in page.content() and page.locator("button.primary").is_visible()
    page.locator("button.primary").click()
    page.wait_for_url(re.compile(r".*/task/[0-9a-f]{32}$"))
    page.wait_for_load_state("networkidle")

    # the layout at 1280x800: images side by side, the whole form on screen
    t_box = page.locator("figure[data-side=target] svg").bounding_box()
    r_box = page.locator("figure[data-side=receptacle] svg").bounding_box()
    assert t_box["x"] < r_box["x"] and abs(t_box["y"] - r_box["y"]) < 2 and t_box["width"] > 400
    assert page.locator("#submit").bounding_box()["y"] + 40 <= 800
    # the red and green boxes sit on the objects at the displayed scale
    shown = [float(v) for v in page.locator("figure[data-side=target]").get_attribute("data-bbox").split(",")]
    assert close(page.evaluate(BOX_JS, "figure[data-side=target] rect.chosen"), shown)
    assert page.locator("figure[data-side=target] rect.chosen").evaluate("r => getComputedStyle(r).stroke") == "rgb(224, 32, 27)"
    assert page.locator("figure[data-side=receptacle] rect.chosen").evaluate("r => getComputedStyle(r).stroke") == "rgb(16, 163, 58)"
    page.screenshot(path=str(artifacts_dir / "task_page.png"))

    # task 1: re-select the target by clicking another candidate (drawn on hover)
    cand = page.locator("figure[data-side=target] rect.cand").last
    page.locator("figure[data-side=target] svg").hover()
    assert cand.evaluate("r => getComputedStyle(r).stroke") != "none"
    cand.click()
    cand_box = [float(v) for v in cand.get_attribute("data-bbox").split(",")]
    assert close(page.evaluate(BOX_JS, "figure[data-side=target] rect.chosen"), cand_box)
    assert page.locator("figure[data-side=target] button.reset").is_visible()
    page.locator("#instruction").fill("Please carry the thing I picked next to the wall to the furniture on the right")
    page.reload()  # the text and the choice survive a reload (kept in localStorage)
    assert page.locator("#instruction").input_value().startswith("Please carry the thing I picked")
    assert close(page.evaluate(BOX_JS, "figure[data-side=target] rect.chosen"), cand_box)
    first = page.url
    page.locator("#instruction").press("Control+Enter")
    page.wait_for_url(lambda u: u != first and "/task/" in u)

    # task 2: pick the target's box with the keyboard, draw a box on the receptacle image
    page.wait_for_load_state("networkidle")
    key_cand = page.locator("figure[data-side=target] rect.cand").first
    key_cand.focus()
    page.keyboard.press("Enter")
    assert close(page.evaluate(BOX_JS, "figure[data-side=target] rect.chosen"),
                 [float(v) for v in key_cand.get_attribute("data-bbox").split(",")])
    svg = page.locator("figure[data-side=receptacle] svg").bounding_box()
    x0, y0 = svg["x"] + svg["width"] * 0.1, svg["y"] + svg["height"] * 0.6
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x0 + svg["width"] * 0.2, y0 + svg["height"] * 0.25, steps=8)
    page.mouse.up()
    drawn = page.evaluate(BOX_JS, "figure[data-side=receptacle] rect.chosen")
    assert close(drawn, [32, 144, 96, 204], tol=4)  # 10%..30% x 60%..85% of a 320x240 image
    page.locator("#instruction").fill("Take the bright object near the middle and put it on the box I drew below")
    second = page.url
    page.locator("#submit").click()
    page.wait_for_url(lambda u: u != second and "/task/" in u)

    # task 3: the first submit fails on the network, the text stays; then a double click stores it once
    page.wait_for_load_state("networkidle")
    task3 = page.url.rsplit("/", 1)[1]
    calls = {"n": 0}

    def flaky(route):
        calls["n"] += 1
        if calls["n"] == 1:
            route.abort()
        else:
            route.continue_()

    page.route("**/api/v1/tasks/*/submit", flaky)
    page.locator("#instruction").fill("Bring the small object on the left side to the big furniture in the corner")
    page.locator("#submit").dblclick()
    page.wait_for_url(re.compile(r".*/done$"), timeout=30000)
    assert calls["n"] >= 2
    assert page.locator("#completion-code").inner_text().strip()
    assert page.evaluate("Object.keys(localStorage).filter(k => k.startsWith('ltrrie:')).length") == 0
    assert not errors, errors

    # the admin page shows the three, with the re-selections
    api = httpx.Client(base_url=srv.url, headers={"Authorization": f"Bearer {admin_token}"})
    mine = [a for a in api.get("/api/v1/admin/studies/s1/annotations", params={"limit": 100}).json()
            if a["instruction"].startswith(("Please carry the thing", "Take the bright", "Bring the small"))]
    assert len(mine) == 3 and len({a["annotator"] for a in mine}) == 1
    by = {a["instruction"].split()[0]: a for a in mine}
    assert by["Please"]["target_reselected"] and by["Please"]["target_bbox"] == cand_box
    assert by["Take"]["receptacle_reselected"] and by["Take"]["receptacle_instance_id"] is None
    assert by["Take"]["target_reselected"]
    assert not by["Bring"]["reselected"]
    admin = ctx.new_page()
    admin.goto(srv.url + "/admin")
    admin.fill("#token", admin_token)
    admin.locator("button[type=submit]").click()
    admin.locator("a", has_text="s1").first.click()
    admin.wait_for_url(re.compile(r".*/admin/studies/s1$"))
    text = admin.locator("#recent").inner_text()
    for a in mine:
        assert a["instruction"] in text
    assert "re-selected: target candidate" in text and "receptacle drawn" in text
    assert admin.locator("#annotators").inner_text().count("browser-worker") == 1
    admin.screenshot(path=str(artifacts_dir / "admin_page.png"), full_page=True)
    ctx.close()
