"""The job boundary: run one labeling job, record its status, classify failures.

Bad input (ValueError, e.g. a SceneLogError; a missing file) fails the job at once with the
message. Transient failures (I/O, database connection) are retried with backoff by the queue;
the job row says `queued` with the last error until the attempts run out. Anything else is a bug:
recorded as `failed` (kind `internal`) with the message, and the worker keeps running.
"""

from __future__ import annotations

import contextlib
import logging
import re
import shutil
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import psycopg
import sqlalchemy.exc
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from server.db.models import Job, JobStatus, LabelVersion, Scene
from server.queue import JobCancelled, JobFailed, TransientJobError
from workers import labeling
from workers.model_registry import ActiveModel, Choice
from workers.results import write_version

log = logging.getLogger(__name__)

PROGRESS_INTERVAL_S = 0.5


TRANSIENT = (
    ConnectionError,
    TimeoutError,
    psycopg.OperationalError,
    sqlalchemy.exc.OperationalError,
    sqlalchemy.exc.DisconnectionError,
)


# How Rust's io::Error prints: Rerun's writer wraps a failed write (disk full) in a RuntimeError.
_RUST_OS_ERROR = re.compile(r"\(os error \d+\)")


def classify(exc: BaseException) -> str:
    """ "bad_input", "transient" or "internal" for an exception raised by labeling."""
    if isinstance(exc, TRANSIENT):
        return "transient"
    if isinstance(exc, RuntimeError) and _RUST_OS_ERROR.search(str(exc)):
        return "transient"  # an OSError in all but type, from a Rust library
    if isinstance(exc, FileNotFoundError | IsADirectoryError | PermissionError | ValueError):
        return "bad_input"
    if isinstance(exc, OSError):
        return "transient"
    return "internal"


