"""Map elements, reviews and the review history as the API shows them."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

ReviewStatus = Literal["pending", "accepted", "rejected", "edited", "added"]
Decision = Literal["accept", "reject", "edit"]
# what the history holds: the decisions, and "add" for an element a reviewer drew
HistoryDecision = Literal["accept", "reject", "edit", "add"]


class ElementPublic(BaseModel):
    """One element of a version; `geometry` is GeoJSON in map-frame metres (the review's, if edited)."""

    id: int
    version: int
    element_key: str | None
    class_id: int
    class_name: str
    score: float
    frames_seen: int
    geometry: dict[str, Any]
    bbox_m: tuple[float, float, float, float]
    review_status: ReviewStatus
    # who made the latest decision: a token's principal, or `auto` for an auto-accept
    reviewed_by: str | None = None


class MapPublic(BaseModel):
    scene_id: int
    version: int
    count: int
    elements: list[ElementPublic]


# A hand edit is a few hundred vertices; a runaway client must not cost the API process seconds
# of shapely validation (bodies over server.body_limit's byte cap are refused while streaming).
MAX_EDIT_VERTICES = 20_000
Position = Annotated[
    list[float], Field(min_length=2, max_length=3, description="[x, y] or [lon, lat]")
]
Comment = Annotated[str | None, Field(max_length=4000)]


class LineStringGeometry(BaseModel):
    """A divider's or curb's edited line (GeoJSON)."""

    type: Literal["LineString"]
    coordinates: list[Position] = Field(min_length=2, max_length=MAX_EDIT_VERTICES)


class PolygonGeometry(BaseModel):
    """A crossing's edited outline (GeoJSON, one ring: no holes; closed or not)."""

    type: Literal["Polygon"]
    coordinates: list[
        Annotated[list[Position], Field(min_length=3, max_length=MAX_EDIT_VERTICES)]
    ] = Field(min_length=1, max_length=1)


class ReviewVerdict(BaseModel):
    """POST /elements/{id}/review: accept or reject as labeled (no geometry)."""

    model_config = ConfigDict(extra="forbid")

    decision: Literal["accept", "reject"]
    comment: Comment = None


class ReviewEdit(BaseModel):
    """POST /elements/{id}/review: replace the element's geometry. The server also checks what
    a schema cannot say: the type fits the element's class (LineString for dividers and curbs,
    Polygon for crossings), the shape is valid and not degenerate, and it lies inside the
    version's extent (422 naming the problem)."""

    model_config = ConfigDict(extra="forbid")

    decision: Literal["edit"]
    geometry: Annotated[LineStringGeometry | PolygonGeometry, Field(discriminator="type")]
    crs: Literal["wgs84", "local"] = Field(
        default="wgs84", description="coordinates of `geometry`: WGS84 [lon, lat] or map metres"
    )
    comment: Comment = None


ReviewCreate = Annotated[ReviewVerdict | ReviewEdit, Field(discriminator="decision")]


class ReviewPublic(BaseModel):
    id: int
    element_id: int
    decision: HistoryDecision
    geometry: dict[str, Any] | None
    reviewer: str
    comment: str | None
    created_at: dt.datetime


class HistoryPublic(BaseModel):
    element: ElementPublic
    reviews: list[ReviewPublic]
