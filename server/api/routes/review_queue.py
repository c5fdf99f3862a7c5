"""GET /scenes/{id}/review-queue and GET /review-queue: pending elements, riskiest first."""

from __future__ import annotations

from fastapi import APIRouter, Query

from autolabel.grid import CLASSES
from schemas.review_queue import QueueItemPublic, QueuePublic
from server import map_query, review_queue
from server.api.routes.scenes import FilterClass
from server.deps import ReaderDep, SessionDep
from server.openapi import RowId, VersionParam, errors
from server.review_queue import QueueItem
from server.views import scene_or_404

router = APIRouter(tags=["review"])

MAX_LIMIT = 500


def _page(
    items: list[QueueItem], offset: int, limit: int, class_ids: list[int] | None
) -> QueuePublic:
    if class_ids is not None:
        items = [q for q in items if q.state.element.class_id in class_ids]
    ordered = review_queue.ranked(items)
    page = ordered[offset : offset + limit]
    out = []
    for k, q in enumerate(page):
        el = q.state.element
        out.append(
            QueueItemPublic(
                position=offset + k + 1,
                element_id=el.id,
                scene_id=q.scene_id,
                version=q.state.version_number,
                element_key=el.element_key,
                class_id=el.class_id,
                class_name=CLASSES[el.class_id],
                confidence=float(el.score),
                risk=q.risk,
                reason="; ".join(q.reasons),
                reasons=list(q.reasons),
                centroid_m=q.centroid_m,
                bbox_m=(el.min_x_m, el.min_y_m, el.max_x_m, el.max_y_m),
                geometry=q.state.geometry,
            )
        )
    nxt = offset + limit if offset + limit < len(ordered) else None
    return QueuePublic(total=len(ordered), offset=offset, limit=limit, next_offset=nxt, items=out)


OffsetQ = Query(0, ge=0, description="skip this many items")
LimitQ = Query(50, ge=1, le=MAX_LIMIT, description="items per page")


@router.get("/scenes/{scene_id}/review-queue", response_model=QueuePublic, responses=errors(404))
def scene_queue(
    scene_id: RowId,
    session: SessionDep,
    _: ReaderDep,
    version: VersionParam = None,
    offset: int = OffsetQ,
    limit: int = LimitQ,
    classes: list[str] | None = FilterClass,
) -> QueuePublic:
    """The pending elements of one scene's version, riskiest first, each with its reasons."""
    scene_or_404(session, scene_id)
    v = map_query.version_or_404(session, scene_id, version)
    items = review_queue.version_queue(session, v)
    return _page(items, offset, limit, map_query.parse_classes(classes))


@router.get("/review-queue", response_model=QueuePublic)
def all_queue(
    session: SessionDep,
    _: ReaderDep,
    offset: int = OffsetQ,
    limit: int = LimitQ,
    classes: list[str] | None = FilterClass,
) -> QueuePublic:
    """The pending elements of every scene's latest version, riskiest first."""
    items = [
        q
        for v in review_queue.latest_versions(session)
        for q in review_queue.version_queue(session, v)
    ]
    return _page(items, offset, limit, map_query.parse_classes(classes))
