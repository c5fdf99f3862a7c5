"""A version's elements with their review state, filtered; and the reviewed map as GeoJSON."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from autolabel.elements import GeoOrigin, MapElement, VectorMap
from autolabel.geojson_export import Crs, vector_map_to_geojson
from autolabel.grid import CLASSES
from schemas.elements import ElementPublic
from server.db.models import AUTO_REVIEWER, Element, LabelVersion, Review, ReviewCompletion, Scene
from server.errors import InvalidInput, NotFound

STATUS_OF_DECISION = {
    "accept": "accepted",
    "reject": "rejected",
    "edit": "edited",
    "add": "added",  # drawn by a reviewer (POST /scenes/{id}/elements)
}
REVIEW_STATUSES = ("pending", *STATUS_OF_DECISION.values())
CLASS_NAMES = tuple(CLASSES)


ADDED_KEY_PREFIX = "added/"  # element_key of an element a reviewer drew


def is_added(element: Element) -> bool:
    """Drawn by a reviewer rather than labeled (its first review is its 'add')."""
    return (element.element_key or "").startswith(ADDED_KEY_PREFIX)


@dataclass(frozen=True)
class ElementState:
    element: Element
    version_number: int
    review: Review | None

    @property
    def status(self) -> str:
        return STATUS_OF_DECISION[self.review.decision] if self.review else "pending"

    @property
    def display_state(self) -> str:
        """The state a reviewer sees: `auto_accepted` for an accept by the system, else status."""
        r = self.review
        if r is not None and r.decision == "accept" and r.reviewer == AUTO_REVIEWER:
            return "auto_accepted"
        return self.status

    @property
    def geometry(self) -> dict[str, Any]:
        """The reviewed geometry: an edit's, else the labeled one (map-frame metres)."""
        if self.review is not None and self.review.decision == "edit" and self.review.geometry:
            return self.review.geometry
        return self.element.geometry

    def map_element(self) -> MapElement:
        """The reviewed element (an edit's geometry), map-frame metres, keyed by element_key."""
        geom = self.geometry
        pts = np.asarray(
            geom["coordinates"][0] if geom["type"] == "Polygon" else geom["coordinates"]
        )
        el = self.element
        # the model's raw score beside the confidence (geojson_export writes both)
        raw = {"raw_score": el.attrs["raw_score"]} if "raw_score" in (el.attrs or {}) else {}
        return MapElement(el.class_id, pts[:, :2], el.score, el.element_key, attrs=raw)

    def public(self) -> ElementPublic:
        el = self.element
        return ElementPublic(
            id=el.id,
            version=self.version_number,
            element_key=el.element_key,
            class_id=el.class_id,
            class_name=CLASSES[el.class_id],
            score=el.score,
            frames_seen=el.frames_seen,
            geometry=self.geometry,
            bbox_m=(el.min_x_m, el.min_y_m, el.max_x_m, el.max_y_m),
            review_status=self.status,  # type: ignore[arg-type]
            reviewed_by=self.review.reviewer if self.review is not None else None,
        )


def version_or_404(session: Session, scene_id: int, number: int | None) -> LabelVersion:
    q = select(LabelVersion).where(LabelVersion.scene_id == scene_id)
    q = (
        q.where(LabelVersion.number == number)
        if number is not None
        else q.order_by(LabelVersion.number.desc())
    )
    version = session.scalar(q.limit(1))
    if version is None:
        what = f"version {number}" if number is not None else "label version yet"
        raise NotFound(f"scene {scene_id} has no {what}")
    return version


def latest_reviews(
    session: Session, element_ids: list[int], *, as_of: int | None = None
) -> dict[int, Review]:
    """element id -> its latest review (with `as_of`: the latest with an id <= as_of)."""
    if not element_ids:
        return {}
    last = select(func.max(Review.id)).where(Review.element_id.in_(element_ids))
    if as_of is not None:
        last = last.where(Review.id <= as_of)
    last = last.group_by(Review.element_id)
    q = select(Review).where(Review.id.in_(last))
    return {r.element_id: r for r in session.scalars(q)}


@dataclass(frozen=True)
class VersionKey:
    """What a cached map body depends on, read in ONE query (the map.geojson hot path)."""

    version_id: int
    number: int
    origin: tuple[float | None, float | None, float | None]
    review_watermark: int
    completion_watermark: int = 0  # the version's latest review completion id


def version_key(session: Session, scene_id: int, number: int | None) -> VersionKey:
    watermark = (
        select(func.coalesce(func.max(Review.id), 0))
        .join(Element, Element.id == Review.element_id)
        .where(Element.version_id == LabelVersion.id)
        .scalar_subquery()
    )
    completion = (
        select(func.coalesce(func.max(ReviewCompletion.id), 0))
        .where(ReviewCompletion.version_id == LabelVersion.id)
        .scalar_subquery()
    )
    on = LabelVersion.scene_id == Scene.id
    if number is not None:
        on = on & (LabelVersion.number == number)
    q = (
        select(
            Scene.id,
            Scene.origin_lat_deg,
            Scene.origin_lon_deg,
            Scene.origin_alt_m,
            LabelVersion.id,
            LabelVersion.number,
            watermark,
            completion,
        )
        .outerjoin(LabelVersion, on)
        .where(Scene.id == scene_id)
        .order_by(LabelVersion.number.desc().nulls_last())
        .limit(1)
    )
    row = session.execute(q).first()
    if row is None:
        raise NotFound(f"scene {scene_id} not found")
    if row[4] is None:
        what = f"version {number}" if number is not None else "label version yet"
        raise NotFound(f"scene {scene_id} has no {what}")
    return VersionKey(row[4], row[5], (row[1], row[2], row[3]), int(row[6] or 0), int(row[7] or 0))


