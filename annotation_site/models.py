"""Database tables (SQLAlchemy 2). The schema is created and changed only by the alembic migrations in
``migrations/versions``; a test checks these models and the migrations agree.

Queue invariants held by the schema itself:
- a pair has ``per_pair`` task rows (slots); a slot holds at most one annotation that is not rejected
  (partial unique index ``uq_annotations_live_task``), so no pair is ever over K;
- an annotator is handed a pair at most once (``uq_leases_pair_annotator``) and annotates it at most once;
- a submission key is stored once per annotator (``uq_annotations_submission``): a retried submit finds it.
Times are UNIX seconds (floats, UTC).
"""
from __future__ import annotations

from typing import Any, Optional

from sqlalchemy import JSON, Boolean, Float, ForeignKey, Index, Integer, String, Text, UniqueConstraint, text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON}


class SiteSetting(Base):
    """Site-wide secrets: the HMAC key for tokens, the salt of annotator hashes, the admin token's hash."""

    __tablename__ = "site_settings"
    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


class AdminSession(Base):
    """A login on /admin; its signed cookie names the row. Logging out sets ``ended_at`` (so a copied cookie is
    refused from then on); "log out everywhere" and a new admin token end them all."""

    __tablename__ = "admin_sessions"
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    created_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float)
    ended_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)


class Study(Base):
    __tablename__ = "studies"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    per_pair: Mapped[int] = mapped_column(Integer)
    config: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[float] = mapped_column(Float)


class Pair(Base):
    __tablename__ = "pairs"
    __table_args__ = (UniqueConstraint("study_id", "pair_id", name="uq_pairs_study_pair"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"), index=True)
    pair_id: Mapped[str] = mapped_column(String(256))
    seq: Mapped[int] = mapped_column(Integer, comment="1-based import order in the study (SoSci BXnn maps to seq nn)")
    pub: Mapped[str] = mapped_column(String(32), unique=True, comment="random public id used in image URLs")
    env_id: Mapped[str] = mapped_column(String(256))
    image_root: Mapped[str] = mapped_column(Text, comment="folder the record's image paths are relative to")
    images_root: Mapped[Optional[str]] = mapped_column(
        Text, nullable=True, comment="another folder the images may resolve into (annotate init --images-root)")
    data: Mapped[dict[str, Any]] = mapped_column(JSON, comment="the ltrrie.core.records.Pair record")
    is_gold: Mapped[bool] = mapped_column(Boolean, default=False)
    gold: Mapped[Optional[dict[str, Any]]] = mapped_column(JSON, nullable=True, comment="what a gold task expects")
    created_at: Mapped[float] = mapped_column(Float)


class Task(Base):
    """One of the K slots of a pair."""

    __tablename__ = "tasks"
    __table_args__ = (
        UniqueConstraint("pair_id", "slot", name="uq_tasks_pair_slot"),
        Index("ix_tasks_open", "study_id", "state", "slot", "order_key"),
        Index("ix_tasks_expiry", "study_id", "state", "lease_expires_at"),
    )
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    pair_id: Mapped[int] = mapped_column(ForeignKey("pairs.id"), index=True)
    slot: Mapped[int] = mapped_column(Integer)
    order_key: Mapped[int] = mapped_column(Integer, comment="random order of hand-out within a slot round")
    state: Mapped[str] = mapped_column(String(8), default="open")
    lease_id: Mapped[Optional[str]] = mapped_column(String(32), nullable=True,
                                                   comment="the lease holding the slot (leased) or whose annotation fills it (done)")
    lease_expires_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)


class Annotator(Base):
    __tablename__ = "annotators"
    __table_args__ = (UniqueConstraint("study_id", "hash", name="uq_annotators_study_hash"),)
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"), index=True)
    hash: Mapped[str] = mapped_column(String(32), comment="salted hash of platform + platform id; the only id exported")
    platform: Mapped[str] = mapped_column(String(16))
    platform_id: Mapped[str] = mapped_column(Text, comment="raw platform id, for paying/rejecting on the platform; never exported")
    review: Mapped[Optional[str]] = mapped_column(String(8), nullable=True, comment="last decision for the annotator as a whole")
    created_at: Mapped[float] = mapped_column(Float)


class WorkSession(Base):
    """One visit of an annotator (a Prolific SESSION_ID, an MTurk assignmentId, an invite link's use)."""

    __tablename__ = "sessions"
    __table_args__ = (UniqueConstraint("annotator_id", "platform_session", name="uq_sessions_annotator_platform"),)
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    annotator_id: Mapped[int] = mapped_column(ForeignKey("annotators.id"), index=True)
    platform_session: Mapped[str] = mapped_column(String(256), default="")
    params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict, comment="platform URL parameters (completion URL)")
    created_at: Mapped[float] = mapped_column(Float)
    completed_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)


