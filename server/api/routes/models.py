"""Model versions: GET /models, GET /models/{id}, POST /models (fine-tune), POST
/models/{id}/promote (server/models_service.py)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from sqlalchemy import func, select

from schemas.jobs import JobPublic
from schemas.models import (
    FinetuneCreate,
    FinetuneQueued,
    ModelPublic,
    ModelsPublic,
    ModelStatusName,
)
from server import models_service
from server.db.models import ModelVersion
from server.deps import AdminDep, QueueDep, ReaderDep, SessionDep, SessionsDep
from server.openapi import INT4_MAX, RowId, WireInt, errors

router = APIRouter(prefix="/models", tags=["models"])


@router.get("", response_model=ModelsPublic)
def list_models(
    session: SessionDep,
    _: ReaderDep,
    status: ModelStatusName | None = None,
    limit: Annotated[int, Query(ge=1, le=1000), WireInt] = 100,
    offset: Annotated[int, Query(ge=0, le=INT4_MAX), WireInt] = 0,
) -> ModelsPublic:
    q = select(ModelVersion)
    if status is not None:
        q = q.where(ModelVersion.status == status)
    count = session.scalar(select(func.count()).select_from(q.subquery())) or 0
    rows = session.scalars(q.order_by(ModelVersion.id.desc()).limit(limit).offset(offset))
    return ModelsPublic(models=[ModelPublic.model_validate(r) for r in rows], count=count)


@router.get("/{model_id}", response_model=ModelPublic, responses=errors(404))
def get_model(model_id: RowId, session: SessionDep, _: ReaderDep) -> ModelPublic:
    return ModelPublic.model_validate(models_service.model_or_404(session, model_id))


@router.post(
    "", status_code=202, response_model=FinetuneQueued, responses=errors(400, 404, 409, 413)
)
def finetune(
    body: FinetuneCreate, sessions: SessionsDep, queue: QueueDep, _: AdminDep
) -> FinetuneQueued:
    """Queue a fine-tune of `base_model` on the completed reviews of `scenes` (bounded by
    `max_steps`; progress and cancel through /jobs/{id}). When it ends the candidate is scored
    on the evaluation sets and on completed scenes it did not tune on, and listed here as a
    `candidate`. 404 for an unknown model or scene, 409 for a scene whose review is not
    complete, 422 for another input setting than the base model's."""
    job = models_service.queue_finetune(sessions, queue, body)
    return FinetuneQueued(job=JobPublic.model_validate(job))


@router.post("/{model_id}/promote", response_model=ModelPublic, responses=errors(404, 409))
def promote(model_id: RowId, session: SessionDep, who: AdminDep) -> ModelPublic:
    """Make the model the one workers label new jobs with (no restart); the active one before
    it is retired. 409 when it is already active or reads another input setting (lidar,
    camera, fused) than the active model."""
    row = models_service.promote(session, model_id, by=who.name)
    session.commit()
    return ModelPublic.model_validate(row)
