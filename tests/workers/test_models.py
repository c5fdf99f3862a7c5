"""Model versions through the service: a configured checkpoint registered as the active model,
fine-tunes on completed reviews (bad input refused, cancel leaves no model), promotion, and
workers labeling with the promoted model without a restart."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from autolabel.elements import MapElement
from autolabel.model.checkpoint import save_checkpoint
from autolabel.model.polymap import build_model, tiny_config
from autolabel.model_input import INPUT_CHANNELS
from server.storage import sha256_of

fx = sys.modules["autolabel_service_fixtures"]
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def svc(db_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    """The API and one worker labeling with a tiny (untrained) LiDAR checkpoint."""
    d = tmp_path_factory.mktemp("models")
    torch.manual_seed(0)
    cfg = tiny_config(in_channels=8)
    ckpt = d / "tiny.pt"
    # trained (say) without the matcher's dilation and with 1-px dividers: fine-tunes keep that
    meta = {"dilation_px": 1, "divider_width_px": 1}
    save_checkpoint(ckpt, build_model(cfg), cfg, meta=meta, channels=INPUT_CHANNELS["lidar"])
    # a fixed evaluation set: two keyframes of a reviewed-looking straight road
    import numpy as np

    from autolabel.dataset import TrainSample, save_shard
    from autolabel.grid import BevGrid

    h, w = BevGrid().shape
    masks = np.zeros((1, h, w), bool)
    masks[0, 20:180, 44:45] = True
    line = MapElement(0, np.array([[24.0, 1.8], [-24.0, 1.8]]))
    evalset = d / "eval-straight"
    save_shard(evalset / "a", [
        TrainSample(f"e{i}", np.random.default_rng(i).random((8, h, w)).astype(np.float32), masks, [0], (line,))
        for i in range(2)
    ])  # fmt: skip
    service = fx.make_service(
        db_url, d / "svc", checkpoint=ckpt, oracle=False, finetune_eval_sets=[evalset]
    )
    service.start_worker()
    service.ckpt = ckpt  # type: ignore[attr-defined]
    yield service
    service.close()


def _labeled(svc, name: str) -> int:  # type: ignore[no-untyped-def]
    body = svc.submit(svc.scene(name)).json()
    assert svc.wait_job(body["job"]["id"])["status"] == "succeeded"
    return int(body["scene"]["id"])


def _complete(svc, scene_id: int) -> dict:  # type: ignore[no-untyped-def]
    """Decide every pending element (accept), add a divider, complete the review."""
    for e in svc.client.get(f"/scenes/{scene_id}/map", params={"review_status": "pending"}).json()[
        "elements"
    ]:
        r = svc.client.post(
            f"/elements/{e['id']}/review", json={"decision": "accept"}, headers=fx.REVIEW
        )
        assert r.status_code == 201
    line = {"type": "LineString", "coordinates": [[-10.0, 1.75], [30.0, 1.75]]}
    r = svc.client.post(
        f"/scenes/{scene_id}/elements",
        json={"class_name": "divider", "geometry": line, "crs": "local"},
        headers=fx.REVIEW,
    )
    assert r.status_code == 201, r.text
    done = svc.client.post(f"/scenes/{scene_id}/review-complete", headers=fx.REVIEW)
    assert done.status_code == 201, done.text
    return done.json()  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def scenes(svc) -> dict[str, int]:  # type: ignore[no-untyped-def]
    out = {name: _labeled(svc, name) for name in ("tune", "held", "open")}
    out["tune_completion"] = _complete(svc, out["tune"])["id"]
    out["held_completion"] = _complete(svc, out["held"])["id"]
    return out


def _models(svc) -> list[dict]:  # type: ignore[no-untyped-def]
    return svc.client.get("/models").json()["models"]  # type: ignore[no-any-return]


def test_the_configured_checkpoint_is_the_active_model(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    [base] = _models(svc)
    assert (
        base["status"] == "active"
        and base["input_kind"] == "lidar"
        and base["promoted_by"] == "config"
    )
    assert base["checkpoint_sha256"] == sha256_of(svc.ckpt) and base["parent_id"] is None
    versions = svc.client.get(f"/scenes/{scenes['tune']}/versions").json()["versions"]
    assert versions[-1]["model_id"] == base["id"]


def _finetune(svc, headers=fx.ADMIN, **body):  # type: ignore[no-untyped-def]
    return svc.client.post("/models", json=body, headers=headers)


def test_bad_finetunes_are_refused_and_queue_nothing(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    base = _models(svc)[0]["id"]
    jobs = svc.sql("SELECT count(*) FROM jobs")[0][0]
    cases = [
        (dict(base_model=base, scenes=[scenes["open"]], max_steps=2), 409, "review is not complete"),
        (dict(base_model=base, scenes=[999_999], max_steps=2), 404, "scene 999999 not found"),
        (dict(base_model=base, scenes=[scenes["tune"]], max_steps=2, input="camera"), 422, "reads lidar input"),
        (dict(base_model=4242, scenes=[scenes["tune"]], max_steps=2), 404, "model 4242 not found"),
        (dict(base_model=base, scenes=[scenes["tune"], scenes["tune"]], max_steps=2), 422, "twice"),
        (dict(base_model=base, scenes=[scenes["tune"]]), 422, "max_steps"),
        (dict(base_model=base, scenes=[scenes["tune"]], max_steps=0), 422, "max_steps"),
    ]  # fmt: skip
    for body, status, needle in cases:
        r = _finetune(svc, **body)
        assert r.status_code == status, (body, r.text)
        assert needle in r.json()["message"], (body, r.text)
    r = _finetune(svc, headers=fx.REVIEW, base_model=base, scenes=[scenes["tune"]], max_steps=2)
    assert r.status_code == 403 and "admin" in r.json()["message"]
    assert svc.sql("SELECT count(*) FROM jobs")[0][0] == jobs
    assert svc.client.post("/models/4242/promote", headers=fx.ADMIN).status_code == 404
    assert svc.client.post(f"/models/{base}/promote", headers=fx.REVIEW).status_code == 403
    again = svc.client.post(f"/models/{base}/promote", headers=fx.ADMIN)
    assert again.status_code == 409 and "already active" in again.json()["message"]


def test_finetune_promote_and_label_with_the_candidate(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    base = _models(svc)[0]
    r = _finetune(svc, base_model=base["id"], scenes=[scenes["tune"]], max_steps=2, batch_size=1)
    assert r.status_code == 202, r.text
    job = svc.wait_job(r.json()["job"]["id"], timeout_s=600)
    assert job["status"] == "succeeded", job
    assert job["kind"] == "finetune" and job["scene_id"] is None and job["progress"] == 1.0
    cand = next(m for m in _models(svc) if m["job_id"] == job["id"])
    assert cand["status"] == "candidate" and cand["parent_id"] == base["id"]
    assert cand["input_kind"] == "lidar" and cand["train"]["steps"] == 2
    assert cand["train"]["dilation_px"] == 1 and cand["train"]["divider_width_px"] == 1
    assert cand["scene_versions"] == [f"scene-{scenes['tune']}:v1:c{scenes['tune_completion']}"]
    held = f"held_out:scene-{scenes['held']}:v1:c{scenes['held_completion']}"
    assert set(cand["figures"]) == {held, "eval:eval-straight"}
    assert "iou" in cand["figures"][held]
    assert cand["figures"]["eval:eval-straight"]["num_samples"] == 2
    assert "chamfer_ap" in cand["figures"]["eval:eval-straight"]
    [path] = svc.sql("SELECT checkpoint_path FROM models WHERE id = %s", cand["id"])[0]
    assert sha256_of(Path(path)) == cand["checkpoint_sha256"] != base["checkpoint_sha256"]
    assert not (svc.settings.artifact_dir / "finetune" / f"job-{job['id']}").exists()

    promoted = svc.client.post(f"/models/{cand['id']}/promote", headers=fx.ADMIN)
    assert promoted.status_code == 200, promoted.text
    assert promoted.json()["status"] == "active" and promoted.json()["promoted_by"].startswith(
        "token-"
    )
    assert {m["id"]: m["status"] for m in _models(svc)}[base["id"]] == "retired"
    # the running worker labels the next job with it: no restart
    rl = svc.client.post(f"/scenes/{scenes['open']}/relabel", headers=fx.SUBMIT)
    assert svc.wait_job(rl.json()["job"]["id"])["status"] == "succeeded"
    latest = svc.client.get(f"/scenes/{scenes['open']}/versions").json()["versions"][-1]
    assert latest["model_id"] == cand["id"] and latest["model_version"] == cand["model_version"]


def test_a_cancelled_finetune_leaves_no_model(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    active = next(m for m in _models(svc) if m["status"] == "active")
    before = len(_models(svc))
    r = _finetune(
        svc, base_model=active["id"], scenes=[scenes["tune"]], max_steps=5000, batch_size=1
    )
    assert r.status_code == 202, r.text
    job_id = r.json()["job"]["id"]
    deadline = time.monotonic() + 300
    while True:
        job = svc.client.get(f"/jobs/{job_id}").json()
        if job["stage"].startswith("train step"):
            break
        assert job["status"] in ("queued", "running") and time.monotonic() < deadline, job
        time.sleep(0.2)
    assert svc.client.post(f"/jobs/{job_id}/cancel", headers=fx.SUBMIT).status_code == 202
    assert svc.wait_job(job_id)["status"] == "cancelled"
    assert len(_models(svc)) == before
    assert not (svc.settings.artifact_dir / "finetune" / f"job-{job_id}").exists()
    assert not (svc.settings.artifact_dir / "models" / f"model-job-{job_id}.pt").exists()


def test_a_finetune_killed_mid_run_resumes_from_its_last_checkpoint(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    """A worker dying mid-training (SystemExit escapes every handler, as a kill would) leaves
    no model; the retried job continues from the run directory's last.pt."""
    from server.db.engine import build_engine, build_sessionmaker
    from workers.finetune import FinetuneRunner

    active = next(m for m in _models(svc) if m["status"] == "active")
    [(job_id,)] = svc.sql(
        "INSERT INTO jobs (kind, params, status, progress, stage, attempts) SELECT 'finetune', "
        "params || jsonb_build_object('max_steps', 6, 'base_model', %s::int), 'queued', 0, 'queued', 0 "
        "FROM jobs WHERE kind = 'finetune' AND status = 'succeeded' LIMIT 1 RETURNING id",
        active["id"],
    )
    engine = build_engine(svc.url, pool_size=1)
    runner = FinetuneRunner(sessions=build_sessionmaker(engine), artifact_dir=svc.settings.artifact_dir,
                            worker_name="test", max_attempts=3)  # fmt: skip
    calls = [0]

    def killed_at_step_3() -> bool:
        calls[0] += 1
        if calls[0] == 4:  # the samples, then steps 1-3 (last.pt is written at every step)
            raise SystemExit("killed")
        return False

    with pytest.raises(SystemExit):
        runner.run(job_id, attempt=1, should_abort=killed_at_step_3)
    run_dir = svc.settings.artifact_dir / "finetune" / f"job-{job_id}"
    assert (run_dir / "train" / "last.pt").is_file()
    assert svc.sql("SELECT count(*) FROM models WHERE job_id = %s", job_id)[0][0] == 0

    calls[0] = 0
    assert (
        runner.run(job_id, attempt=2, should_abort=lambda: bool(calls.__setitem__(0, calls[0] + 1)))
        == "succeeded"
    )
    # the samples, steps 4-6 only, the scoring
    assert calls[0] == 5
    [(steps,)] = svc.sql("SELECT train->'steps' FROM models WHERE job_id = %s", job_id)
    assert steps == 6 and not run_dir.exists()
    engine.dispose()


