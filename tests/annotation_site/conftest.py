"""Fixtures of the annotation site tests: every database test runs on SQLite and on PostgreSQL.

PostgreSQL: the server at $LTRRIE_TEST_PG_URL (default postgresql://postgres@127.0.0.1:5432/postgres); each test
gets a database of its own, dropped afterwards. Without a server those tests skip and say why; with CI=true they
fail instead (CI must have the server: .ci/run starts it)."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from annotation_site import loadgen
from ltrrie.synth.site_builds import make_build
from site_helpers import make_site

PG_ENV = "LTRRIE_TEST_PG_URL"
PG_DEFAULT = "postgresql://postgres@127.0.0.1:5432/postgres"
ARTIFACTS_ENV = "LTRRIE_TEST_ARTIFACTS"


def pg_admin_url() -> str:
    return os.environ.get(PG_ENV) or PG_DEFAULT


@pytest.fixture(scope="session")
def pg_server() -> str:
    url = pg_admin_url()
    why = loadgen.pg_available(url)
    if why:
        msg = f"no PostgreSQL server at {url} ({why}); set {PG_ENV} to a server's URL"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("CI=true but " + msg)
        pytest.skip(msg)
    return url


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path) -> str:
    if request.param == "sqlite":
        yield str(tmp_path / "site.db")
        return
    admin = request.getfixturevalue("pg_server")
    url = loadgen.create_pg_database(admin, "ltrrie_test")
    yield url
    loadgen.drop_pg_database(admin, url)


@pytest.fixture
def build(tmp_path) -> Path:
    """A made-up build: tmp/build/pairs.jsonl with 12 pairs and their JPEGs (320x240)."""
    return make_build(tmp_path / "build", n_pairs=12)


@pytest.fixture
def site(db_url, build):
    db = make_site(db_url, build, per_pair=2, **{"qc.min_seconds": 0})
    yield db
    db.dispose()


@pytest.fixture(scope="session")
def artifacts_dir() -> Path:
    d = Path(os.environ.get(ARTIFACTS_ENV) or Path(__file__).resolve().parent.parent / "artifacts")
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def live(request, tmp_path_factory):
    """A study (12 pairs, K=2, lease 15 min) served by a real `ltrrie annotate serve` process on a free port;
    one per test module and database. Yields (Server, db_url, admin_token)."""
    tmp = tmp_path_factory.mktemp("live")
    if request.param == "sqlite":
        url, admin = str(tmp / "site.db"), None
    else:
        admin = request.getfixturevalue("pg_server")
        url = loadgen.create_pg_database(admin, "ltrrie_live")
    pairs = make_build(tmp / "build", n_pairs=12)
    db = make_site(url, pairs, per_pair=2, **{"qc.min_seconds": 0, "tasks_per_session": 3})
    from annotation_site import security

    db.run(lambda s: (security.load_keys(s), security.set_admin_token(s, "admin-secret-token")))
    db.dispose()
    srv = loadgen.Server(url, log_path=str(tmp / "server.log")).start()
    yield srv, url, "admin-secret-token"
    srv.stop()
    if admin:
        loadgen.drop_pg_database(admin, url)


CHROMIUM = os.environ.get("LTRRIE_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium driven by Playwright (its executable path, no downloaded browser build)."""
    if not shutil.which(CHROMIUM) and not os.path.exists(CHROMIUM):
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but no chromium at {CHROMIUM} (the Makefile installs Debian's chromium)")
        pytest.skip(f"no chromium at {CHROMIUM}")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()
