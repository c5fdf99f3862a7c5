"""The review queue as the API shows it: pending elements, riskiest first, with the reasons."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field


class QueueItemPublic(BaseModel):
    """One pending element at `position` (1 = riskiest) of the queue."""

    position: int
    element_id: int
    scene_id: int
    version: int
    element_key: str | None
    class_id: int
    class_name: str
    confidence: float = Field(description="P(right): calibrated where the model has a calibrator")
    risk: float = Field(description="what orders the queue: 1 - confidence plus the flags below")
    reason: str = Field(description="why it is here: the reasons joined")
    reasons: list[str]
    centroid_m: tuple[float, float] = Field(description="map-frame metres: where to look")
    bbox_m: tuple[float, float, float, float]
    geometry: dict[str, Any] = Field(description="GeoJSON in map-frame metres")


class QueuePublic(BaseModel):
    total: int = Field(description="pending elements in the queue (all pages)")
    offset: int
    limit: int
    next_offset: int | None
    items: list[QueueItemPublic]
