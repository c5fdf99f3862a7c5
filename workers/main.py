"""A worker process: loads the model once, then runs queue jobs until stopped (SIGINT/SIGTERM)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import socket
import time
from typing import Any

import procrastinate
import psycopg
from procrastinate.exceptions import ConnectorException, JobAborted

from server.db.engine import build_engine, build_sessionmaker
from server.queue import (
    ROLE_QUEUES,
    JobFailed,
    TransientJobError,
    build_queue,
    recover_stalled,
)
from server.settings import Settings
from workers import labeling
from workers.finetune import FinetuneRunner
from workers.model_registry import ActiveModel, register_checkpoint
from workers.runner import JobRunner

log = logging.getLogger(__name__)


def default_worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def build_worker(
    settings: Settings, *, database_url: str, name: str, install_signal_handlers: bool = True
) -> tuple[procrastinate.App, dict[str, Any], Any]:
    """(queue app, run_worker kwargs, engine) for one worker; the model is loaded here, once."""
    engine = build_engine(database_url, pool_size=2, lock_timeout_s=settings.db_lock_timeout_s)
    models = labeling.Models(
        oracle=settings.oracle,
        checkpoint=settings.checkpoint,
        device=settings.device,
        index=settings.worker_index,
    )
    sessions = build_sessionmaker(engine)
    configured = models.configured_checkpoint()
    model_id = None
    if configured is not None:
        assert settings.checkpoint is not None
        model_id = register_checkpoint(sessions, settings.checkpoint, configured, by="config")
    active = ActiveModel(sessions, models, configured_id=model_id)
    runner = JobRunner(
        sessions=sessions,
        artifact_dir=settings.artifact_dir,
        models=models,
        active=active,
        worker_name=name,
        max_attempts=settings.job_max_attempts,
        slow_down_s=settings.slow_down_s,
        batch_size=settings.batch_size,
        rerun_grpc_url=settings.rerun_grpc_url,
        auto_accept_precision=settings.auto_accept_precision if settings.auto_accept else None,
    )
    procrastinate_log = logging.getLogger("procrastinate.worker")
    if not any(isinstance(f, _HandledJobErrors) for f in procrastinate_log.filters):
        procrastinate_log.addFilter(_HandledJobErrors())
    kwargs: dict[str, Any] = {
        # labeling, fine-tunes or both (settings.worker_role)
        "queues": list(ROLE_QUEUES[settings.worker_role]),
        "name": name,
        # Labeling is CPU-bound and synchronous: one job at a time per process.
        "concurrency": 1,
        "additional_context": {
            "runner": runner,
            "finetuner": FinetuneRunner(
                sessions=sessions,
                artifact_dir=settings.artifact_dir,
                worker_name=name,
                max_attempts=settings.job_max_attempts,
                sim_data=settings.finetune_sim_data,
                eval_sets=settings.finetune_eval_sets,
                slow_down_s=settings.slow_down_s,
            ),
        },
        "update_heartbeat_interval": settings.worker_heartbeat_s,
        "stalled_worker_timeout": settings.stalled_after_s,
        "fetch_job_polling_interval": 1.0,
        "abort_job_polling_interval": 0.5,
        "install_signal_handlers": install_signal_handlers,
    }
    log.info("worker %s ready (%s jobs): %s", name, settings.worker_role, models.describe())
    return build_queue(database_url, settings=settings), kwargs, engine


RECONNECT_MAX_WAIT_S = 30.0


PARENT_CHECK_S = 1.0


async def _watch_parent(parent_pid: int | None, name: str) -> None:
    """Stop this worker when the process that started it is gone (the portable fallback of
    PR_SET_PDEATHSIG, autolabel/child_process.py): an orphan would keep labeling under a name
    the restarted service gives a new worker. It ends like a SIGKILL: its job is handed back by
    the stalled-job recovery."""
    from autolabel.child_process import parent_gone

    if parent_pid is None:
        return
    while not parent_gone(parent_pid):
        await asyncio.sleep(PARENT_CHECK_S)
    log.warning("worker %s: its parent (pid %d) is gone; stopping", name, parent_pid)
    os._exit(1)


class _HandledJobErrors(logging.Filter):
    """Procrastinate logs every failed or aborted job with its traceback; the runner has logged
    the outcome and its reason already (a traceback only for an unexpected error), so those
    records are dropped: one line per outcome, no traceback for a cancel or a bad input."""

    HANDLED = (JobFailed, TransientJobError, JobAborted)

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not isinstance(exc, self.HANDLED)


async def _sweep_stalled(app: procrastinate.App, settings: Settings, name: str) -> None:
    """server.queue.recover_stalled every RECOVERY_EVERY_S, beside the jobs (the event loop is
    free while a labeling job runs in its thread); a failed sweep waits for the next."""
    while True:
        try:
            await recover_stalled(app, settings)
        except (ConnectorException, psycopg.Error, OSError) as exc:
            log.debug("worker %s: stalled-job sweep failed: %s", name, exc)
        await asyncio.sleep(settings.recovery_every_s)


async def _work_reconnecting(
    app: procrastinate.App, kwargs: dict[str, Any], name: str, settings: Settings
) -> None:
    """Run the queue worker until cancelled, reconnecting when the database goes away.

    Procrastinate stops its worker when a side task fails, and the LISTEN connection fails
    whenever PostgreSQL restarts; a worker process must outlive that (a database restarted
    while workers run). A job cut off by the outage is requeued by the
    stalled-job recovery, since the old worker registration stops heartbeating.
    """
    wait_s = 1.0
    while True:
        started = time.monotonic()
        try:
            async with app.open_async():
                sweep = asyncio.create_task(_sweep_stalled(app, settings, name))
                try:
                    await app.run_worker_async(**kwargs)
                finally:
                    sweep.cancel()
            reason = "the queue worker stopped (its database connection failed)"
        except (ConnectorException, psycopg.Error, OSError) as exc:
            reason = f"{type(exc).__name__}: {exc}"
        if time.monotonic() - started > 60:
            wait_s = 1.0  # it ran a good while: a new outage, start the backoff again
        log.warning("worker %s: %s; reconnecting in %.0f s", name, reason, wait_s)
        await asyncio.sleep(wait_s)
        wait_s = min(2 * wait_s, RECONNECT_MAX_WAIT_S)


def run_worker(settings: Settings, *, database_url: str, name: str | None = None) -> None:
    """Run one worker on `database_url` (already migrated) until SIGINT / SIGTERM."""
    name = name or default_worker_name()
    app, kwargs, engine = build_worker(
        settings, database_url=database_url, name=name, install_signal_handlers=False
    )

    from autolabel.child_process import expected_parent, parent_gone

    parent = expected_parent()
    if parent_gone(parent):  # the parent died before this process could ask to die with it
        log.warning("worker %s: its parent (pid %s) is gone; not starting", name, parent)
        return

    async def main() -> None:
        task = asyncio.current_task()
        assert task is not None
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            # cancelling the worker is procrastinate's graceful stop (the running job finishes)
            loop.add_signal_handler(sig, task.cancel)
        watch = asyncio.create_task(_watch_parent(parent, name))
        try:
            with contextlib.suppress(asyncio.CancelledError):
                await _work_reconnecting(app, kwargs, name, settings)
        finally:
            watch.cancel()

    try:
        asyncio.run(main())
    finally:
        engine.dispose()
        log.info("worker %s stopped", name)


async def run_worker_async(settings: Settings, *, database_url: str, name: str) -> None:
    """The same, as a coroutine without signal handlers (embedding, tests); cancel to stop."""
    app, kwargs, engine = build_worker(
        settings, database_url=database_url, name=name, install_signal_handlers=False
    )
    try:
        await _work_reconnecting(app, kwargs, name, settings)
    except asyncio.CancelledError:
        pass
    finally:
        engine.dispose()
