"""Completing a review (added elements, the completion) and the reviewed scene's export.

`ReviewExport` is what `GET /scenes/{id}/review-export` answers and what `autolabel train
--from-reviews` reads: the log reference and the reviewed map (map-frame metres) of one
completed version. Accepted, edited and added elements are ground truth; rejected ones are
listed apart, so a consumer can tell "no element here" from "never looked at".
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from schemas.common import Origin
from schemas.elements import Comment, LineStringGeometry, PolygonGeometry

ExportFormat = Literal["autolabel-review-export/1"]
EXPORT_FORMAT: ExportFormat = "autolabel-review-export/1"
ClassName = Literal["divider", "ped_crossing", "boundary"]
GtStatus = Literal["accepted", "edited", "added"]


class ElementCreate(BaseModel):
    """POST /scenes/{id}/elements: an element the labels missed, drawn by a reviewer."""

    model_config = ConfigDict(extra="forbid")

    class_name: ClassName
    geometry: Annotated[LineStringGeometry | PolygonGeometry, Field(discriminator="type")] = Field(
        description="GeoJSON LineString (divider, boundary) or Polygon (ped_crossing)"
    )
    crs: Literal["wgs84", "local"] = Field(
        default="wgs84", description="coordinates of `geometry`: WGS84 [lon, lat] or map metres"
    )
    comment: Comment = None


class CompletionCreate(BaseModel):
    """POST /scenes/{id}/review-complete (the body is optional)."""

    model_config = ConfigDict(extra="forbid")

    version: int | None = Field(
        default=None, ge=1, le=2**31 - 1, description="default: the latest version"
    )
    comment: str | None = Field(default=None, max_length=4000)


class CompletionPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    scene_id: int
    version: int
    review_watermark: int = Field(description="the version's latest review id at completion")
    reviewer: str
    comment: str | None
    created_at: dt.datetime
    counts: dict[str, int] = Field(description="elements per review status at completion")


class ExportLog(BaseModel):
    """Which log the reviewed map belongs to: its stored path and content hash."""

    name: str
    path: str
    sha256: str
    size_bytes: int


class ExportElement(BaseModel):
    id: int
    element_key: str | None
    class_id: int
    class_name: ClassName
    status: Literal["accepted", "edited", "added", "rejected"]
    score: float
    geometry: dict[str, Any] = Field(description="GeoJSON, map-frame metres (an edit's geometry)")


class ReviewExport(BaseModel):
    format: ExportFormat = EXPORT_FORMAT
    scene_id: int
    version: int
    model_version: str
    log: ExportLog
    origin: Origin | None
    extent_m: tuple[float, float, float, float] | None = Field(
        description="min_x, min_y, max_x, max_y (map metres) the drive observed"
    )
    completion: CompletionPublic
    elements: list[ExportElement] = Field(description="ground truth: accepted, edited, added")
    rejected: list[ExportElement]

    def scene_version(self) -> str:
        """How a training run names the reviewed data it used: scene, version, completion."""
        return f"scene-{self.scene_id}:v{self.version}:c{self.completion.id}"
