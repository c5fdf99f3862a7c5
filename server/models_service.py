"""Model versions: listing, promotion, and queueing a fine-tune on completed reviews.

A fine-tune job (jobs.kind "finetune", no scene) carries its request in `jobs.params`: the base
model, the review exports of the scenes it tunes on (read when it is queued, so a later review
changes nothing), those of up to HELD_OUT completed scenes it does not tune on (scored after),
and the training bounds. The worker (workers/finetune.py) writes the candidate model and the
job's success in one transaction; a failed or cancelled run leaves no model.
"""

from __future__ import annotations

import procrastinate
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from schemas.models import FinetuneCreate
from server import map_query, review_export
from server.db.models import (
    Job,
    JobStatus,
    LabelVersion,
    ModelStatus,
    ModelVersion,
    ReviewCompletion,
    Scene,
)
from server.errors import Conflict, InvalidInput, NotFound
from server.queue import FINETUNE_TASK
from server.scenes_service import mark_job, record_queue_job

# completed scenes outside the tuning set that a fine-tune scores its candidate on (the most
# recently completed first): enough to see a regression, few enough to keep the job short
HELD_OUT = 5


def model_or_404(session: Session, model_id: int) -> ModelVersion:
    row = session.get(ModelVersion, model_id)
    if row is None:
        raise NotFound(f"model {model_id} not found")
    return row


def promote(session: Session, model_id: int, *, by: str) -> ModelVersion:
    """Make `model_id` the active model and retire the one before; the caller commits.
    Workers pick it up at their next job. Conflict for a model of another input setting than
    the active one's (the deployment's)."""
    row = session.get(ModelVersion, model_id, with_for_update=True)
    if row is None:
        raise NotFound(f"model {model_id} not found")
    if row.status == ModelStatus.active:
        raise Conflict(f"model {model_id} is already active")
    active = session.scalar(select(ModelVersion).where(ModelVersion.status == ModelStatus.active))
    if active is not None and active.input_kind != row.input_kind:
        # the deployment labels with its active model's input; workers would pass a model of
        # another setting over on every log that cannot feed it (workers/model_registry.py)
        raise Conflict(
            f"model {model_id} reads {row.input_kind} input, the deployment's active model "
            f"{active.id} reads {active.input_kind}: promote a {active.input_kind} model"
        )
    session.execute(
        update(ModelVersion)
        .where(ModelVersion.status == ModelStatus.active)
        .values(status=ModelStatus.retired)
    )
    session.flush()
    row.status = ModelStatus.active
    row.promoted_by = by
    row.promoted_at = func.now()
    session.flush()
    session.refresh(row)
    return row


def _completed_export(session: Session, scene_id: int) -> dict:
    """The review export of the scene's latest version (JSON-ready); 404 / 409 naming why not."""
    scene = session.get(Scene, scene_id)
    if scene is None:
        raise NotFound(f"scene {scene_id} not found (deleted, or never submitted)")
    try:
        version = map_query.version_or_404(session, scene_id, None)
    except NotFound:
        raise Conflict(f"scene {scene_id} has no label version, so no completed review") from None
    if map_query.latest_completion(session, version) is None:
        raise Conflict(
            f"scene {scene_id} version {version.number}: its review is not complete "
            f"(POST /scenes/{scene_id}/review-complete first)"
        )
    return review_export.review_export(session, scene, version).model_dump(mode="json")


def _held_out(session: Session, exclude: set[int]) -> list[dict]:
    """Exports of the most recently completed latest versions of other scenes."""
    latest = (
        select(LabelVersion.scene_id, func.max(LabelVersion.number).label("number"))
        .group_by(LabelVersion.scene_id)
        .subquery()
    )
    q = (
        select(LabelVersion.scene_id)
        .join(
            latest,
            (latest.c.scene_id == LabelVersion.scene_id) & (latest.c.number == LabelVersion.number),
        )
        .join(ReviewCompletion, ReviewCompletion.version_id == LabelVersion.id)
        .where(LabelVersion.scene_id.not_in(exclude))
        .group_by(LabelVersion.scene_id)
        .order_by(func.max(ReviewCompletion.id).desc())
        .limit(HELD_OUT)
    )
    return [_completed_export(session, sid) for sid in session.scalars(q)]


def queue_finetune(
    sessions: sessionmaker[Session], queue: procrastinate.App, body: FinetuneCreate
) -> Job:
    """Check the request, commit the job with its exports, then defer it."""
    if len(set(body.scenes)) != len(body.scenes):
        raise InvalidInput(f"scenes lists a scene twice: {body.scenes}")
    with sessions.begin() as s:
        base = model_or_404(s, body.base_model)
        if body.input is not None and body.input != base.input_kind:
            raise InvalidInput(
                f"base model {base.id} reads {base.input_kind} input; a fine-tune keeps it "
                f"(asked for {body.input})"
            )
        exports = [_completed_export(s, sid) for sid in body.scenes]
        params = {
            "base_model": base.id,
            "input": base.input_kind,
            "max_steps": body.max_steps,
            "batch_size": body.batch_size,
            "lr": body.lr,
            "reviews_repeat": body.reviews_repeat,
            "exports": exports,
            "held_out": _held_out(s, set(body.scenes)),
        }
        job = Job(
            scene_id=None,
            kind="finetune",
            params=params,
            status=JobStatus.queued,
            stage="queued",
            progress=0.0,
        )
        s.add(job)
        s.flush()
        job_id = job.id
    try:
        queue_job_id = queue.tasks[FINETUNE_TASK].defer(job_id=job_id)
    except Exception as exc:
        mark_job(
            sessions, job_id, JobStatus.failed, f"could not queue: {type(exc).__name__}: {exc}"
        )
        raise
    return record_queue_job(sessions, job_id, queue_job_id)