class JobRunner:
    """Runs jobs in one worker process; holds the model loaded once for the process."""

    def __init__(
        self,
        *,
        sessions: sessionmaker[Session],
        artifact_dir: Path,
        models: labeling.Models,
        worker_name: str,
        max_attempts: int,
        slow_down_s: float = 0.0,
        batch_size: int = 8,
        rerun_grpc_url: str | None = None,
        active: ActiveModel | None = None,
        auto_accept_precision: float | None = None,
    ) -> None:
        self.sessions = sessions
        self.artifact_dir = Path(artifact_dir)
        self.models = models
        self.worker_name = worker_name
        self.max_attempts = max_attempts
        self.slow_down_s = slow_down_s
        self.batch_size = batch_size
        self.rerun_grpc_url = rerun_grpc_url  # the live review hub (docs/REVIEW.md), or None
        # the registered active model, read per job (None: always `models`' selection)
        self.active = active
        self.auto_accept_precision = auto_accept_precision  # None: auto-accept off

    @staticmethod
    def _claim(s: Session, job_id: int) -> Job:
        """Our job row, locked for this attempt; JobFailed when it does not exist, JobCancelled
        (recorded) when it was cancelled before it started."""
        job = s.get(Job, job_id, with_for_update=True)
        if job is None:
            raise JobFailed(f"job {job_id} does not exist")
        if job.status in (JobStatus.cancelled, JobStatus.cancelling):
            job.status = JobStatus.cancelled
            job.finished_at = func.now()
            raise JobCancelled(f"job {job_id} was cancelled before it started")
        return job

    def _start(self, job: Job, attempt: int) -> None:
        """Mark a claimed job row as this worker's running attempt."""
        job.status = JobStatus.running
        job.attempts = attempt
        job.worker = self.worker_name
        job.started_at = func.now()
        job.heartbeat_at = func.now()
        job.stage = "starting"
        job.progress = 0.0

    def run(self, job_id: int, *, attempt: int, should_abort: Callable[[], bool]) -> str:
        """Execute job `job_id` (attempt 1, 2...). Returns the final status it recorded.

        Raises TransientJobError (retry), JobFailed (no retry) or JobCancelled after
        recording them, so the queue's own row agrees with ours.
        """
        with self.sessions.begin() as s:
            job = self._claim(s, job_id)
            done = s.scalar(select(LabelVersion.id).where(LabelVersion.job_id == job_id))
            if done is not None:
                # A worker died after committing the version: the job is already finished.
                job.status = JobStatus.succeeded
                job.progress = 1.0
                return JobStatus.succeeded
            scene = s.get(Scene, job.scene_id)
            assert scene is not None
            log_path = Path(scene.log_path)
            # The number write_version will give (the queue's per-scene lock keeps it so): the
            # recording's id is scene + version (docs/REVIEW.md).
            next_version = 1 + (
                s.scalar(
                    select(func.max(LabelVersion.number)).where(LabelVersion.scene_id == scene.id)
                )
                or 0
            )
            self._start(job, attempt)
        log.info(
            "job %s started: scene %s, attempt %d, on %s",
            job_id,
            job.scene_id,
            attempt,
            self.worker_name,
        )
        out_dir = self.artifact_dir / "scenes" / str(job.scene_id) / "runs" / f"job-{job_id}"
        shutil.rmtree(out_dir, ignore_errors=True)  # a dead attempt's partial files
        progress = self._progress_writer(job_id, should_abort)
        try:
            choice = (
                self.active.for_log(log_path)
                if self.active is not None
                else Choice(None, self.models.for_log(log_path))
            )
            outcome = labeling.label_log(
                log_path,
                model=choice.model,
                out_dir=out_dir,
                progress=progress,
                batch_size=self.batch_size,
                scene_key=f"scene-{job.scene_id}",
                version=next_version,
                grpc_url=self.rerun_grpc_url,
                auto_accept_precision=self.auto_accept_precision,
            )
            if should_abort():
                raise JobCancelled(f"job {job_id} cancelled")
            if choice.note is not None:
                outcome = replace(outcome, summary=outcome.summary | {"model_note": choice.note})
            with self.sessions.begin() as s:
                write_version(s, job_id=job_id, outcome=outcome, model_id=choice.model_id)
        except JobCancelled:
            shutil.rmtree(out_dir, ignore_errors=True)
            self._finish(job_id, JobStatus.cancelled, error=None, kind=None)
            log.info("job %s cancelled", job_id)
            raise
        except Exception as exc:
            shutil.rmtree(out_dir, ignore_errors=True)
            kind = classify(exc)
            message = f"{type(exc).__name__}: {exc}"
            if kind == "transient" and attempt < self.max_attempts:
                log.warning("job %s attempt %d failed (will retry): %s", job_id, attempt, message)
                # The database may be what failed: the retry must not hinge on recording it.
                with contextlib.suppress(*TRANSIENT):
                    self._finish(job_id, JobStatus.queued, error=message, kind=kind, final=False)
                raise TransientJobError(message) from exc
            log.error("job %s failed (%s): %s", job_id, kind, message, exc_info=kind == "internal")
            self._finish(job_id, JobStatus.failed, error=message, kind=kind)
            raise JobFailed(message) from exc
        log.info("job %s succeeded", job_id)
        return JobStatus.succeeded

    def _finish(
        self, job_id: int, status: str, *, error: str | None, kind: str | None, final: bool = True
    ) -> None:
        with self.sessions.begin() as s:
            job = s.get(Job, job_id, with_for_update=True)
            if job is None:
                return
            job.status = status
            job.error = error
            job.error_kind = kind
            job.stage = status if error is None else f"{status}: {kind}"
            if final:
                job.finished_at = func.now()

    def _progress_writer(
        self, job_id: int, should_abort: Callable[[], bool]
    ) -> Callable[[float, str], None]:
        last = [0.0]

        def progress(fraction: float, stage: str) -> None:
            if should_abort():
                raise JobCancelled(f"job {job_id} cancelled")
            if self.slow_down_s:
                time.sleep(self.slow_down_s)
            now = time.monotonic()
            if now - last[0] < PROGRESS_INTERVAL_S and fraction < 1.0:
                return
            last[0] = now
            with self.sessions.begin() as s:
                s.query(Job).filter(Job.id == job_id).update(
                    {
                        Job.progress: max(0.0, min(1.0, float(fraction))),
                        Job.stage: stage[:128],
                        Job.heartbeat_at: func.now(),
                    }
                )

        return progress
