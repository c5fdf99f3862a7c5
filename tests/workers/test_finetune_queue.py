"""Fine-tunes have their own queue: a labeling worker never takes one (so a fine-tune never
stops labeling), a fine-tune worker runs it, and `serve` runs `--finetune-workers` of them
beside its labeling workers (none: its workers take both kinds)."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator

import pytest
import torch

from autolabel.model.checkpoint import save_checkpoint
from autolabel.model.polymap import build_model, tiny_config
from autolabel.model_input import INPUT_CHANNELS

fx = sys.modules["autolabel_service_fixtures"]
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def svc(db_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    """The API and one labeling-only worker with a tiny LiDAR checkpoint."""
    d = tmp_path_factory.mktemp("ftq")
    torch.manual_seed(0)
    cfg = tiny_config(in_channels=8)
    ckpt = d / "tiny.pt"
    save_checkpoint(ckpt, build_model(cfg), cfg, channels=INPUT_CHANNELS["lidar"])
    service = fx.make_service(db_url, d / "svc", checkpoint=ckpt, oracle=False)
    label = service.settings.model_copy(update={"worker_role": "label"})
    service.workers.append(fx.WorkerThread(label, service.url, "labeler"))
    yield service
    service.close()


def _labeled(svc) -> int:  # type: ignore[no-untyped-def]
    body = svc.submit(svc.scene("drive")).json()
    job = svc.wait_job(body["job"]["id"])
    assert job["status"] == "succeeded" and job["worker"] == "labeler", job
    return int(body["scene"]["id"])


def test_labeling_goes_on_while_a_finetune_waits_for_its_own_worker(svc) -> None:  # type: ignore[no-untyped-def]
    scene = _labeled(svc)
    for e in svc.client.get(f"/scenes/{scene}/map").json()["elements"]:
        r = svc.client.post(f"/elements/{e['id']}/review", json={"decision": "accept"}, headers=fx.REVIEW)  # fmt: skip
        assert r.status_code == 201
    assert svc.client.post(f"/scenes/{scene}/review-complete", headers=fx.REVIEW).status_code == 201
    [base] = svc.client.get("/models").json()["models"]
    r = svc.client.post(
        "/models",
        json={"base_model": base["id"], "scenes": [scene], "max_steps": 2, "batch_size": 1},
        headers=fx.ADMIN,
    )
    assert r.status_code == 202, r.text
    finetune = r.json()["job"]["id"]
    # queued before them, the fine-tune is not what the labeling worker takes next
    _labeled(svc)
    _labeled(svc)
    time.sleep(1.0)  # a few polls of the labeling worker
    assert svc.client.get(f"/jobs/{finetune}").json()["status"] == "queued"
    [(queue,)] = svc.sql(
        "SELECT q.queue_name FROM procrastinate_jobs q JOIN jobs j ON j.queue_job_id = q.id "
        "WHERE j.id = %s",
        finetune,
    )
    assert queue == "finetune"

    tuner = svc.settings.model_copy(update={"worker_role": "finetune"})
    svc.workers.append(fx.WorkerThread(tuner, svc.url, "tuner"))
    job = svc.wait_job(finetune, timeout_s=600)
    assert job["status"] == "succeeded" and job["worker"] == "tuner", job
    # and a fine-tune worker takes no labeling job
    body = svc.submit(svc.scene("drive")).json()
    assert svc.wait_job(body["job"]["id"])["worker"] == "labeler"


def test_serve_runs_finetune_workers_beside_the_labeling_ones() -> None:
    from autolabel.commands.serve import worker_roles

    assert worker_roles(2, 1) == {
        "worker-0": "label",
        "worker-1": "label",
        "finetune-0": "finetune",
    }
    assert worker_roles(1, 0) == {"worker-0": "all"}  # none: the workers take fine-tunes too
