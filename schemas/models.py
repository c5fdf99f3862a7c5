"""Model versions as the API shows them, and the fine-tune request."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from schemas.jobs import JobPublic

ModelStatusName = Literal["candidate", "active", "retired"]
InputKindName = Literal["lidar", "camera", "fused"]


class ModelPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True, protected_namespaces=())

    id: int
    parent_id: int | None
    status: ModelStatusName
    input_kind: InputKindName
    model_version: str
    checkpoint_sha256: str
    calibrator_sha256: str | None
    scene_versions: list[Any] = Field(description="reviewed scene versions it was tuned on")
    sim_mix: list[Any] = Field(description="the training caches and their repeats")
    train: dict[str, Any]
    figures: dict[str, Any] = Field(description="scores on the evaluation sets and held-out scenes")
    job_id: int | None
    promoted_by: str | None
    promoted_at: dt.datetime | None
    created_at: dt.datetime


class ModelsPublic(BaseModel):
    models: list[ModelPublic]
    count: int


class FinetuneCreate(BaseModel):
    """POST /models: fine-tune `base_model` on completed reviews of `scenes`."""

    model_config = ConfigDict(extra="forbid")

    base_model: int = Field(ge=1, le=2**31 - 1)
    scenes: list[Annotated[int, Field(ge=1, le=2**31 - 1)]] = Field(min_length=1, max_length=200)
    max_steps: int = Field(ge=1, le=100_000, description="optimizer steps (bounded)")
    input: InputKindName | None = Field(
        default=None, description="must be the base model's input setting (default: it)"
    )
    batch_size: int = Field(default=2, ge=1, le=64)
    # the learning rate of every shipped LiDAR model's fine-tune step (docs/MODEL.md, "How to
    # reproduce it")
    lr: float = Field(default=3e-5, gt=0, le=1.0)
    reviews_repeat: int = Field(default=1, ge=1, le=100, description="reviewed samples per epoch")


class FinetuneQueued(BaseModel):
    job: JobPublic
