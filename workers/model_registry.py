"""Which model a worker labels a job with: the active registered model, read per job.

Promotion (POST /models/{id}/promote) needs no restart: before each job the worker reads the
active model's id (one query) and loads its checkpoint when it changed, keeping one loaded.
With no active model it labels as configured (settings.checkpoint, or oracle labels). A
configured checkpoint is registered at start-up (by its sha256), active when no model is.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from typing import Any

from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, sessionmaker

from server.db.models import ModelStatus, ModelVersion
from workers import labeling

log = logging.getLogger(__name__)

# the advisory lock that serialises registrations of workers starting together
REGISTER_LOCK = 0x6D6F64656C  # "model"


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def input_kind_of(model: Any) -> str:
    from autolabel.model_input import model_input_kind

    return str(model_input_kind(model.config.in_channels, model.meta))


def register_checkpoint(
    sessions: sessionmaker[Session], path: Path, model: Any, *, by: str
) -> int:
    """The models row of a loaded checkpoint (inserted when its sha256 is new; active when no
    model is). Returns its id."""
    sha = file_sha256(path)
    with sessions.begin() as s:
        s.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": REGISTER_LOCK})
        row = s.scalar(select(ModelVersion).where(ModelVersion.checkpoint_sha256 == sha))
        if row is not None:
            return row.id
        any_active = s.scalar(
            select(ModelVersion.id).where(ModelVersion.status == ModelStatus.active)
        )
        row = ModelVersion(
            status=ModelStatus.candidate if any_active else ModelStatus.active,
            input_kind=input_kind_of(model),
            checkpoint_path=str(Path(path).resolve()),
            checkpoint_sha256=sha,
            model_version=str(model.version),
            scene_versions=[],
            sim_mix=[],
            train={"data": model.meta.get("data"), "data_mix": model.meta.get("data_mix")},
            figures={},
            promoted_by=None if any_active else by,
            promoted_at=None if any_active else func.now(),
        )
        s.add(row)
        s.flush()
        log.info("registered %s as model %d (%s)", path, row.id, row.status)
        return row.id


class ActiveModel:
    """The model of the next job: (models.id or None, loaded model or None for oracle)."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        configured: Any | None,
        configured_id: int | None = None,
        device: str = "auto",
        index: int = 0,
    ) -> None:
        self.sessions = sessions
        self.configured = configured
        self.configured_id = configured_id
        self.device = device
        self.index = index
        self._loaded: tuple[int, Any] | None = None

    def current(self) -> tuple[int | None, Any | None]:
        with self.sessions() as s:
            row = s.execute(
                select(ModelVersion.id, ModelVersion.checkpoint_path).where(
                    ModelVersion.status == ModelStatus.active
                )
            ).first()
        if row is None:
            return self.configured_id, self.configured
        model_id, path = int(row[0]), Path(row[1])
        if model_id == self.configured_id and self.configured is not None:
            return model_id, self.configured
        if self._loaded is None or self._loaded[0] != model_id:
            self._loaded = None  # one model held besides the configured one
            self._loaded = (
                model_id,
                labeling.load_model(path, device=self.device, index=self.index),
            )
            log.info("labeling with model %d (%s)", model_id, path.name)
        return self._loaded
