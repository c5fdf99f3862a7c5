"""Queue behaviour: cancel (queued and running), many scenes at once, retry classification."""

from __future__ import annotations

import socket
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import procrastinate
import psycopg
import pytest
import uvicorn
from procrastinate import jobs as pjobs

from server.app import create_app
from server.queue import JobFailed, TransientJobError, build_queue
from workers.runner import classify

fx = sys.modules["autolabel_service_fixtures"]


def test_cancel_queued_job_never_runs(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    svc = fx.make_service(db_url, tmp_path)  # no worker yet
    try:
        resp = svc.submit(svc.scene("cancel-queued"))
        job_id = resp.json()["job"]["id"]
        c = svc.client.post(f"/jobs/{job_id}/cancel", headers=fx.SUBMIT)
        assert c.status_code == 202 and c.json()["status"] == "cancelled"
        svc.start_worker()
        time.sleep(1.5)
        job = svc.client.get(f"/jobs/{job_id}").json()
        assert job["status"] == "cancelled" and job["attempts"] == 0
        assert svc.sql(
            "SELECT status FROM procrastinate_jobs WHERE id = (SELECT queue_job_id FROM jobs WHERE id = %s)",
            job_id,
        ) == [("cancelled",)]
        again = svc.client.post(f"/jobs/{job_id}/cancel", headers=fx.SUBMIT)
        assert again.status_code == 409 and "already cancelled" in again.json()["message"]
        # the scene can be labeled again after a cancel
        scene_id = resp.json()["scene"]["id"]
        r = svc.client.post(f"/scenes/{scene_id}/relabel", headers=fx.SUBMIT)
        assert r.status_code == 202 and svc.wait_job(r.json()["job"]["id"])["status"] == "succeeded"
    finally:
        svc.close()


def test_cancel_running_job_leaves_no_version(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    svc = fx.make_service(db_url, tmp_path, slow_down_s=0.3)
    try:
        svc.start_worker()
        resp = svc.submit(svc.scene("cancel-running", seconds=4.0))
        job_id, scene_id = resp.json()["job"]["id"], resp.json()["scene"]["id"]
        svc.wait_job(job_id, until=("running",))
        c = svc.client.post(f"/jobs/{job_id}/cancel", headers=fx.SUBMIT)
        assert c.status_code == 202 and c.json()["status"] in ("cancelling", "cancelled")
        job = svc.wait_job(job_id)
        assert job["status"] == "cancelled", job
        assert svc.client.get(f"/scenes/{scene_id}/versions").json()["count"] == 0
        assert svc.sql("SELECT count(*) FROM elements WHERE scene_id = %s", scene_id) == [(0,)]
        run_dir = svc.settings.artifact_dir / "scenes" / str(scene_id) / "runs"
        assert not any(run_dir.glob("*")) if run_dir.exists() else True
        assert svc.client.post("/jobs/999999/cancel", headers=fx.SUBMIT).status_code == 404
    finally:
        svc.close()


@pytest.mark.slow
def test_twenty_concurrent_submissions_over_http_all_finish(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    svc = fx.make_service(db_url, tmp_path)
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(create_app(svc.settings, database_url=db_url), log_level="warning")
    )
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        svc.start_worker("w0")
        svc.start_worker("w1")
        logs = [svc.scene(f"many{i}", seconds=1.0, points=200, seed=i) for i in range(20)]
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 20
        while not server.started:
            assert time.monotonic() < deadline
            time.sleep(0.05)

        def submit(path):  # type: ignore[no-untyped-def]
            with open(path, "rb") as f:
                return httpx.post(
                    f"{base}/scenes", files={"file": (path.name, f)}, headers=fx.SUBMIT, timeout=60
                )

        with ThreadPoolExecutor(20) as pool:
            responses = list(pool.map(submit, logs))
        assert [r.status_code for r in responses] == [202] * 20
        ids = [r.json()["job"]["id"] for r in responses]
        done = [svc.wait_job(j, timeout_s=120) for j in ids]
        assert [d["status"] for d in done] == ["succeeded"] * 20
        assert {d["worker"] for d in done} <= {"w0", "w1"}
        scene_ids = [r.json()["scene"]["id"] for r in responses]
        assert svc.sql(
            "SELECT count(*), count(DISTINCT scene_id) FROM label_versions WHERE scene_id = ANY(%s)",
            scene_ids,
        ) == [(20, 20)]
        geo = httpx.get(f"{base}/scenes/{scene_ids[-1]}/map.geojson", timeout=10)
        counts = svc.client.get(f"/scenes/{scene_ids[-1]}/versions").json()["versions"][0][
            "summary"
        ]["counts"]
        assert geo.status_code == 200 and len(geo.json()["features"]) == sum(counts.values()) >= 4
    finally:
        server.should_exit = True
        thread.join(10)
        svc.close()


def test_failures_are_classified() -> None:
    assert classify(ValueError("bad log")) == "bad_input"
    assert classify(FileNotFoundError("gone")) == "bad_input"
    assert classify(psycopg.OperationalError("server closed the connection")) == "transient"
    assert classify(ConnectionResetError()) == "transient"
    assert classify(OSError(5, "I/O error")) == "transient"
    assert classify(KeyError("bug")) == "internal"


def test_retry_strategy_retries_transient_only(tmp_path) -> None:  # type: ignore[no-untyped-def]
    settings = fx.build_test_settings(tmp_path, job_max_attempts=3, retry_wait_s=2)
    strategy = build_queue("dbname=unused", settings=settings).tasks["label_scene"].retry_strategy
    assert isinstance(strategy, procrastinate.RetryStrategy)

    def job(attempts: int) -> pjobs.Job:
        return pjobs.Job(
            id=1,
            queue="label",
            lock=None,
            queueing_lock=None,
            task_name="label_scene",
            attempts=attempts,
        )

    first = strategy.get_retry_decision(exception=TransientJobError("db down"), job=job(0))
    second = strategy.get_retry_decision(exception=TransientJobError("db down"), job=job(1))
    assert first is not None and second is not None
    assert (second.retry_at - first.retry_at).total_seconds() == pytest.approx(
        2.0, abs=0.5
    )  # 2 s then 4 s
    assert strategy.get_retry_decision(exception=TransientJobError("db down"), job=job(2)) is None
    assert strategy.get_retry_decision(exception=JobFailed("bad log"), job=job(0)) is None


def test_transient_database_failure_is_retried(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    # A real transient failure: the version table is locked while the job writes its result,
    # the worker's statement hits its lock timeout, the queue retries, the retry succeeds.
    svc = fx.make_service(db_url, tmp_path, db_lock_timeout_s=1.0)
    lock = psycopg.connect(fx.owner_url(db_url))  # an administrator: the app role may not LOCK
    try:
        lock.execute("LOCK TABLE label_versions IN EXCLUSIVE MODE")  # SELECTs pass, INSERTs wait
        svc.start_worker()
        resp = svc.submit(svc.scene("transient"))
        job_id = resp.json()["job"]["id"]
        deadline = time.monotonic() + 180
        while True:
            job = svc.client.get(f"/jobs/{job_id}").json()
            if job["error_kind"] == "transient":
                break
            assert job["status"] in ("queued", "running") and time.monotonic() < deadline, job
            time.sleep(0.05)
        assert "lock" in job["error"].lower()
        lock.rollback()  # release
        done = svc.wait_job(job_id)
        assert done["status"] == "succeeded" and done["attempts"] >= 2 and done["error"] is None
        scene_id = resp.json()["scene"]["id"]
        assert svc.client.get(f"/scenes/{scene_id}/versions").json()["count"] == 1
    finally:
        lock.close()
        svc.close()
