"""A worker killed with SIGKILL mid-job: another worker finishes the job, exactly one version."""

from __future__ import annotations

import signal
import sys
import time

import pytest

fx = sys.modules["autolabel_service_fixtures"]


@pytest.mark.slow
def test_sigkilled_worker_job_finishes_on_another_worker(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    # slow_down_s widens the labeling window so the kill lands mid-job.
    svc = fx.make_service(db_url, tmp_path, slow_down_s=0.4)
    procs = []
    try:
        a = fx.worker_process(svc.settings, db_url, "victim")
        procs.append(a)
        resp = svc.submit(svc.scene("killme", seconds=4.0))
        assert resp.status_code == 202
        job_id = resp.json()["job"]["id"]
        job = svc.wait_job(job_id, timeout_s=120, until=("running", "succeeded", "failed"))
        assert job["status"] == "running" and job["worker"] == "victim", job
        deadline = time.monotonic() + 120  # a fresh process loads numba kernels first
        while svc.client.get(f"/jobs/{job_id}").json()["progress"] == 0.0:
            assert time.monotonic() < deadline, "no progress from the victim"
            time.sleep(0.05)
        a.send_signal(signal.SIGKILL)
        a.wait(10)
        assert svc.client.get(f"/jobs/{job_id}").json()["status"] == "running"  # orphaned

        # the rescuer runs in this process (its kernels are warm): a different worker all the same
        svc.start_worker("rescuer")
        done = svc.wait_job(job_id, timeout_s=180)
        assert done["status"] == "succeeded", done
        assert done["worker"] == "rescuer" and done["attempts"] == 2
        scene_id = resp.json()["scene"]["id"]
        versions = svc.client.get(f"/scenes/{scene_id}/versions").json()
        assert versions["count"] == 1
        assert svc.sql("SELECT count(*) FROM label_versions WHERE job_id = %s", job_id) == [(1,)]
        assert svc.sql(
            "SELECT status FROM procrastinate_jobs WHERE id = (SELECT queue_job_id FROM jobs WHERE id = %s)",
            job_id,
        ) == [("succeeded",)]
        assert svc.client.get(f"/scenes/{scene_id}/map").json()["count"] == 5
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(20)
        svc.close()