def test_a_checkpoint_registers_with_the_calibrator_beside_it(svc, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from autolabel.confidence.calibrator import calibrator_path
    from autolabel.model.checkpoint import load_checkpoint
    from server.db.engine import build_engine, build_sessionmaker
    from workers.model_registry import register_checkpoint

    torch.manual_seed(1)  # other weights: another sha256, so a new row
    cfg = tiny_config(in_channels=8)
    ckpt = tmp_path / "calibrated.pt"
    save_checkpoint(ckpt, build_model(cfg), cfg, channels=INPUT_CHANNELS["lidar"])
    cal = calibrator_path(ckpt)
    cal.write_text('{"format": "any: registration hashes the file"}')
    engine = build_engine(svc.url, pool_size=1)
    try:
        model_id = register_checkpoint(
            build_sessionmaker(engine), ckpt, load_checkpoint(ckpt), by="test"
        )
    finally:
        engine.dispose()
    row = svc.client.get(f"/models/{model_id}").json()
    # a model is active already (the configured one): this one waits as a candidate
    assert row["status"] == "candidate" and row["calibrator_sha256"] == sha256_of(cal)
    assert svc.sql("SELECT calibrator_path FROM models WHERE id = %s", model_id) == [
        (str(cal.resolve()),)
    ]
    [base] = [m for m in _models(svc) if m["promoted_by"] == "config"]
    assert base["calibrator_sha256"] is None  # none beside the configured tiny checkpoint


def test_a_model_of_another_input_setting_is_not_promoted_nor_fed_a_log_it_cannot_read(
    svc, scenes, tmp_path
) -> None:  # type: ignore[no-untyped-def]
    from autolabel.model.checkpoint import load_checkpoint
    from server.db.engine import build_engine, build_sessionmaker
    from workers.model_registry import register_checkpoint

    cfg = tiny_config(in_channels=len(INPUT_CHANNELS["fused"]))
    ckpt = tmp_path / "fused.pt"
    save_checkpoint(ckpt, build_model(cfg), cfg, channels=INPUT_CHANNELS["fused"])
    engine = build_engine(svc.url, pool_size=1)
    try:
        fused = register_checkpoint(
            build_sessionmaker(engine), ckpt, load_checkpoint(ckpt), by="test"
        )
    finally:
        engine.dispose()
    active = next(m for m in _models(svc) if m["status"] == "active")
    assert active["input_kind"] == "lidar"
    r = svc.client.post(f"/models/{fused}/promote", headers=fx.ADMIN)
    assert r.status_code == 409, r.text
    assert f"model {fused} reads fused input" in r.json()["message"]
    assert f"active model {active['id']} reads lidar" in r.json()["message"]
    assert {m["id"]: m["status"] for m in _models(svc)}[active["id"]] == "active"

    # a fused model active all the same (set in the table, as a deployment could have before
    # promotions were checked): the LiDAR-only log is labeled with the worker's own model
    owner = fx.owner_url(svc.url)
    import psycopg

    def activate(model_id: int) -> None:
        with psycopg.connect(owner) as conn:
            conn.execute("UPDATE models SET status = 'retired' WHERE status = 'active'")
            conn.execute("UPDATE models SET status = 'active' WHERE id = %s", (model_id,))

    activate(fused)
    try:
        rl = svc.client.post(f"/scenes/{scenes['open']}/relabel", headers=fx.SUBMIT)
        job = svc.wait_job(rl.json()["job"]["id"])
        assert job["status"] == "succeeded", job
        [(model_id, summary)] = svc.sql(
            "SELECT model_id, summary FROM label_versions WHERE scene_id = %s "
            "ORDER BY number DESC LIMIT 1",
            scenes["open"],
        )
        [configured] = [m["id"] for m in _models(svc) if m["promoted_by"] == "config"]
        assert model_id == configured
        note = summary["model_note"]
        assert f"active model {fused} reads fused input" in note and "no camera images" in note
    finally:
        activate(active["id"])