class Invite(Base):
    __tablename__ = "invites"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[float] = mapped_column(Float)


class Lease(Base):
    """A hand-out of a pair to an annotator; its id is the task id the annotator sees."""

    __tablename__ = "leases"
    __table_args__ = (
        UniqueConstraint("pair_id", "annotator_id", name="uq_leases_pair_annotator"),
        Index("ix_leases_session_state", "session_id", "state"),
    )
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    pair_id: Mapped[int] = mapped_column(ForeignKey("pairs.id"))
    task_id: Mapped[Optional[int]] = mapped_column(ForeignKey("tasks.id"), nullable=True, comment="null for gold tasks")
    annotator_id: Mapped[int] = mapped_column(ForeignKey("annotators.id"), index=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id"))
    state: Mapped[str] = mapped_column(String(10), default="active")
    created_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float)


class Annotation(Base):
    __tablename__ = "annotations"
    __table_args__ = (
        UniqueConstraint("annotator_id", "submission_key", name="uq_annotations_submission"),
        UniqueConstraint("pair_id", "annotator_id", name="uq_annotations_pair_annotator"),
        Index("uq_annotations_live_task", "task_id", unique=True,
              sqlite_where=text("status != 'rejected' AND task_id IS NOT NULL"),
              postgresql_where=text("status != 'rejected' AND task_id IS NOT NULL")),
        Index("ix_annotations_study_norm", "study_id", "norm_hash"),
        Index("ix_annotations_study_created", "study_id", "created_at"),
        Index("ix_annotations_session", "session_id"),
    )
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    pair_id: Mapped[int] = mapped_column(ForeignKey("pairs.id"), index=True)
    task_id: Mapped[Optional[int]] = mapped_column(ForeignKey("tasks.id"), nullable=True)
    lease_id: Mapped[Optional[str]] = mapped_column(ForeignKey("leases.id"), nullable=True, unique=True)
    annotator_id: Mapped[int] = mapped_column(ForeignKey("annotators.id"), index=True)
    session_id: Mapped[Optional[str]] = mapped_column(ForeignKey("sessions.id"), nullable=True)
    submission_key: Mapped[str] = mapped_column(String(128))
    instruction: Mapped[str] = mapped_column(Text)
    norm_hash: Mapped[str] = mapped_column(String(40), comment="hash of the normalised instruction (exact duplicates)")
    target_bbox: Mapped[list[Any]] = mapped_column(JSON)
    receptacle_bbox: Mapped[list[Any]] = mapped_column(JSON)
    target_instance_id: Mapped[Optional[int]] = mapped_column(Integer, nullable=True)
    receptacle_instance_id: Mapped[Optional[int]] = mapped_column(Integer, nullable=True)
    target_class: Mapped[Optional[str]] = mapped_column(String(128), nullable=True)
    receptacle_class: Mapped[Optional[str]] = mapped_column(String(128), nullable=True)
    target_choice: Mapped[str] = mapped_column(String(10), default="original", comment="original, candidate or drawn")
    receptacle_choice: Mapped[str] = mapped_column(String(10), default="original")
    seconds: Mapped[Optional[float]] = mapped_column(Float, nullable=True, comment="server-side time on task")
    client_seconds: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    status: Mapped[str] = mapped_column(String(8), default="pending")
    qc_flags: Mapped[list[Any]] = mapped_column(JSON, default=list)
    is_gold: Mapped[bool] = mapped_column(Boolean, default=False)
    origin: Mapped[str] = mapped_column(String(16), default="site", comment="site or sosci")
    created_at: Mapped[float] = mapped_column(Float)
    reviewed_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
