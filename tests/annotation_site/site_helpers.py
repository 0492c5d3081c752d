"""Helpers of the annotation site tests (a module of its own name, so that it never clashes with another
folder's conftest)."""
from __future__ import annotations

from annotation_site import studies
from annotation_site.db import Database, migrate


def make_site(db_url: str, pairs, per_pair: int = 2, study: str = "s1", **settings) -> Database:
    db = Database(db_url)
    migrate(db)
    studies.init_study(db, study, pairs, per_pair, settings=settings)
    return db