def parse_bbox(bbox: str | None) -> tuple[float, float, float, float] | None:
    """`x0,y0,x1,y1` (two opposite corners, any order) -> (min_x, min_y, max_x, max_y); None:
    no box."""
    if bbox is None:
        return None
    try:
        vals = [float(v) for v in bbox.split(",")]
    except ValueError:
        raise InvalidInput(
            f"bbox must be 'min_x,min_y,max_x,max_y' in metres, got {bbox!r}"
        ) from None
    if len(vals) != 4 or not all(np.isfinite(vals)):
        raise InvalidInput(
            f"bbox must be 'min_x,min_y,max_x,max_y': 4 finite numbers, got {bbox!r}"
        )
    x0, y0, x1, y1 = vals
    return min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)


def parse_classes(classes: list[str] | None) -> list[int] | None:
    """Class names (repeated or comma lists) -> ids; None (no parameter): no filter."""
    names = [part for name in classes or () for part in name.split(",")]
    if not names:
        return None
    bad = [n for n in names if n not in CLASSES]
    if bad:
        raise InvalidInput(f"unknown class {bad[0]!r}; expected one of {list(CLASSES)}")
    return [CLASSES.index(n) for n in names]


def element_states(
    session: Session,
    version: LabelVersion,
    *,
    class_ids: list[int] | None = None,
    min_score: float | None = None,
    bbox_m: tuple[float, float, float, float] | None = None,
    statuses: set[str] | None = None,
    as_of: int | None = None,
) -> list[ElementState]:
    """The version's elements with their review state; with `as_of` (a review id) the states
    as they stood then, elements a reviewer added after it left out."""
    q = select(Element).where(Element.version_id == version.id)
    if class_ids is not None:
        q = q.where(Element.class_id.in_(class_ids))
    if min_score is not None:
        q = q.where(Element.score >= min_score)
    if bbox_m is not None:
        x0, y0, x1, y1 = bbox_m
        q = q.where(
            Element.max_x_m >= x0,
            Element.min_x_m <= x1,
            Element.max_y_m >= y0,
            Element.min_y_m <= y1,
        )
    elements = list(session.scalars(q.order_by(Element.id)))
    reviews = latest_reviews(session, [e.id for e in elements], as_of=as_of)
    states = [ElementState(e, version.number, reviews.get(e.id)) for e in elements]
    if as_of is not None:
        states = [s for s in states if s.review is not None or not is_added(s.element)]
    if statuses:
        states = [s for s in states if s.status in statuses]
    return states


def reviewed_geojson(
    scene: Scene,
    version: LabelVersion,
    states: list[ElementState],
    *,
    crs: Crs,
    completion: ReviewCompletion | None = None,
) -> dict[str, Any]:
    """The exported map: rejected elements out, edits with their new geometry, added elements
    in, status in props; the collection says whether (and when, by whom) the review of this
    version was marked complete (`completion`: its latest)."""
    origin = (
        GeoOrigin(scene.origin_lat_deg, scene.origin_lon_deg, scene.origin_alt_m or 0.0)
        if scene.origin_lat_deg is not None and scene.origin_lon_deg is not None
        else None
    )
    if crs == "wgs84" and origin is None:
        raise InvalidInput(f"scene {scene.id} has no geodetic origin; ask for ?crs=local")
    kept = [s for s in states if s.status != "rejected"]
    elements = []
    props = []
    for s in kept:
        elements.append(s.map_element())
        props.append(
            {
                "db_id": s.element.id,
                "frames_seen": s.element.frames_seen,
                "review_status": s.status,
                "version": version.number,
            }
        )
    return vector_map_to_geojson(
        VectorMap(tuple(elements), frame="map", origin=origin),
        crs=crs,
        properties=props,
        collection_properties={
            "scene_id": scene.id,
            "version": version.number,
            "review_complete": completion is not None,
            "review_completed_at": None
            if completion is None
            else completion.created_at.isoformat(),
            "review_completed_by": None if completion is None else completion.reviewer,
        },
    )


def latest_completion(session: Session, version: LabelVersion) -> ReviewCompletion | None:
    return session.scalar(
        select(ReviewCompletion)
        .where(ReviewCompletion.version_id == version.id)
        .order_by(ReviewCompletion.id.desc())
        .limit(1)
    )


def element_or_404(session: Session, element_id: int) -> tuple[Element, LabelVersion]:
    el = session.get(Element, element_id)
    if el is None:
        raise NotFound(f"element {element_id} not found")
    version = session.get(LabelVersion, el.version_id)
    assert version is not None
    return el, version
