"""Scenes and label versions as the API shows them; the JSON submission body."""

from __future__ import annotations

import datetime as dt
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from schemas.common import Origin, without_directories
from schemas.jobs import JobPublic


class SceneFromUriCreate(BaseModel):
    """POST /scenes as JSON: a log already on the server's disk, under an allowed root."""

    uri: str = Field(min_length=1, description="a path or file:// URI under an allowed root")
    name: str | None = None
    origin: Origin | None = None


class VersionPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    scene_id: int
    job_id: int
    number: int
    model_version: str
    model_id: int | None = Field(default=None, description="the registered model that labeled it")
    config: dict[str, Any]
    timings: dict[str, Any]
    metrics: dict[str, Any]
    summary: dict[str, Any]
    files: list[str] = Field(default_factory=list, description="artifact names of the run")
    recording_url: str | None = Field(default=None, description="the run's Rerun recording")
    viewer_url: str | None = Field(
        default=None, description="Rerun's web viewer opening recording_url (the server sends CORS)"
    )
    created_at: dt.datetime

    @field_validator("config", "timings", "metrics", "summary")
    @classmethod
    def _no_server_paths(cls, v: dict[str, Any]) -> dict[str, Any]:
        # The stored summary names the log and checkpoint files by their server paths.
        return without_directories(v)  # type: ignore[no-any-return]


class ScenePublic(BaseModel):
    id: int
    name: str
    source: str
    size_bytes: int
    sha256: str
    origin: Origin | None
    origin_source: str | None
    created_at: dt.datetime
    latest_version: int | None
    latest_job: JobPublic | None


class ScenesPublic(BaseModel):
    scenes: list[ScenePublic]
    count: int


class SceneSubmitted(BaseModel):
    """The 202 body of POST /scenes and POST /scenes/{id}/relabel."""

    scene: ScenePublic
    job: JobPublic


class VersionsPublic(BaseModel):
    versions: list[VersionPublic]
    count: int
