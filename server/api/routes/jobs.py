"""GET /jobs, GET /jobs/{id}, POST /jobs/{id}/cancel."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import func, select

from schemas.jobs import JobPublic, JobsPublic, JobStatusName
from server import scenes_service
from server.db.models import Job
from server.deps import QueueDep, ReaderDep, SessionDep, SessionsDep, SubmitterDep
from server.errors import NotFound
from server.openapi import INT4_MAX, RowId, WireInt, errors

router = APIRouter(prefix="/jobs", tags=["jobs"])


@router.get("", response_model=JobsPublic)
def list_jobs(
    session: SessionDep,
    _: ReaderDep,
    status: JobStatusName | None = None,
    scene_id: Annotated[int | None, Query(ge=1, le=INT4_MAX), WireInt] = None,
    limit: Annotated[int, Query(ge=1, le=1000), WireInt] = 100,
    offset: Annotated[int, Query(ge=0, le=INT4_MAX), WireInt] = 0,
) -> JobsPublic:
    q = select(Job)
    if status is not None:
        q = q.where(Job.status == status)
    if scene_id is not None:
        q = q.where(Job.scene_id == scene_id)
    count = session.scalar(select(func.count()).select_from(q.subquery())) or 0
    jobs = session.scalars(q.order_by(Job.id.desc()).limit(limit).offset(offset))
    return JobsPublic(jobs=[JobPublic.model_validate(j) for j in jobs], count=count)


@router.get("/{job_id}", response_model=JobPublic, responses=errors(404))
def get_job(job_id: RowId, session: SessionDep, _: ReaderDep) -> JobPublic:
    job = session.get(Job, job_id)
    if job is None:
        raise NotFound(f"job {job_id} not found")
    return JobPublic.model_validate(job)


@router.post(
    "/{job_id}/cancel", response_model=JobPublic, status_code=202, responses=errors(404, 409)
)
def cancel_job(job_id: RowId, sessions: SessionsDep, queue: QueueDep, _: SubmitterDep) -> JobPublic:
    return JobPublic.model_validate(scenes_service.cancel_job(sessions, queue, job_id=job_id))
