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
from dataclasses import dataclass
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


def log_inputs(log_path: Path) -> tuple[bool, bool]:
    """(has LiDAR sweeps, has camera images) of a scene log."""
    from autolabel.io.mcap_reader import SceneLogReader

    with SceneLogReader(log_path, require_lidar=False) as reader:
        return reader.has_lidar, bool(reader.image_topics)


def unreadable_by(kind: str, log_path: Path) -> str | None:
    """Why a model of input setting `kind` cannot label `log_path` (None: it can)."""
    from autolabel.model_input import choose_input

    has_lidar, has_cameras = log_inputs(log_path)
    try:
        choose_input(
            "auto",
            model_kind=kind,  # type: ignore[arg-type]
            has_lidar=has_lidar,
            has_cameras=has_cameras,
            where=log_path.name,
        )
    except ValueError as exc:
        return str(exc)
    return None


@dataclass(frozen=True)
class Choice:
    """The model of one job: its models.id (None: not registered, or oracle), the loaded model
    (None: oracle labels) and, when the active model could not read the log, why not."""

    model_id: int | None
    model: Any | None
    note: str | None = None


class ActiveModel:
    """The model of the next job (`for_log`)."""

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

    def for_log(self, log_path: Path) -> Choice:
        """The model that labels `log_path`: the active registered model when the log feeds its
        input setting, else the worker's selection (its id when it is the registered
        configured checkpoint; with a note naming why the active model was passed over)."""
        with self.sessions() as s:
            row = s.execute(
                select(
                    ModelVersion.id, ModelVersion.checkpoint_path, ModelVersion.input_kind
                ).where(ModelVersion.status == ModelStatus.active)
            ).first()
        note = None
        if row is not None and int(row[0]) != self.configured_id:
            why = unreadable_by(str(row[2]), log_path)
            if why is None:
                return Choice(*self._active(int(row[0]), Path(row[1])))
            note = (
                f"the active model {int(row[0])} reads {row[2]} input and {why}: labeled with "
                f"{self.models.describe()} instead"
            )
            log.warning("%s", note)
        model_id = self.configured_id if self.models.checkpoint is not None else None
        return Choice(model_id, self.models.for_log(log_path), note)

    def _active(self, model_id: int, path: Path) -> tuple[int, Any]:
        if self._loaded is None or self._loaded[0] != model_id:
            self._loaded = None  # one model held besides the configured ones
            self._loaded = (
                model_id,
                labeling.load_model(path, device=self.models.device, index=self.models.index),
            )
            log.info("labeling with model %d (%s)", model_id, path.name)
        return self._loaded
