"""POST /elements/{id}/review and GET /elements/{id}/history (append-only)."""

from __future__ import annotations

import shapely
from fastapi import APIRouter, Request
from sqlalchemy import select

from autolabel.elements import GeoOrigin
from autolabel.geojson_export import element_geometry, geometry_to_points
from schemas.elements import HistoryPublic, ReviewCreate, ReviewPublic
from server import map_query
from server.db.models import LabelVersion, Review, Scene
from server.deps import ReaderDep, ReviewerDep, SessionDep
from server.errors import InvalidInput

router = APIRouter(prefix="/elements", tags=["review"])

# A hand edit is a few hundred vertices; a runaway client must not cost the API process seconds
# of shapely validation. Bodies over server.body_limit's byte cap are refused while streaming
# (413); this cap answers a body under it (422).
MAX_EDIT_VERTICES = 20_000


def _vertex_count(geometry: dict) -> int:
    """Positions in a GeoJSON LineString / Polygon `coordinates` (nested lists), 0 if malformed."""
    coords = geometry.get("coordinates")
    if not isinstance(coords, list):
        return 0
    if geometry.get("type") == "Polygon":
        return sum(len(ring) for ring in coords if isinstance(ring, list))
    return len(coords)


def review_public(r: Review) -> ReviewPublic:
    return ReviewPublic.model_validate(r, from_attributes=True)


def validated_geometry(
    geometry: dict | None, crs: str, *, class_id: int, scene: Scene, version: LabelVersion
) -> dict:
    """A reviewer's geometry (an edit's or an added element's) checked and converted to the
    stored form (GeoJSON, map-frame metres): type per class, finite, enough vertices, not
    degenerate, shapely-valid, inside the version's extent. InvalidInput names the problem."""
    if geometry is None:
        raise InvalidInput("a 'geometry' is needed (GeoJSON LineString or Polygon)")
    n_vertices = _vertex_count(geometry)
    if n_vertices > MAX_EDIT_VERTICES:
        raise InvalidInput(f"geometry has {n_vertices} vertices; at most {MAX_EDIT_VERTICES}")
    origin = (
        GeoOrigin(scene.origin_lat_deg, scene.origin_lon_deg, scene.origin_alt_m or 0.0)
        if scene.origin_lat_deg is not None and scene.origin_lon_deg is not None
        else None
    )
    try:
        pts = geometry_to_points(geometry, class_id=class_id, origin=origin, crs=crs)  # type: ignore[arg-type]
    except (ValueError, TypeError) as exc:
        raise InvalidInput(f"invalid geometry: {exc}") from None
    ext = (
        version.extent_min_x_m, version.extent_min_y_m, version.extent_max_x_m, version.extent_max_y_m
    )
    if None not in ext:
        area = shapely.box(*ext)
        if not area.covers(shapely.MultiPoint(pts)):
            raise InvalidInput(
                f"geometry leaves the scene extent {tuple(round(v, 1) for v in ext)} (map metres)"  # type: ignore[arg-type]
            )
    return element_geometry(pts, class_id=class_id, origin=None, crs="local")


@router.post("/{element_id}/review", status_code=201, response_model=ReviewPublic)
def review(
    element_id: int, body: ReviewCreate, request: Request, session: SessionDep, who: ReviewerDep
) -> ReviewPublic:
    el, version = map_query.element_or_404(session, element_id)
    geometry = None
    if body.decision == "edit":
        scene = session.get(Scene, el.scene_id)
        assert scene is not None
        if body.geometry is None:
            raise InvalidInput("an edit needs a 'geometry' (GeoJSON LineString or Polygon)")
        geometry = validated_geometry(
            body.geometry, body.crs, class_id=el.class_id, scene=scene, version=version
        )
    elif body.geometry is not None:
        raise InvalidInput(f"'geometry' is only allowed with decision 'edit', not {body.decision!r}")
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


@router.get("/{element_id}/history", response_model=HistoryPublic)
def history(element_id: int, session: SessionDep, _: ReaderDep) -> HistoryPublic:
    el, version = map_query.element_or_404(session, element_id)
    reviews = list(
        session.scalars(select(Review).where(Review.element_id == element_id).order_by(Review.id))
    )
    state = map_query.ElementState(el, version.number, reviews[-1] if reviews else None)
    return HistoryPublic(element=state.public(), reviews=[review_public(r) for r in reviews])
