"""SQLAlchemy 2 models: scenes, jobs, label versions, elements, reviews, review completions.

Guarantees (DESIGN.md): a run writes its version and all its elements in one transaction; a
re-run makes a new version; versions, elements and reviews are never updated or deleted (the
migration installs triggers that refuse it), so review history is append-only.
Geometry is stored portably: GeoJSON of map-frame metres + WKB + bbox columns (no PostGIS).
"""

from __future__ import annotations

import datetime as dt
import enum
from typing import Any

from sqlalchemy import (
    BigInteger,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    SmallInteger,
    String,
    Text,
    UniqueConstraint,
    func,
)
from sqlalchemy.dialects.postgresql import JSONB
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSONB, list[Any]: JSONB}


class JobStatus(enum.StrEnum):
    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    cancelling = "cancelling"
    cancelled = "cancelled"


ACTIVE_JOB_STATUSES = (JobStatus.queued, JobStatus.running, JobStatus.cancelling)
FINAL_JOB_STATUSES = (JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled)


# The reviewer name of the system's auto-accepts (a token's principal is `token-<digest>`, so no
# person can be called this): workers/results.py writes them, a person's later decision wins.
AUTO_REVIEWER = "auto"


class ReviewDecision(enum.StrEnum):
    accept = "accept"
    reject = "reject"
    edit = "edit"
    # the first entry of an element a reviewer drew (POST /scenes/{id}/elements)
    add = "add"


def _now() -> Mapped[dt.datetime]:
    return mapped_column(DateTime(timezone=True), server_default=func.now(), nullable=False)


class Scene(Base):
    __tablename__ = "scenes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(256))
    # "upload": a copy under the data dir; "uri": a path under an allowed root, not copied.
    source: Mapped[str] = mapped_column(String(16))
    log_path: Mapped[str] = mapped_column(Text)
    size_bytes: Mapped[int] = mapped_column(BigInteger)
    sha256: Mapped[str] = mapped_column(String(64))
    origin_lat_deg: Mapped[float | None] = mapped_column(Float)
    origin_lon_deg: Mapped[float | None] = mapped_column(Float)
    origin_alt_m: Mapped[float | None] = mapped_column(Float)
    # "request" (override at submit), "log" (read by the worker), or None (unknown yet).
    origin_source: Mapped[str | None] = mapped_column(String(16))
    meta: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    created_at: Mapped[dt.datetime] = _now()

    jobs: Mapped[list[Job]] = relationship(back_populates="scene", order_by="Job.id")


class Job(Base):
    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    # the scene a labeling job labels; None for a fine-tune job (kind "finetune")
    scene_id: Mapped[int | None] = mapped_column(ForeignKey("scenes.id"), index=True)
    kind: Mapped[str] = mapped_column(String(16), default="label", server_default="label")
    # a fine-tune job's request (server/models_service.py)
    params: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict, server_default="{}")
    # The procrastinate_jobs row that executes it (set right after deferring).
    queue_job_id: Mapped[int | None] = mapped_column(BigInteger, unique=True)
    status: Mapped[str] = mapped_column(String(16), default=JobStatus.queued, index=True)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stage: Mapped[str] = mapped_column(String(128), default="queued")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text)
    # "bad_input" (no retry), "transient" (retried), "internal".
    error_kind: Mapped[str | None] = mapped_column(String(16))
    worker: Mapped[str | None] = mapped_column(String(128))
    created_at: Mapped[dt.datetime] = _now()
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))

    scene: Mapped[Scene | None] = relationship(back_populates="jobs")


