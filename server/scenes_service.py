"""Scene submission, relabel and cancel: our rows and the queue job kept consistent."""

from __future__ import annotations

import logging
from pathlib import Path

import procrastinate
from procrastinate.exceptions import AlreadyEnqueued
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, sessionmaker

from schemas.common import Origin
from server.db.models import ACTIVE_JOB_STATUSES, FINAL_JOB_STATUSES, Job, JobStatus, Scene
from server.errors import Conflict, NotFound
from server.queue import LABEL_TASK, SETTLE_CANCELLING_SQL, scene_lock

log = logging.getLogger(__name__)


def create_scene(
    session: Session,
    *,
    name: str,
    source: str,
    log_path: Path,
    size_bytes: int,
    sha256: str,
    origin: Origin | None,
    topics: dict[str, int],
    log_origin: Origin | None = None,
) -> Scene:
    """A new scene row. `origin` (the request's) wins over `log_origin` (the log's own)."""
    origin_source = "request" if origin else ("log" if log_origin else None)
    origin = origin or log_origin
    scene = Scene(
        name=name[:256],
        source=source,
        log_path=str(log_path),
        size_bytes=size_bytes,
        sha256=sha256,
        origin_lat_deg=origin.lat_deg if origin else None,
        origin_lon_deg=origin.lon_deg if origin else None,
        origin_alt_m=origin.alt_m if origin else None,
        origin_source=origin_source,
        meta={"topics": topics},
    )
    session.add(scene)
    session.flush()
    return scene


def enqueue_label_job(
    sessions: sessionmaker[Session], queue: procrastinate.App, *, scene_id: int
) -> Job:
    """A new job for the scene, committed, then deferred under the scene's locks.

    The row is committed before deferring so a worker that picks the queue job at once finds it.
    """
    with sessions.begin() as s:
        scene = s.get(Scene, scene_id, with_for_update=True)
        if scene is None:
            raise NotFound(f"scene {scene_id} not found")
        # a cancel whose worker had died is done once its queue job has ended
        s.execute(text(SETTLE_CANCELLING_SQL))
        active = s.scalar(
            select(Job).where(Job.scene_id == scene_id, Job.status.in_(ACTIVE_JOB_STATUSES))
        )
        if active is not None:
            raise Conflict(f"scene {scene_id} already has job {active.id} ({active.status})")
        job = Job(scene_id=scene_id, status=JobStatus.queued, stage="queued", progress=0.0)
        s.add(job)
        s.flush()
        job_id = job.id
    lock = scene_lock(scene_id)
    try:
        queue_job_id = (
            queue.tasks[LABEL_TASK].configure(lock=lock, queueing_lock=lock).defer(job_id=job_id)
        )
    except AlreadyEnqueued:
        mark_job(sessions, job_id, JobStatus.failed, "a job for this scene is already queued")
        raise Conflict(f"scene {scene_id} already has a queued job") from None
    except Exception as exc:
        mark_job(
            sessions, job_id, JobStatus.failed, f"could not queue: {type(exc).__name__}: {exc}"
        )
        raise
    return record_queue_job(sessions, job_id, queue_job_id)


def record_queue_job(sessions: sessionmaker[Session], job_id: int, queue_job_id: int) -> Job:
    """Our job row `job_id` linked to its Procrastinate job, as the client sees it."""
    with sessions.begin() as s:
        queued = s.get(Job, job_id)
        assert queued is not None
        queued.queue_job_id = queue_job_id
    return queued


def mark_job(sessions: sessionmaker[Session], job_id: int, status: str, error: str) -> None:
    with sessions.begin() as s:
        job = s.get(Job, job_id)
        if job is not None:
            job.status, job.error, job.finished_at = status, error, func.now()


def cancel_job(sessions: sessionmaker[Session], queue: procrastinate.App, *, job_id: int) -> Job:
    """Queued: cancelled at once. Running: abort requested, the worker stops at its next step."""
    with sessions.begin() as s:
        job = s.get(Job, job_id, with_for_update=True)
        if job is None:
            raise NotFound(f"job {job_id} not found")
        if job.status in FINAL_JOB_STATUSES:
            raise Conflict(f"job {job_id} is already {job.status}")
        manager = queue.job_manager
        if (
            job.queue_job_id is not None
            and job.status == JobStatus.queued
            and manager.cancel_job_by_id(job.queue_job_id)
        ):
            job.status = JobStatus.cancelled
            job.stage = "cancelled before it started"
            job.finished_at = func.now()
        else:
            if job.queue_job_id is not None:
                manager.cancel_job_by_id(job.queue_job_id, abort=True)
            job.status = JobStatus.cancelling
            job.stage = "cancel requested"
            s.flush()
            # its queue job may have ended already (its worker died): then nothing runs it again
            s.execute(text(SETTLE_CANCELLING_SQL))
        s.flush()
        s.refresh(job)  # server-side timestamps, so the row reads back after the commit
        return job
