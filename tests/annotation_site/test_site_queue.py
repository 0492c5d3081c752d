"""Queue rules in-process: K per pair, never twice on a pair, leases expire, idempotent submit, rejection back to
the queue, gold tasks, QC flags. SQLite and PostgreSQL."""
from __future__ import annotations

import threading
import time

import pytest
from sqlalchemy import select

from annotation_site import queue, studies
from annotation_site.models import Annotation, Study, Task
from annotation_site.queue import QueueError, Submission
from annotation_site.security import load_keys

from site_helpers import make_site

TEXT = "Please carry the red cup next to the lamp to the wooden table by the window"


def setup(db, study="s1"):
    keys = db.run(load_keys)
    with db.read() as s:
        st = s.scalar(select(Study).where(Study.name == study))
    return keys, st


def enter(db, keys, st, who, session="s"):
    return queue.enter(db, keys, st, "api", who, session)


def test_k_per_pair_and_never_twice(site):
    keys, st = setup(site)
    seen_by = {}
    per_pair = {}
    for i in range(30):
        e = enter(site, keys, st, f"w{i}")
        for _ in range(5):
            r = queue.claim(site, st, e.session_id, e.annotator_id)
            if r.done:
                break
            assert r.pair.id not in seen_by.setdefault(e.annotator_id, set())
            seen_by[e.annotator_id].add(r.pair.id)
            queue.submit(site, st, e.session_id, e.annotator_id, r.lease.id, Submission(f"k{i}-{r.lease.id[:8]}", TEXT + f" {i}"))
            per_pair[r.pair.id] = per_pair.get(r.pair.id, 0) + 1
    assert sum(per_pair.values()) == 24 and max(per_pair.values()) == 2  # 12 pairs x K=2, never more
    e = enter(site, keys, st, "late")
    r = queue.claim(site, st, e.session_id, e.annotator_id)
    assert r.done and r.reason == "no_tasks" and r.completed == 0


def test_breadth_first_and_quota(db_url, build):
    db = make_site(db_url, build, per_pair=3, tasks_per_session=4)
    keys, st = setup(db)
    e = enter(db, keys, st, "w")
    got = []
    for n in range(4):
        r = queue.claim(db, st, e.session_id, e.annotator_id)
        again = queue.claim(db, st, e.session_id, e.annotator_id)  # a reload: the same task, not a new one
        assert again.lease.id == r.lease.id
        queue.submit(db, st, e.session_id, e.annotator_id, r.lease.id, Submission(f"key-{n}-xyz", TEXT))
        got.append(r.pair.id)
    r = queue.claim(db, st, e.session_id, e.annotator_id)
    assert r.done and r.reason == "quota" and r.completed == 4
    with db.read() as s:
        slots = s.scalars(select(Task.slot).where(Task.state == "done")).all()
    assert set(slots) == {0}  # first annotations of many pairs before second ones
    # a new session (a new Prolific SESSION_ID) of the same worker gets a new quota, still never a seen pair
    e2 = enter(db, keys, st, "w", session="second")
    r = queue.claim(db, st, e2.session_id, e2.annotator_id)
    assert not r.done and r.pair.id not in got
    db.dispose()


def test_idempotent_submit_and_wrong_owner(site):
    keys, st = setup(site)
    a, b = enter(site, keys, st, "a"), enter(site, keys, st, "b")
    ra = queue.claim(site, st, a.session_id, a.annotator_id)
    ann1, created1 = queue.submit(site, st, a.session_id, a.annotator_id, ra.lease.id, Submission("same-key-1", TEXT))
    ann2, created2 = queue.submit(site, st, a.session_id, a.annotator_id, ra.lease.id, Submission("same-key-1", TEXT))
    assert created1 and not created2 and ann1.id == ann2.id
    with pytest.raises(QueueError) as e:
        queue.submit(site, st, a.session_id, a.annotator_id, ra.lease.id, Submission("other-key-1", TEXT))
    assert e.value.status == 409 and e.value.code == "already_submitted"
    rb = queue.claim(site, st, b.session_id, b.annotator_id)
    with pytest.raises(QueueError) as e:
        queue.submit(site, st, a.session_id, a.annotator_id, rb.lease.id, Submission("steal-key-1", TEXT))
    assert e.value.status == 403
    with pytest.raises(QueueError) as e:
        queue.submit(site, st, a.session_id, a.annotator_id, "f" * 32, Submission("nokey-key-1", TEXT))
    assert e.value.status == 404
    with site.read() as s:
        assert len(s.scalars(select(Annotation)).all()) == 1


