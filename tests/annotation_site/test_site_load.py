"""Many simulated annotators over HTTP against a real server process, on SQLite and PostgreSQL; and a SIGKILL of
the server in the middle of it. Checked against the database and the export afterwards."""
from __future__ import annotations

import json
import os
import threading
import time

from sqlalchemy import func, select

from annotation_site import loadgen
from annotation_site.db import Database
from annotation_site.models import Lease, Task
from ltrrie.synth.site_builds import make_build
from ltrrie.cli import main

from site_helpers import make_site


def exported_ids(url, tmp_path) -> set[str]:
    out = tmp_path / "export.jsonl"
    assert main(["annotate", "export", url, "--out", str(out), "--status", "pending,accepted"]) == 0
    return {json.loads(x)["annotation_id"] for x in out.read_text().splitlines()}


def no_server_errors(result):
    return {k: v for k, v in result.errors.items() if ":5" in k}


# how long the 200 annotators work: a few minutes by default (LTRRIE_LOAD_SECONDS shortens it for a quick local run)
LOAD_SECONDS = float(os.environ.get("LTRRIE_LOAD_SECONDS", "120"))


def test_200_annotators_concurrently(db_url, tmp_path):
    # more tasks than 200 annotators can do in the time: 600 a second (the server takes 100-250 claim + submit
    # round trips a second here, by how busy the machine is; 200 a second ran out of tasks in 16 s of the short
    # mode on a quiet day), and a worker who has done a session's 5 tasks is replaced by a new one: all 200 at work
    # to the end
    n_pairs = int(max(150, 60 * LOAD_SECONDS))
    pairs = make_build(tmp_path / "build", n_pairs=n_pairs, n_views=10)
    db = make_site(db_url, pairs, per_pair=10, tasks_per_session=5, **{"qc.min_seconds": 0})
    db.dispose()
    with loadgen.Server(db_url, log_path=str(tmp_path / "server.log")) as srv:
        result = loadgen.run_simulation(srv.url, "s1", 200, LOAD_SECONDS, think=(0.05, 0.3), double_rate=0.1,
                                        ramp_s=2.0, arrivals=True)
    assert result.seconds >= LOAD_SECONDS
    # work went on to the end: round trips started in the last tenth of the time
    assert max(result.round_trip_starts) - min(result.round_trip_starts) > 0.9 * LOAD_SECONDS - 2.0
    # a worker who finished a session's 5 tasks was replaced by a new one, every time: all 200 at work to the end
    assert result.sessions == 200 + result.finished_annotators, (result.sessions, result.finished_annotators)
    if LOAD_SECONDS >= 120:  # sessions were completed and new workers stored too (the short mode need not see
        # it: 200 x 5 round trips before a new worker's first is 50 a second for 20 s, more than a busy machine does)
        assert len({x.annotator for x in result.stored}) > 200
    assert not no_server_errors(result), result.errors
    # 200 workers from 127.0.0.1, none of them ever refused a token or limited (only failures are counted)
    assert not {k: v for k, v in result.errors.items() if k.split(":")[1:2] in (["401"], ["429"])}, result.errors
    assert result.double_submits > 0 and result.double_submit_mismatch == 0
    assert len(result.stored) > 100, (len(result.stored), result.errors)
    check = loadgen.integrity(Database(db_url), "s1", result.stored)
    assert check["lost"] == 0 and check["over_k"] == 0 and check["duplicates"] == 0, check
    assert check["distinct_2xx_ids"] == check["stored_2xx"]
    assert {x.annotation_id for x in result.stored} <= exported_ids(db_url, tmp_path)


def test_sigkill_during_load_loses_nothing_and_leases_expire(db_url, tmp_path):
    pairs = make_build(tmp_path / "build", n_pairs=80, n_views=8)
    db = make_site(db_url, pairs, per_pair=2, tasks_per_session=8, lease_seconds=3, **{"qc.min_seconds": 0})
    srv = loadgen.Server(db_url, log_path=str(tmp_path / "server.log")).start()
    box = {}
    # 60 annotators for 16 s; a third walk away at the first network error (their leases are left open), the
    # others retry until the server is back
    runner = threading.Thread(target=lambda: box.update(r=loadgen.run_simulation(
        srv.url, "s1", 60, 18.0, think=(0.2, 0.6), double_rate=0.1, quit_on_error=1 / 3, until_empty=True,
        ramp_s=0.5)))
    runner.start()
    deadline = time.monotonic() + 8
    while time.monotonic() < deadline:  # kill once work is under way: some tasks done, many in progress
        with db.read() as s:
            done = s.scalar(select(func.count()).select_from(Task).where(Task.state == "done"))
            active = s.scalar(select(func.count()).select_from(Lease).where(Lease.state == "active"))
        if done >= 10 and active >= 20:
            break
        time.sleep(0.1)
    srv.kill()
    killed_at = time.time()
    with db.read() as s:
        open_at_kill = {l.id: l.task_id for l in s.scalars(select(Lease).where(Lease.state == "active",
                                                                                  Lease.task_id.is_not(None)))}
    time.sleep(0.5)
    srv.start()  # same port
    runner.join(60)
    srv.stop()
    result = box["r"]
    assert open_at_kill, "the kill should catch some tasks in progress"
    assert not no_server_errors(result), result.errors
    assert any(k.startswith("network") for k in result.errors), "the kill should have been seen by clients"
    check = loadgen.integrity(db, "s1", result.stored)
    assert check["lost"] == 0 and check["over_k"] == 0 and check["duplicates"] == 0, check
    assert {x.annotation_id for x in result.stored} <= exported_ids(db_url, tmp_path)
    with db.read() as s:
        leases = {l.id: l for l in s.scalars(select(Lease))}
        tasks = {t.id: t for t in s.scalars(select(Task))}
    submitted_ids = {x.task_id for x in result.stored}
    abandoned = [lid for lid in open_at_kill if lid not in submitted_ids and leases[lid].state != "submitted"]
    assert abandoned, "some leases open at the kill were never submitted"
    for lid in abandoned:
        task = tasks[open_at_kill[lid]]
        assert task.lease_id != lid, "a lease open at the kill should have expired and its task gone to someone else"
        newer = leases[task.lease_id]
        assert newer.created_at >= leases[lid].expires_at  # handed out again only once the old lease expired
        assert newer.created_at > killed_at and newer.annotator_id != leases[lid].annotator_id
    assert all(t.state == "done" for t in tasks.values()), "the queue should be worked off after the restart"
    db.dispose()
