"""The Procrastinate app: the per-scene labeling task, the fine-tune task, the stalled-job
recovery, the queue pruning task, and the exceptions a task's runner raises at the job boundary.

The queue's shape lives with the server, which defers and cancels its jobs; the workers run
them (`workers/main.py` passes the runner in the job context), so imports go workers -> server.

One PostgreSQL holds both our tables and the queue. Per scene, `queueing_lock` keeps at most one
queued job and `lock` keeps two workers from labeling it at once. A worker killed with SIGKILL
stops heartbeating; `recover_stalled` (every live worker runs it beside its jobs) sends its
`doing` job back to `todo`, and the re-run finds either no version (labels again) or the
committed one (labels.job_id is unique), so exactly one version results. A job cancelled while
its worker was dead is failed by Procrastinate's retry (it has an abort request); the same sweep
then settles our row (`SETTLE_CANCELLING_SQL`). The hourly `prune_finished_jobs` keeps the
queue table bounded (settings `QUEUE_KEEP_*_HOURS`).
"""

from __future__ import annotations

import logging
from typing import Any

import procrastinate
from procrastinate.exceptions import ConnectorException, JobAborted
from procrastinate.manager import JobManager

from server.settings import Settings

log = logging.getLogger(__name__)


class JobFailed(Exception):
    """The job failed for good (bad input or a bug); its row says why. Not retried."""


class TransientJobError(Exception):
    """A failure that may pass (I/O, database); the queue retries it with backoff."""


class JobCancelled(Exception):
    """The job was cancelled while it ran."""


LABEL_QUEUE = "label"
# fine-tunes (workers/finetune.py) have their own queue: the workers of role "finetune" (serve's
# `--finetune-workers`) take them, so a fine-tune of half an hour never holds a labeling worker
FINETUNE_QUEUE = "finetune"
MAINTENANCE_QUEUE = "maintenance"
LABEL_TASK = "label_scene"
FINETUNE_TASK = "finetune_model"
# the queues a worker of each role (settings.worker_role) listens to
ROLE_QUEUES = {
    "label": (LABEL_QUEUE, MAINTENANCE_QUEUE),
    "finetune": (FINETUNE_QUEUE, MAINTENANCE_QUEUE),
    "all": (LABEL_QUEUE, FINETUNE_QUEUE, MAINTENANCE_QUEUE),
}
# the tasks whose jobs the stalled-job sweep hands back
RECOVERED_TASKS = (LABEL_TASK, FINETUNE_TASK)


# Our `cancelling` rows whose queue job has ended (or is gone): nothing will run them again, so
# the cancel is done. Run by the recovery task and before a relabel (server/scenes_service.py).
SETTLE_CANCELLING_SQL = """
UPDATE jobs
   SET status = 'cancelled', stage = 'cancelled (its worker had stopped)', finished_at = now()
 WHERE status = 'cancelling'
   AND NOT EXISTS (
       SELECT 1 FROM procrastinate_jobs q
        WHERE q.id = jobs.queue_job_id AND q.status IN ('todo', 'doing'))
RETURNING id
"""

# The hourly queue-table pruning (minute 17: off the hour, when other cron work runs).
PRUNE_CRON = "17 * * * *"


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

    def run_with(runner_key: str, context: procrastinate.JobContext, job_id: int) -> str:
        """Run our job row `job_id` with the worker's runner under `runner_key`; a cancel
        becomes Procrastinate's abort so its row agrees with ours."""
        runner = context.additional_context[runner_key]
        assert context.job is not None
        try:
            return str(
                runner.run(
                    job_id, attempt=context.job.attempts + 1, should_abort=context.should_abort
                )
            )
        except JobCancelled as exc:
            raise JobAborted(str(exc)) from exc

    @app.task(name=LABEL_TASK, queue=LABEL_QUEUE, pass_context=True, retry=retry)
    def label_scene(context: procrastinate.JobContext, job_id: int) -> str:
        return run_with("runner", context, job_id)

    @app.task(name=FINETUNE_TASK, queue=FINETUNE_QUEUE, pass_context=True, retry=retry)
    def finetune_model(context: procrastinate.JobContext, job_id: int) -> str:
        return run_with("finetuner", context, job_id)

    @app.periodic(cron=PRUNE_CRON, periodic_id="prune_finished_jobs")
    @app.task(
        name="prune_finished_jobs",
        queue=MAINTENANCE_QUEUE,
        queueing_lock="prune_finished_jobs",
        pass_context=True,
    )
    async def prune_finished_jobs(context: procrastinate.JobContext, timestamp: int) -> None:
        await prune_queue(context.app.job_manager, settings)

    return app


async def recover_stalled(app: procrastinate.App, settings: Settings) -> int:
    """Hand back every labeling or fine-tune job whose worker has not heartbeated for STALLED_AFTER_S, then
    settle `cancelling` rows whose queue job has ended. Every worker runs it beside its jobs
    (workers/main.py), every RECOVERY_EVERY_S: as a queue job it waited behind the labeling
    backlog (bench/load.py under faults: a killed job ran again after a median 134 s). Two
    workers sweeping at once are harmless: the second retry of a job finds it no longer
    `doing` and is skipped. Returns the jobs this call handed back."""
    manager = app.job_manager
    stalled: list[Any] = []
    for task in RECOVERED_TASKS:
        stalled += await manager.get_stalled_jobs(
            seconds_since_heartbeat=settings.stalled_after_s, task_name=task
        )
    handed = 0
    for job in stalled:
        try:
            await manager.retry_job(job)
        except ConnectorException:
            continue  # another worker's sweep handed it back first
        handed += 1
        log.warning(
            "job %s (queue job %s) stalled: its worker stopped heartbeating; handed back",
            job.task_kwargs.get("job_id"),
            job.id,
        )
    for row in await app.connector.execute_query_all_async(SETTLE_CANCELLING_SQL):
        log.info("job %s cancelled (its worker had stopped)", row["id"])
    return handed


async def prune_queue(manager: JobManager, settings: Settings) -> None:
    """Delete finished queue rows (and their events) older than the settings keep them: what
    Procrastinate's builtin `remove_old_jobs` does, per queue and for every final status."""
    for queue, hours in (
        (LABEL_QUEUE, settings.queue_keep_label_hours),
        (MAINTENANCE_QUEUE, settings.queue_keep_maintenance_hours),
    ):
        await manager.delete_old_jobs(
            nb_hours=hours,
            queue=queue,
            include_failed=True,
            include_cancelled=True,
            include_aborted=True,
        )