class LabelVersion(Base):
    __tablename__ = "label_versions"
    __table_args__ = (UniqueConstraint("scene_id", "number"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    scene_id: Mapped[int] = mapped_column(ForeignKey("scenes.id"), index=True)
    # unique: a job re-executed after a crash can never produce a second version.
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id"), unique=True)
    number: Mapped[int] = mapped_column(Integer)
    model_version: Mapped[str] = mapped_column(String(256))
    # the registered model that labeled it (models.id); None: oracle or an unregistered one
    model_id: Mapped[int | None] = mapped_column(ForeignKey("models.id"))
    config: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    timings: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    summary: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    # name -> path of the run's files (map.geojson, frames.json, recording.rrd).
    artifacts: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    # Scene extent (map-frame metres) for validating edits: bbox of the trajectory + patch.
    extent_min_x_m: Mapped[float | None] = mapped_column(Float)
    extent_min_y_m: Mapped[float | None] = mapped_column(Float)
    extent_max_x_m: Mapped[float | None] = mapped_column(Float)
    extent_max_y_m: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[dt.datetime] = _now()


class Element(Base):
    __tablename__ = "elements"
    __table_args__ = (
        Index("ix_elements_version_class", "version_id", "class_id"),
        Index("ix_elements_bbox", "version_id", "min_x_m", "max_x_m", "min_y_m", "max_y_m"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    version_id: Mapped[int] = mapped_column(ForeignKey("label_versions.id"))
    scene_id: Mapped[int] = mapped_column(ForeignKey("scenes.id"), index=True)
    # The pipeline's element_id (stable within a version), for cross-referencing frames.
    element_key: Mapped[str | None] = mapped_column(String(128))
    class_id: Mapped[int] = mapped_column(SmallInteger)
    # GeoJSON geometry in map-frame metres (LineString / Polygon) and the same as WKB.
    geometry: Mapped[dict[str, Any]] = mapped_column(JSONB)
    wkb: Mapped[bytes] = mapped_column(LargeBinary)
    min_x_m: Mapped[float] = mapped_column(Float)
    min_y_m: Mapped[float] = mapped_column(Float)
    max_x_m: Mapped[float] = mapped_column(Float)
    max_y_m: Mapped[float] = mapped_column(Float)
    score: Mapped[float] = mapped_column(Float)
    frames_seen: Mapped[int] = mapped_column(Integer, default=0)
    attrs: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)


class Review(Base):
    """One review event; an element's state is its latest review (none: 'pending')."""

    __tablename__ = "reviews"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    element_id: Mapped[int] = mapped_column(ForeignKey("elements.id"), index=True)
    decision: Mapped[str] = mapped_column(String(16))
    # For "edit": the new GeoJSON geometry in map-frame metres (+ WKB, bbox for filters).
    geometry: Mapped[dict[str, Any] | None] = mapped_column(JSONB)
    reviewer: Mapped[str] = mapped_column(String(128))
    comment: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = _now()


class ReviewCompletion(Base):
    """A reviewer marked a version's review complete (append-only, like reviews).

    `review_watermark` is the latest review id of the version at that moment: the reviewed map
    a completion stands for is the review states up to it (server/review_export.py), so later
    reviews never change what an earlier completion exported."""

    __tablename__ = "review_completions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    scene_id: Mapped[int] = mapped_column(ForeignKey("scenes.id"), index=True)
    version_id: Mapped[int] = mapped_column(ForeignKey("label_versions.id"), index=True)
    review_watermark: Mapped[int] = mapped_column(Integer)
    reviewer: Mapped[str] = mapped_column(String(128))
    comment: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = _now()


class ModelStatus(enum.StrEnum):
    candidate = "candidate"
    active = "active"  # what workers label new jobs with (at most one)
    retired = "retired"


class ModelVersion(Base):
    """A registered model: a worker's configured checkpoint, or a fine-tune's result."""

    __tablename__ = "models"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("models.id"))
    status: Mapped[str] = mapped_column(String(16), default=ModelStatus.candidate)
    input_kind: Mapped[str] = mapped_column(String(16))  # lidar | camera | fused
    checkpoint_path: Mapped[str] = mapped_column(Text)
    checkpoint_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    # the model's version string (autolabel.model.checkpoint: a hash of its weights)
    model_version: Mapped[str] = mapped_column(String(256))
    calibrator_path: Mapped[str | None] = mapped_column(Text)
    calibrator_sha256: Mapped[str | None] = mapped_column(String(64))
    # the reviewed scene versions and the simulated caches (path, repeat) it was tuned on
    scene_versions: Mapped[list[Any]] = mapped_column(JSONB, default=list)
    sim_mix: Mapped[list[Any]] = mapped_column(JSONB, default=list)
    train: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    figures: Mapped[dict[str, Any]] = mapped_column(JSONB, default=dict)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id"), unique=True)
    promoted_by: Mapped[str | None] = mapped_column(String(128))
    promoted_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    created_at: Mapped[dt.datetime] = _now()
