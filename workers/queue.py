"""The Procrastinate app: the per-scene labeling task and the stalled-job recovery task.

One PostgreSQL holds both our tables and the queue. Per scene, `queueing_lock` keeps at most one
queued job and `lock` keeps two workers from labeling it at once. A worker killed with SIGKILL
stops heartbeating; the periodic `recover_stalled_jobs` task (run by any live worker) sends its
`doing` job back to `todo`, and the re-run finds either no version (labels again) or the
committed one (labels.job_id is unique), so exactly one version results.
"""

from __future__ import annotations

import logging
from typing import Any

import procrastinate
from procrastinate.exceptions import JobAborted

from server.settings import Settings
from workers.errors import JobCancelled, JobFailed, TransientJobError

log = logging.getLogger(__name__)

LABEL_QUEUE = "label"
MAINTENANCE_QUEUE = "maintenance"
LABEL_TASK = "label_scene"
# a fine-tune (workers/finetune.py) runs on the label queue: any worker takes it, one job at a
# time, so the others keep labeling
FINETUNE_TASK = "finetune_model"


def scene_lock(scene_id: int) -> str:
    return f"scene-{scene_id}"


def build_queue(conninfo: str, *, settings: Settings, sync: bool = False) -> procrastinate.App:
    """The queue app on `conninfo`: `sync=True` for the API process (defer, cancel only)."""
    connector: Any = (
        procrastinate.SyncPsycopgConnector(conninfo=conninfo)
        if sync
        else procrastinate.PsycopgConnector(conninfo=conninfo)
    )
    app = procrastinate.App(connector=connector)
    retry = procrastinate.RetryStrategy(
        # procrastinate counts retries; the setting counts runs.
        max_attempts=settings.job_max_attempts - 1,
        exponential_wait=int(settings.retry_wait_s),
        retry_exceptions={TransientJobError},
    )

    @app.task(name=LABEL_TASK, queue=LABEL_QUEUE, pass_context=True, retry=retry)
    def label_scene(context: procrastinate.JobContext, job_id: int) -> str:
        runner = context.additional_context["runner"]
        assert context.job is not None
        try:
            return str(
                runner.run(
                    job_id, attempt=context.job.attempts + 1, should_abort=context.should_abort
                )
            )
        except JobCancelled as exc:
            raise JobAborted(str(exc)) from exc
        except JobFailed:
            raise

    @app.task(name=FINETUNE_TASK, queue=LABEL_QUEUE, pass_context=True, retry=retry)
    def finetune_model(context: procrastinate.JobContext, job_id: int) -> str:
        runner = context.additional_context["finetuner"]
        assert context.job is not None
        try:
            return str(
                runner.run(
                    job_id, attempt=context.job.attempts + 1, should_abort=context.should_abort
                )
            )
        except JobCancelled as exc:
            raise JobAborted(str(exc)) from exc

    @app.periodic(cron=settings.recovery_cron, periodic_id="recover_stalled")
    @app.task(
        name="recover_stalled_jobs",
        queue=MAINTENANCE_QUEUE,
        queueing_lock="recover_stalled",
        pass_context=True,
    )
    async def recover_stalled_jobs(context: procrastinate.JobContext, timestamp: int) -> int:
        manager = context.app.job_manager
        stalled: list[Any] = []
        for task in (LABEL_TASK, FINETUNE_TASK):
            stalled += await manager.get_stalled_jobs(
                seconds_since_heartbeat=settings.stalled_after_s, task_name=task
            )
        for job in stalled:
            log.warning("job %s (lock %s) stalled: its worker stopped heartbeating; requeued", job.id, job.lock)
            await manager.retry_job(job)
        return len(stalled)

    return app