def test_concurrent_double_submit_stores_one(site):
    keys, st = setup(site)
    a = enter(site, keys, st, "a")
    r = queue.claim(site, st, a.session_id, a.annotator_id)
    out = []

    def go():
        out.append(queue.submit(site, st, a.session_id, a.annotator_id, r.lease.id, Submission("dbl-click-1", TEXT)))

    threads = [threading.Thread(target=go) for _ in range(6)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert len({ann.id for ann, _ in out}) == 1 and sum(c for _, c in out) == 1


def test_lease_expiry_hands_task_out_again(db_url, build):
    db = make_site(db_url, build, per_pair=1, tasks_per_session=100, lease_seconds=60)
    keys, st = setup(db)
    a, b = enter(db, keys, st, "a"), enter(db, keys, st, "b")
    now = time.time()
    leased = [queue.claim(db, st, a.session_id, a.annotator_id, now=now)]
    # a takes one task and walks away; b takes all the others
    taken = set()
    for _ in range(11):
        r = queue.claim(db, st, b.session_id, b.annotator_id, now=now)
        queue.submit(db, st, b.session_id, b.annotator_id, r.lease.id, Submission(f"b-{r.lease.id}"[:40], TEXT), now=now)
        taken.add(r.pair.id)
    assert queue.claim(db, st, b.session_id, b.annotator_id, now=now + 30).done  # a's lease still holds
    later = now + 61
    r = queue.claim(db, st, b.session_id, b.annotator_id, now=later)
    assert not r.done and r.pair.id == leased[0].pair.id and r.pair.id not in taken
    with pytest.raises(QueueError) as e:  # a comes back too late
        queue.submit(db, st, a.session_id, a.annotator_id, leased[0].lease.id, Submission("a-late-1", TEXT), now=later)
    assert e.value.code == "lease_lost"
    db.dispose()


def test_late_submit_accepted_when_nobody_took_the_task(db_url, build):
    db = make_site(db_url, build, per_pair=1, lease_seconds=60)
    keys, st = setup(db)
    a = enter(db, keys, st, "a")
    now = time.time()
    r = queue.claim(db, st, a.session_id, a.annotator_id, now=now)
    ann, created = queue.submit(db, st, a.session_id, a.annotator_id, r.lease.id, Submission("late-ok-1", TEXT),
                                now=now + 3600)
    assert created and ann.seconds == pytest.approx(3600, abs=1)
    db.dispose()


def test_reject_returns_task_to_queue_accept_back(db_url, build):
    db = make_site(db_url, build, per_pair=1)
    keys, st = setup(db)
    ids = {}
    for w in ("a", "b"):
        e = enter(db, keys, st, w)
        for _ in range(6):
            r = queue.claim(db, st, e.session_id, e.annotator_id)
            ann, _ = queue.submit(db, st, e.session_id, e.annotator_id, r.lease.id, Submission(f"{w}-{r.lease.id}"[:30], TEXT + w))
            ids.setdefault(w, []).append((ann.id, r.pair.id))
    c = enter(db, keys, st, "c")
    assert queue.claim(db, st, c.session_id, c.annotator_id).done
    first_id, first_pair = ids["a"][0]
    queue.review_annotation(db, st.id, first_id, "rejected")
    r = queue.claim(db, st, c.session_id, c.annotator_id)
    assert not r.done and r.pair.id == first_pair
    with pytest.raises(QueueError) as e:  # its slot is leased to c now: can't be taken back
        queue.review_annotation(db, st.id, first_id, "accepted")
    assert e.value.code == "slot_refilled"
    res = queue.review_annotator(db, st.id, b.annotator_hash if (b := enter(db, keys, st, "b")) else "", "rejected")
    assert res["changed"] == 6
    again = queue.review_annotator(db, st.id, b.annotator_hash, "accepted")
    assert again["changed"] == 6 and again["kept"] == []  # nobody took those slots in between
    with db.read() as s:
        statuses = dict(s.execute(select(Annotation.id, Annotation.status)).all())
    assert statuses[first_id] == "rejected" and [statuses[i] for i, _ in ids["b"]] == ["accepted"] * 6
    db.dispose()


def test_gold_tasks(db_url, tmp_path, build):
    from ltrrie.synth.site_builds import make_build

    gold = make_build(tmp_path / "gold", n_pairs=2, seed=7, pairs_name="gold.jsonl", prefix="gold")
    db = make_site(db_url, build, per_pair=1, gold_every=2, tasks_per_session=6)
    studies.init_study(db, "s1", None, None, gold_path=gold)
    keys, st = setup(db)
    e = enter(db, keys, st, "g")
    golds = []
    for n in range(6):
        r = queue.claim(db, st, e.session_id, e.annotator_id)
        text = "put it there" if r.pair.is_gold else TEXT
        ann, _ = queue.submit(db, st, e.session_id, e.annotator_id, r.lease.id, Submission(f"gold-{n}-x", text))
        if r.pair.is_gold:
            golds.append((n, ann.qc_flags))
    assert [n for n, _ in golds] == [2, 5] and all("gold_failed" in f for _, f in golds)
    with db.read() as s:  # gold pairs have no slots: they are not limited by K nor counted as progress
        from annotation_site.models import Pair
        gold_pks = s.scalars(select(Pair.id).where(Pair.is_gold.is_(True))).all()
        assert len(gold_pks) == 2 and not s.scalars(select(Task).where(Task.pair_id.in_(gold_pks))).all()
    db.dispose()


def test_box_choices(site):
    keys, st = setup(site)
    e = enter(site, keys, st, "boxer")
    r = queue.claim(site, st, e.session_id, e.annotator_id)
    t = r.pair.data["target"]
    cand = t["candidates"][1]
    sub = Submission("box-key-1", TEXT, target_candidate=1, receptacle_bbox=[10, 12, 60.5, 80])
    ann, _ = queue.submit(site, st, e.session_id, e.annotator_id, r.lease.id, sub)
    assert ann.target_bbox == cand["bbox"] and ann.target_instance_id == cand["instance_id"]
    assert ann.target_choice == "candidate" and ann.target_class == cand["class"]
    assert ann.receptacle_bbox == [10, 12, 60.5, 80] and ann.receptacle_choice == "drawn"
    assert ann.receptacle_instance_id is None
    r2 = queue.claim(site, st, e.session_id, e.annotator_id)
    for bad in (dict(target_candidate=99), dict(target_bbox=[0, 0, 1, 1]), dict(receptacle_bbox=[0, 0, 400, 10]),
                dict(target_bbox=[5, 5, float("nan"), 9])):
        with pytest.raises(QueueError) as ex:
            queue.submit(site, st, e.session_id, e.annotator_id, r2.lease.id, Submission("bad-box-1", TEXT, **bad))
        assert ex.value.status == 422
    ann, _ = queue.submit(site, st, e.session_id, e.annotator_id, r2.lease.id,
                          Submission("same-as-shown", TEXT, target_bbox=[v + 0.3 for v in r2.pair.data["target"]["bbox"]]))
    assert ann.target_choice == "original"


def test_a_second_tabs_other_text_is_a_conflict_not_saved(site):
    """Issue 25.1: two tabs of one worker share the page's submission key; the same key with another text used to
    answer 200 created=false (the page said "Saved.") while only the first text was stored. Now it is a 409
    already_submitted carrying the stored text; the same text again is still a retry (200)."""
    keys, st = setup(site)
    a = enter(site, keys, st, "two-tabs")
    r = queue.claim(site, st, a.session_id, a.annotator_id)
    first, created = queue.submit(site, st, a.session_id, a.annotator_id, r.lease.id, Submission("tab-key-1", TEXT))
    assert created
    for key in ("tab-key-1", "tab-key-2"):  # the other tab's key, or a key of its own
        with pytest.raises(QueueError) as e:
            queue.submit(site, st, a.session_id, a.annotator_id, r.lease.id, Submission(key, TEXT + " (tab B)"))
        assert e.value.status == 409 and e.value.code == "already_submitted"
        assert "another tab" in e.value.detail and e.value.extra == {"annotation_id": first.id, "instruction": TEXT}
    again, created = queue.submit(site, st, a.session_id, a.annotator_id, r.lease.id, Submission("tab-key-1", TEXT))
    assert not created and again.id == first.id
    with site.read() as s:
        assert [x.instruction for x in s.scalars(select(Annotation)).all()] == [TEXT]


def test_heartbeat_renews_the_lease_within_its_bound(db_url, build):
    """Issue 25.2: a worker who keeps typing keeps the task. A renewal moves the end of the reservation to
    lease_seconds from now, never past lease_max_seconds after the claim; a task already given to someone else
    is lost (409 lease_lost), a saved one is already_submitted."""
    db = make_site(db_url, build, per_pair=1, tasks_per_session=100, lease_seconds=60, lease_max_seconds=150)
    keys, st = setup(db)
    a, b = enter(db, keys, st, "a"), enter(db, keys, st, "b")
    now = time.time()
    r = queue.claim(db, st, a.session_id, a.annotator_id, now=now)
    assert r.lease.expires_at == pytest.approx(now + 60)
    got = queue.renew(db, st, a.annotator_id, r.lease.id, now=now + 40)
    assert got == {"task_id": r.lease.id, "expires_at": pytest.approx(now + 100), "renewed": True,
                   "max_expires_at": pytest.approx(now + 150), "now": pytest.approx(now + 40)}
    # past the first 60 s nobody may take it: b takes every other task, then finds none
    for _ in range(11):
        rb = queue.claim(db, st, b.session_id, b.annotator_id, now=now + 90)
        assert rb.pair.id != r.pair.id
        queue.submit(db, st, b.session_id, b.annotator_id, rb.lease.id, Submission(f"b-{rb.lease.id}"[:40], TEXT),
                     now=now + 90)
    assert queue.claim(db, st, b.session_id, b.annotator_id, now=now + 95).done
    # expired (at +100) but still held: a renewal brings it back, up to the bound
    assert queue.renew(db, st, a.annotator_id, r.lease.id, now=now + 120)["expires_at"] == pytest.approx(now + 150)
    last = queue.renew(db, st, a.annotator_id, r.lease.id, now=now + 140)
    assert not last["renewed"] and last["expires_at"] == pytest.approx(now + 150)
    rb = queue.claim(db, st, b.session_id, b.annotator_id, now=now + 151)
    assert rb.pair.id == r.pair.id  # the bound reached and a's time out: the task goes to b
    for call in (lambda: queue.renew(db, st, a.annotator_id, r.lease.id, now=now + 152),
                 lambda: queue.submit(db, st, a.session_id, a.annotator_id, r.lease.id, Submission("a-late-1", TEXT),
                                      now=now + 152)):
        with pytest.raises(QueueError) as e:
            call()
        assert e.value.status == 409 and e.value.code == "lease_lost"
    with pytest.raises(QueueError) as e:  # not b's task to renew
        queue.renew(db, st, b.annotator_id, r.lease.id, now=now + 152)
    assert e.value.status == 403
    queue.submit(db, st, b.session_id, b.annotator_id, rb.lease.id, Submission("b-last-1", TEXT), now=now + 153)
    with pytest.raises(QueueError) as e:
        queue.renew(db, st, b.annotator_id, rb.lease.id, now=now + 154)
    assert e.value.code == "already_submitted" and e.value.extra["instruction"] == TEXT
    db.dispose()


def test_a_reload_renews_within_the_same_bound_as_the_heartbeat(db_url, build):
    """A reload (or a second tab) after the reservation ran out gives the worker the same task again with its
    reservation renewed, as a heartbeat renews it: never past lease_max_seconds after the claim, so reloading does
    not hold a task for good; past the bound the task is shown unrenewed and goes to whoever claims it next."""
    db = make_site(db_url, build, per_pair=1, tasks_per_session=100, lease_seconds=60, lease_max_seconds=150)
    keys, st = setup(db)
    a, b = enter(db, keys, st, "a"), enter(db, keys, st, "b")
    now = time.time()
    r = queue.claim(db, st, a.session_id, a.annotator_id, now=now)
    again = queue.claim(db, st, a.session_id, a.annotator_id, now=now + 70)  # ran out at +60: renewed
    assert again.lease.id == r.lease.id and again.lease.expires_at == pytest.approx(now + 130)
    late = queue.claim(db, st, a.session_id, a.annotator_id, now=now + 140)  # ran out at +130: up to the bound
    assert late.lease.id == r.lease.id and late.lease.expires_at == pytest.approx(now + 150)
    last = queue.claim(db, st, a.session_id, a.annotator_id, now=now + 200)  # past the bound: not renewed
    assert last.lease.id == r.lease.id and last.lease.expires_at == pytest.approx(now + 150)
    with db.read() as s:
        assert s.scalar(select(Task.lease_expires_at).where(Task.lease_id == r.lease.id)) == pytest.approx(now + 150)
    taken = [queue.claim(db, st, b.session_id, b.annotator_id, now=now + 201)]
    while taken[-1].pair.id != r.pair.id:  # the expired task is free for b (after the never-claimed ones)
        queue.submit(db, st, b.session_id, b.annotator_id, taken[-1].lease.id,
                     Submission(f"b-{taken[-1].lease.id}"[:40], TEXT), now=now + 201)
        taken.append(queue.claim(db, st, b.session_id, b.annotator_id, now=now + 201))
        assert not taken[-1].done
    db.dispose()


def test_a_rejected_annotator_gets_no_more_tasks(site):
    """Issue 25.4: after "Reject" on a whole annotator, the same worker in a new session got tasks and submitted.
    Now entering, claiming, renewing and submitting are 403 annotator_rejected; the task they held goes back to the
    queue; the answer says how many accepted annotations the rejection changed. Accepting them again lifts it."""
    keys, st = setup(site)
    a = enter(site, keys, st, "bad")
    ids = []
    for i in range(3):
        r = queue.claim(site, st, a.session_id, a.annotator_id)
        ids.append(queue.submit(site, st, a.session_id, a.annotator_id, r.lease.id,
                                Submission(f"bad-key-{i}", f"{TEXT} {i}"))[0].id)
    queue.review_annotation(site, st.id, ids[0], "accepted")
    held = queue.claim(site, st, a.session_id, a.annotator_id)
    out = queue.review_annotator(site, st.id, a.annotator_hash, "rejected")
    assert out["changed"] == 3 and out["changed_accepted"] == 1 and out["released"] == 1
    with site.read() as s:
        assert s.get(Task, held.lease.task_id).state == "open"
    for call in (lambda: enter(site, keys, st, "bad", session="new"),
                 lambda: queue.claim(site, st, a.session_id, a.annotator_id),
                 lambda: queue.renew(site, st, a.annotator_id, held.lease.id),
                 lambda: queue.submit(site, st, a.session_id, a.annotator_id, held.lease.id,
                                      Submission("bad-key-9", TEXT))):
        with pytest.raises(QueueError) as e:
            call()
        assert e.value.status == 403 and e.value.code == "annotator_rejected"
    queue.review_annotator(site, st.id, a.annotator_hash, "accepted")
    again = enter(site, keys, st, "bad", session="new")
    assert not queue.claim(site, st, again.session_id, again.annotator_id).done
