"""POST /elements/{id}/review and GET /elements/{id}/history (append-only)."""

from __future__ import annotations

import shapely
from fastapi import APIRouter, Request
from sqlalchemy import select

from autolabel.elements import GeoOrigin
from autolabel.geojson_export import element_geometry, geometry_to_points
from schemas.elements import (
    HistoryPublic,
    LineStringGeometry,
    PolygonGeometry,
    ReviewCreate,
    ReviewEdit,
    ReviewPublic,
)
from server import map_query
from server.db.models import LabelVersion, Review, Scene
from server.deps import ReaderDep, ReviewerDep, SessionDep
from server.errors import InvalidInput
from server.openapi import RowId, errors

router = APIRouter(prefix="/elements", tags=["review"])


def review_public(r: Review) -> ReviewPublic:
    return ReviewPublic.model_validate(r, from_attributes=True)


def validated_geometry(
    geometry: LineStringGeometry | PolygonGeometry,
    crs: str,
    *,
    class_id: int,
    scene: Scene,
    version: LabelVersion,
) -> dict:
    """A reviewer's geometry (an edit's or an added element's) checked and converted to the
    stored form (GeoJSON, map-frame metres): type per class, finite, enough vertices, not
    degenerate, shapely-valid, inside the version's extent. InvalidInput names the problem."""
    origin = (
        GeoOrigin(scene.origin_lat_deg, scene.origin_lon_deg, scene.origin_alt_m or 0.0)
        if scene.origin_lat_deg is not None and scene.origin_lon_deg is not None
        else None
    )
    try:
        pts = geometry_to_points(geometry.model_dump(), class_id=class_id, origin=origin, crs=crs)  # type: ignore[arg-type]
    except (ValueError, TypeError) as exc:
        raise InvalidInput(f"invalid geometry: {exc}") from None
    ext = (
        version.extent_min_x_m,
        version.extent_min_y_m,
        version.extent_max_x_m,
        version.extent_max_y_m,
    )
    if None not in ext:
        area = shapely.box(*ext)
        if not area.covers(shapely.MultiPoint(pts)):
            raise InvalidInput(
                f"geometry leaves the scene extent {tuple(round(v, 1) for v in ext)} (map metres)"  # type: ignore[arg-type]
            )
    return element_geometry(pts, class_id=class_id, origin=None, crs="local")


@router.post(
    "/{element_id}/review",
    status_code=201,
    response_model=ReviewPublic,
    responses=errors(400, 404, 413),
)
def review(
    element_id: RowId, body: ReviewCreate, request: Request, session: SessionDep, who: ReviewerDep
) -> ReviewPublic:
    el, version = map_query.element_or_404(session, element_id)
    geometry = None
    if isinstance(body, ReviewEdit):
        scene = session.get(Scene, el.scene_id)
        assert scene is not None
        geometry = validated_geometry(
            body.geometry, body.crs, class_id=el.class_id, scene=scene, version=version
        )
    row = Review(
        element_id=element_id,
        decision=body.decision,
        geometry=geometry,
        reviewer=who.name,
        comment=body.comment,
    )
    session.add(row)
    session.commit()
    # This process's cache at once (the reviewer reads back what it wrote); the trigger's
    # NOTIFY tells every API process, this one included.
    request.app.state.geojson_cache.invalidate_scene(el.scene_id)
    return review_public(row)


@router.get("/{element_id}/history", response_model=HistoryPublic, responses=errors(404))
def history(element_id: RowId, session: SessionDep, _: ReaderDep) -> HistoryPublic:
    el, version = map_query.element_or_404(session, element_id)
    reviews = list(
        session.scalars(select(Review).where(Review.element_id == element_id).order_by(Review.id))
    )
    state = map_query.ElementState(el, version.number, reviews[-1] if reviews else None)
    return HistoryPublic(element=state.public(), reviews=[review_public(r) for r in reviews])
