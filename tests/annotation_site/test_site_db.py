"""Schema (migrations vs models), study import and re-import, pairs-file errors. SQLite and PostgreSQL."""
from __future__ import annotations

import json

import pytest
from sqlalchemy import func, select

from annotation_site import loadgen, studies
from annotation_site.db import Database, current_revision, head_revision, migrate
from annotation_site.models import Base, Pair, Task
from ltrrie.core.errors import InputError

from site_helpers import make_site


def test_migrations_match_models(db_url):
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    db = Database(db_url)
    migrate(db)
    migrate(db)  # a second run is a no-op
    assert current_revision(db) == head_revision()
    with db.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata)
    assert diff == [], diff
    if db.is_sqlite:
        with db.engine.connect() as conn:
            assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
            assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() >= 5000
    db.dispose()


def counts(db):
    with db.read() as s:
        return (s.scalar(select(func.count()).select_from(Pair)), s.scalar(select(func.count()).select_from(Task)))


def test_init_reimport_adds_nothing_twice_and_k_changes(db_url, build):
    db = make_site(db_url, build, per_pair=2)
    assert counts(db) == (12, 24)
    again = studies.init_study(db, "s1", build, None)
    assert (again.pairs_added, again.pairs_unchanged, again.tasks_added) == (0, 12, 0)
    assert counts(db) == (12, 24)
    more = studies.init_study(db, "s1", build, 3)
    assert more.tasks_added == 12 and counts(db) == (12, 36)
    fewer = studies.init_study(db, "s1", build, 1)
    assert fewer.tasks_removed == 24 and counts(db) == (12, 12)
    # a pairs file with new lines extends the study
    lines = build.read_text().splitlines()
    extra = json.loads(lines[0])
    extra["pair_id"] = "new-one"
    build.write_text("\n".join(lines + [json.dumps(extra)]) + "\n")
    rep = studies.init_study(db, "s1", build, None)
    assert rep.pairs_added == 1 and counts(db) == (13, 13)
    with db.read() as s:
        assert s.scalar(select(Pair.seq).where(Pair.pair_id == "new-one")) == 13
    db.dispose()


def _edit(build, fn):
    lines = [json.loads(x) for x in build.read_text().splitlines()]
    fn(lines)
    build.write_text("".join(json.dumps(x) + "\n" for x in lines))


@pytest.mark.parametrize("edit, message, line", [
    (lambda ls: ls[3]["target"].update(image="../../../etc/passwd"), "without '..'", 4),
    (lambda ls: ls[3]["target"].update(image="/etc/passwd"), "relative", 4),
    (lambda ls: ls[2]["receptacle"].update(image="scenes/none.jpg"), "no such file", 3),
    (lambda ls: ls[1]["target"].update(bbox=[10, 10, 5, 20]), "not inside", 2),
    (lambda ls: ls[1]["target"]["candidates"][0].update(bbox=[0, 0, 9999, 10]), "candidates[0]", 2),
    (lambda ls: ls[5].update(pair_id=ls[0]["pair_id"]), "also on line 1", 6),
    (lambda ls: ls[0].pop("env_id"), "env_id", 1),
])
def test_pairs_file_errors_name_the_line(db_url, build, edit, message, line):
    _edit(build, edit)
    db = Database(db_url)
    migrate(db)
    with pytest.raises(InputError) as e:
        studies.init_study(db, "s1", build, 2)
    assert message in str(e.value) and e.value.line == line
    assert counts(db) == (0, 0)  # nothing stored
    db.dispose()


def test_image_sizes_read_when_missing(tmp_path, build):
    _edit(build, lambda ls: [x[s].pop(k) for x in ls for s in ("target", "receptacle") for k in ("width", "height")])
    rows = studies.read_pairs(build)
    assert rows[0][0]["target"]["width"] == 320 and rows[0][0]["target"]["height"] == 240


def test_settings(db_url, build):
    assert studies.parse_setting("qc.min_seconds=4.5") == ("qc.min_seconds", 4.5)
    assert studies.parse_setting("completion_url=https://x/y?cc={code}")[1] == "https://x/y?cc={code}"
    with pytest.raises(InputError, match="unknown setting"):
        studies.parse_setting("nonsense=1")
    db = make_site(db_url, build, **{"qc.min_words": 2, "tasks_per_session": 4})
    with db.read() as s:
        cfg = studies.merged_config(studies.get_study(s, "s1").config)
    assert cfg["qc"]["min_words"] == 2 and cfg["tasks_per_session"] == 4 and cfg["qc"]["min_seconds"] == 10.0
    assert cfg["completion_code"]
    db.dispose()


def test_a_dropped_postgresql_connection_costs_no_transaction(pg_server):
    """The server ends the pooled connections (a restart, an idle timeout): the next write transaction runs on a
    fresh connection instead of failing (no pre-ping round trip is spent on every checkout for this)."""
    import psycopg
    from sqlalchemy import text

    url = loadgen.create_pg_database(pg_server, "ltrrie_test")
    db = Database(url)
    try:
        with db.engine.connect() as c:
            pid = c.execute(text("SELECT pg_backend_pid()")).scalar()
        with psycopg.connect(pg_server.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as admin:
            admin.execute("SELECT pg_terminate_backend(%s)", (pid,))
        assert db.run(lambda s: s.execute(text("SELECT pg_backend_pid()")).scalar()) != pid
    finally:
        db.dispose()
        loadgen.drop_pg_database(pg_server, url)
