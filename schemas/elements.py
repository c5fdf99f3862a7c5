"""Map elements, reviews and the review history as the API shows them."""

from __future__ import annotations

import datetime as dt
from typing import Any, Literal

from pydantic import BaseModel, Field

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


class MapPublic(BaseModel):
    scene_id: int
    version: int
    count: int
    elements: list[ElementPublic]


class ReviewCreate(BaseModel):
    """POST /elements/{id}/review. `geometry` (GeoJSON) is required for, and only for, edit."""

    decision: Decision
    geometry: dict[str, Any] | None = None
    crs: Literal["wgs84", "local"] = Field(
        default="wgs84", description="coordinates of `geometry`: WGS84 [lon, lat] or map metres"
    )
    comment: str | None = Field(default=None, max_length=4000)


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
