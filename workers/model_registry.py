"""Which model a worker labels a job with: the active registered model, read per job.

Promotion (POST /models/{id}/promote) needs no restart: before each job the worker reads the
active model's id (one query) and loads its checkpoint when it changed, keeping one loaded.
The active model wins over the worker's own selection (workers/labeling.py:Models); with none
active the worker labels as configured (settings.checkpoint, the shipped model of each log's
setting, or oracle labels). A configured checkpoint is registered at start-up (by its
sha256), active when no model is.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, sessionmaker

from server.db.models import ModelStatus, ModelVersion
from server.storage import sha256_of
from workers import labeling

log = logging.getLogger(__name__)

# the advisory lock that serialises registrations of workers starting together
REGISTER_LOCK = 0x6D6F64656C  # "model"


def input_kind_of(model: Any) -> str:
    from autolabel.model_input import model_input_kind

    return str(model_input_kind(model.config.in_channels, model.meta))


def register_checkpoint(sessions: sessionmaker[Session], path: Path, model: Any, *, by: str) -> int:
    """The models row of a loaded checkpoint (inserted when its sha256 is new; active when no
    model is), with the calibrator beside it when there is one (autolabel/confidence: the
    labels' confidences depend on it). Returns its id."""
    from autolabel.confidence.calibrator import calibrator_path

    sha = sha256_of(path)
    calibrator = calibrator_path(Path(path))
    has_calibrator = calibrator.is_file()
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
            calibrator_path=str(calibrator.resolve()) if has_calibrator else None,
            calibrator_sha256=sha256_of(calibrator) if has_calibrator else None,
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
        models: labeling.Models,
        *,
        configured_id: int | None = None,
    ) -> None:
        self.sessions = sessions
        self.models = models  # the selection when no model is active
        self.configured_id = configured_id  # models.id of models.checkpoint, when registered
        self._loaded: tuple[int, Any] | None = None

    def for_log(self, log_path: Path) -> tuple[int | None, Any | None]:
        """(models.id, model) that labels `log_path`: the active registered model, else the
        worker's selection (its id when it is the registered configured checkpoint)."""
        with self.sessions() as s:
            row = s.execute(
                select(ModelVersion.id, ModelVersion.checkpoint_path).where(
                    ModelVersion.status == ModelStatus.active
                )
            ).first()
        if row is None or int(row[0]) == self.configured_id:
            model_id = self.configured_id if self.models.checkpoint is not None else None
            return model_id, self.models.for_log(log_path)
        model_id, path = int(row[0]), Path(row[1])
        if self._loaded is None or self._loaded[0] != model_id:
            self._loaded = None  # one model held besides the configured ones
            self._loaded = (
                model_id,
                labeling.load_model(path, device=self.models.device, index=self.models.index),
            )
            log.info("labeling with model %d (%s)", model_id, path.name)
        return self._loaded
