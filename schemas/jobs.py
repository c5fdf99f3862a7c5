"""Jobs as the API shows them."""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, ConfigDict, field_validator

from schemas.common import without_directories

JobStatusName = Literal["queued", "running", "succeeded", "failed", "cancelling", "cancelled"]


class JobPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    scene_id: int | None  # None for a fine-tune job
    kind: str = "label"  # label | finetune
    status: JobStatusName
    progress: float
    stage: str
    attempts: int
    error: str | None
    error_kind: str | None
    worker: str | None
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None

    @field_validator("error")
    @classmethod
    def _no_server_paths(cls, v: str | None) -> str | None:
        # The row keeps the worker's full message (the operator's log has it too).
        return without_directories(v)


class JobsPublic(BaseModel):
    jobs: list[JobPublic]
    count: int
