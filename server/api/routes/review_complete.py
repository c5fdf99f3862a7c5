"""Completing a review: POST /scenes/{id}/elements, POST /scenes/{id}/review-complete, and
GET /scenes/{id}/review-export (server/review_export.py)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from autolabel.grid import CLASSES
from schemas.elements import HistoryPublic
from schemas.review_export import CompletionCreate, CompletionPublic, ElementCreate, ReviewExport
from server import map_query, review_export
from server.api.routes.elements import review_public, validated_geometry
from server.deps import ReaderDep, ReviewerDep, SessionDep
from server.openapi import RowId, VersionParam, errors
from server.views import scene_or_404

router = APIRouter(prefix="/scenes", tags=["review"])


@router.post(
    "/{scene_id}/elements",
    status_code=201,
    response_model=HistoryPublic,
    responses=errors(400, 404, 413),
)
def add_element(
    scene_id: RowId, body: ElementCreate, request: Request, session: SessionDep, who: ReviewerDep
) -> HistoryPublic:
    """Add an element the labels missed to the latest version (WGS84 or map metres, validated
    as an edit is). It is reviewed from then on like any other; its history opens with 'add'."""
    scene = scene_or_404(session, scene_id)
    version = map_query.version_or_404(session, scene_id, None)
    geometry = validated_geometry(
        body.geometry,
        body.crs,
        class_id=CLASSES.index(body.class_name),
        scene=scene,
        version=version,
    )
    element, review = review_export.add_element(
        session, scene, version, body, geometry, reviewer=who.name
    )
    session.commit()
    request.app.state.geojson_cache.invalidate_scene(scene_id)
    state = map_query.ElementState(element, version.number, review)
    return HistoryPublic(element=state.public(), reviews=[review_public(review)])


@router.post(
    "/{scene_id}/review-complete",
    status_code=201,
    response_model=CompletionPublic,
    responses=errors(400, 404, 409, 413),
)
def review_complete(
    scene_id: RowId,
    request: Request,
    session: SessionDep,
    who: ReviewerDep,
    body: CompletionCreate | None = None,
) -> CompletionPublic:
    """Mark the review of the latest (or `version`) version complete: 409 while an element has
    no decision. Appended to the history; the export then serves this state."""
    body = body or CompletionCreate()
    scene = scene_or_404(session, scene_id)
    version = map_query.version_or_404(session, scene_id, body.version)
    out = review_export.complete_review(
        session, scene, version, reviewer=who.name, comment=body.comment
    )
    session.commit()
    request.app.state.geojson_cache.invalidate_scene(scene_id)
    return out


@router.get("/{scene_id}/review-export", response_model=ReviewExport, responses=errors(404, 409))
def export(
    scene_id: RowId, session: SessionDep, _: ReaderDep, version: VersionParam = None
) -> ReviewExport:
    """The log reference and the reviewed map (map-frame metres) of the latest (or `version`)
    version as of its latest completion: accepted, edited and added elements as ground truth,
    rejected ones apart. 409 while the version's review is not complete."""
    scene = scene_or_404(session, scene_id)
    ver = map_query.version_or_404(session, scene_id, version)
    return review_export.review_export(session, scene, ver)
