"""A cancel of a job whose worker died ends `cancelled` (not `cancelling` for good), and the
scene can be relabeled, also after a restart; finished queue rows are pruned."""

from __future__ import annotations

import asyncio
import signal
import sys
import time

import psycopg
import pytest

from server.queue import build_queue, prune_queue

fx = sys.modules["autolabel_service_fixtures"]


@pytest.mark.slow
def test_cancel_of_a_dead_workers_job_ends_cancelled_and_the_scene_relabels(
    db_url, tmp_path
) -> None:  # type: ignore[no-untyped-def]
    svc = fx.make_service(db_url, tmp_path, slow_down_s=0.4)
    victim = fx.worker_process(svc.settings, db_url, "victim")
    try:
        resp = svc.submit(svc.scene("cancel-dead", seconds=4.0))
        assert resp.status_code == 202
        job_id, scene_id = resp.json()["job"]["id"], resp.json()["scene"]["id"]
        deadline = time.monotonic() + 120
        while not (
            (j := svc.client.get(f"/jobs/{job_id}").json())["status"] == "running"
            and j["progress"] > 0
        ):
            assert time.monotonic() < deadline, j
            time.sleep(0.05)
        victim.send_signal(signal.SIGKILL)
        victim.wait(10)
        r = svc.client.post(f"/jobs/{job_id}/cancel", headers=fx.SUBMIT)
        assert r.status_code == 202 and r.json()["status"] == "cancelling", r.json()
        # a worker comes back (serve restarts it): the recovery hands the job back, Procrastinate
        # fails it (it has an abort request), and our row settles
        svc.start_worker("rescuer")
        done = svc.wait_job(job_id, timeout_s=60, until=("cancelled", "succeeded", "failed"))
        assert done["status"] == "cancelled", done
        assert svc.sql(
            "SELECT status FROM procrastinate_jobs WHERE id = (SELECT queue_job_id FROM jobs WHERE id = %s)",
            job_id,
        ) == [("failed",)]
        again = svc.client.post(f"/scenes/{scene_id}/relabel", headers=fx.SUBMIT)
        assert again.status_code == 202, again.text
        assert svc.wait_job(again.json()["job"]["id"], timeout_s=120)["status"] == "succeeded"
    finally:
        if victim.poll() is None:
            victim.kill()
        svc.close()


def test_a_cancelling_row_left_by_a_dead_worker_does_not_block_a_relabel(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The state the service left before the fix, read by a fresh service with no worker:
    our row `cancelling`, the queue row `failed`. A relabel used to answer 409 for good."""
    svc = fx.make_service(db_url, tmp_path)
    try:
        resp = svc.submit(svc.scene("left-cancelling"))
        job_id, scene_id = resp.json()["job"]["id"], resp.json()["scene"]["id"]
        with psycopg.connect(db_url) as conn:
            conn.execute("UPDATE jobs SET status = 'cancelling' WHERE id = %s", (job_id,))
            conn.execute(
                "UPDATE procrastinate_jobs SET status = 'failed'"
                " WHERE id = (SELECT queue_job_id FROM jobs WHERE id = %s)",
                (job_id,),
            )
        again = svc.client.post(f"/scenes/{scene_id}/relabel", headers=fx.SUBMIT)
        assert again.status_code == 202, again.text
        old = svc.client.get(f"/jobs/{job_id}").json()
        assert old["status"] == "cancelled" and old["finished_at"] is not None, old
    finally:
        svc.close()


def test_finished_queue_rows_are_pruned_by_age_per_queue(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    settings = fx.build_test_settings(tmp_path)  # keeps label rows 14 days, maintenance 1 h
    rows = {  # name -> (queue, status, age in hours)
        "maint-old": ("maintenance", "succeeded", 2),
        "maint-new": ("maintenance", "succeeded", 0),
        "label-old-failed": ("label", "failed", 15 * 24),
        "label-old-cancelled": ("label", "cancelled", 15 * 24),
        "label-recent": ("label", "succeeded", 2),
        "label-doing-old": ("label", "doing", 15 * 24),
    }
    with psycopg.connect(db_url, autocommit=True) as conn:
        for name, (queue, status, hours) in rows.items():
            (qid,) = conn.execute(
                "INSERT INTO procrastinate_jobs (queue_name, task_name, lock, args, status)"
                " VALUES (%s, %s, %s, '{}', 'todo') RETURNING id",
                (queue, name, f"prune-{name}"),
            ).fetchone()
            if status != "todo":
                conn.execute(
                    "UPDATE procrastinate_jobs SET status = %s WHERE id = %s", (status, qid)
                )
            conn.execute(
                "UPDATE procrastinate_events SET at = now() - make_interval(hours => %s)"
                " WHERE job_id = %s",
                (hours, qid),
            )

    async def prune() -> None:
        app = build_queue(db_url, settings=settings)
        async with app.open_async():
            await prune_queue(app.job_manager, settings)

    asyncio.run(prune())
    with psycopg.connect(db_url) as conn:
        left = {
            r[0]
            for r in conn.execute(
                "SELECT task_name FROM procrastinate_jobs WHERE task_name = ANY(%s)", (list(rows),)
            ).fetchall()
        }
    assert left == {"maint-new", "label-recent", "label-doing-old"}
    assert "prune_finished_jobs" in build_queue(db_url, settings=settings).tasks
