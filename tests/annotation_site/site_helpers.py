"""Helpers of the annotation site tests (a module of its own name, so that it never clashes with another
folder's conftest)."""
from __future__ import annotations

import re

from annotation_site import studies
from annotation_site.db import Database, migrate


def make_site(db_url: str, pairs, per_pair: int = 2, study: str = "s1", **settings) -> Database:
    db = Database(db_url)
    migrate(db)
    studies.init_study(db, study, pairs, per_pair, settings=settings)
    return db


TASK_URL = re.compile(r".*/task/[0-9a-f]{32}$")


def start_in_browser(page, base: str, study: str, worker: str) -> None:
    """A Prolific worker's entry link in ``page``, past the instructions, on the first task with all loaded."""
    page.goto(f"{base}/s/{study}?PROLIFIC_PID={worker}&STUDY_ID=st&SESSION_ID=se")
    page.locator("button.primary").click()
    page.wait_for_url(TASK_URL)
    page.wait_for_load_state("networkidle")
