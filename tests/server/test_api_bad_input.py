"""Every bad input of DESIGN.md's guarantees gets its 4xx and leaves no rows or files behind;
a job that fails in the worker says why, and the server keeps serving."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from mcap.writer import Writer as RawWriter
from mcap_protobuf.writer import Writer as ProtoWriter

from autolabel.elements import Pose
from autolabel.io.mcap_writer import SceneLogWriter
from autolabel.scene import SceneInfo

fx = sys.modules["autolabel_service_fixtures"]


def _state(service) -> tuple:  # type: ignore[no-untyped-def]
    rows = service.sql(
        "SELECT (SELECT count(*) FROM scenes), (SELECT count(*) FROM jobs), (SELECT count(*) FROM procrastinate_jobs WHERE task_name = 'label_scene')"
    )[0]
    up = service.settings.upload_dir
    files = sorted(p.name for p in up.iterdir()) if up.exists() else []
    return rows, files


def _only_tf(path: Path) -> Path:
    with SceneLogWriter(
        path, info=SceneInfo(name="x", origin=fx.ORIGIN), sensor_to_ego=Pose.identity()
    ) as w:
        for k in range(3):
            w.write_pose(Pose.from_xy_yaw(k, 0, 0, timestamp_ns=k * 10**8))
    return path


def _only_lidar(path: Path) -> Path:
    with open(path, "wb") as f:
        w = ProtoWriter(f)
        for k in range(3):
            w.write_message(
                "/lidar_top",
                PointCloud(frame_id="lidar_top", point_stride=20),
                log_time=k * 10**8,
                publish_time=k * 10**8,
            )
        w.finish()
    return path


def _unknown_lidar_schema(path: Path) -> Path:
    with open(path, "wb") as f:
        w = RawWriter(f)
        w.start()
        sid = w.register_schema(name="acme.Cloud", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/lidar_top", message_encoding="json", schema_id=sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        pw_sid = w.register_schema(name="foxglove.FrameTransform", encoding="protobuf", data=b"")
        tcid = w.register_channel(topic="/tf", message_encoding="protobuf", schema_id=pw_sid)
        w.add_message(tcid, log_time=0, data=FrameTransform().SerializeToString(), publish_time=0)
        w.finish()
    return path


def _truncated(service, path: Path) -> Path:  # type: ignore[no-untyped-def]
    good = service.scene("trunc").read_bytes()
    path.write_bytes(good[: len(good) // 2])
    return path


CASES = {
    "not_mcap": (
        lambda s, p: (p.write_bytes(b"PK\x03\x04 this is a zip, not a log" * 10), p)[1],
        422,
        "not an MCAP",
    ),
    "truncated": (_truncated, 422, "truncated"),
    "no_lidar": (lambda s, p: _only_tf(p), 422, "no LiDAR"),
    "no_poses": (lambda s, p: _only_lidar(p), 422, "no poses"),
    "unknown_schema": (lambda s, p: _unknown_lidar_schema(p), 422, "acme.Cloud"),
    "empty": (lambda s, p: (p.write_bytes(b""), p)[1], 422, "empty"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_upload_is_4xx_and_changes_nothing(service, tmp_path, case) -> None:  # type: ignore[no-untyped-def]
    make, status, needle = CASES[case]
    path = make(service, tmp_path / f"{case}.mcap")
    before = _state(service)
    resp = service.submit(path)
    assert resp.status_code == status, resp.text
    body = resp.json()
    assert needle in body["message"] and body["code"] == "invalid_log"
    assert _state(service) == before


def test_oversized_upload_is_413(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    small = fx.make_service(db_url, tmp_path / "small", max_upload_bytes=20_000)
    try:
        log = small.scene("big", points=3000)
        assert log.stat().st_size > 20_000
        before = _state(small)
        resp = small.submit(log)
        assert resp.status_code == 413 and "limit of 20000 bytes" in resp.json()["message"]
        assert _state(small) == before
        assert small.submit(small.scene("tiny", seconds=0.3, points=10)).status_code == 202
    finally:
        small.close()


def test_uri_outside_allowed_roots_is_403(service, tmp_path) -> None:  # type: ignore[no-untyped-def]
    outside = service.scene("outside")  # under data_dir/logs, not data_dir/allowed
    before = _state(service)
    resp = service.client.post("/scenes", json={"uri": str(outside)}, headers=fx.SUBMIT)
    assert resp.status_code == 403 and "outside the allowed roots" in resp.json()["message"]
    sneaky = service.settings.allowed_roots[0] / ".." / "logs" / outside.name
    assert (
        service.client.post("/scenes", json={"uri": str(sneaky)}, headers=fx.SUBMIT).status_code
        == 403
    )
    link = service.settings.allowed_roots[0] / "link.mcap"
    link.symlink_to(outside)
    assert (
        service.client.post("/scenes", json={"uri": str(link)}, headers=fx.SUBMIT).status_code
        == 403
    )
    link.unlink()
    for uri, needle in (
        ("relative/x.mcap", "absolute"),
        ("s3://bucket/x.mcap", "scheme"),
        (str(service.settings.allowed_roots[0] / "nope.mcap"), "no such file"),
    ):
        r = service.client.post("/scenes", json={"uri": uri}, headers=fx.SUBMIT)
        assert r.status_code == 422 and needle in r.json()["message"], r.text
    assert _state(service) == before


def test_uri_under_allowed_root_is_labeled_in_place(service) -> None:  # type: ignore[no-untyped-def]
    root = service.settings.allowed_roots[0]
    log = fx.write_scene(root / "in_place.mcap")
    resp = service.client.post(
        "/scenes",
        json={"uri": f"file://{log}", "origin": {"lat_deg": 48.0, "lon_deg": 11.0}},
        headers=fx.SUBMIT,
    )
    assert resp.status_code == 202, resp.text
    scene = resp.json()["scene"]
    assert (
        scene["source"] == "uri"
        and scene["origin"]["lat_deg"] == 48.0
        and scene["origin_source"] == "request"
    )
    assert service.wait_job(resp.json()["job"]["id"])["status"] == "succeeded"
    fc = service.client.get(f"/scenes/{scene['id']}/map.geojson").json()
    assert fc["autolabel"]["origin"]["lat_deg"] == 48.0  # the override wins over the log's
    lons = [
        c[0]
        for f in fc["features"]
        if f["geometry"]["type"] == "LineString"
        for c in f["geometry"]["coordinates"]
    ]
    assert all(10.99 < lon < 11.01 for lon in lons)


def test_auth_and_malformed_requests(service) -> None:  # type: ignore[no-untyped-def]
    log = service.scene("auth")
    before = _state(service)
    assert service.submit(log, headers={}).status_code == 401
    assert service.submit(log, headers=fx.REVIEW).status_code == 403
    r = service.client.post(
        "/scenes", content=b"hello", headers={**fx.SUBMIT, "content-type": "text/plain"}
    )
    assert r.status_code == 415 and "content type" in r.json()["message"]
    r = service.client.post(
        "/scenes", content=b"{not json", headers={**fx.SUBMIT, "content-type": "application/json"}
    )
    assert r.status_code == 422 and "JSON" in r.json()["message"]
    r = service.client.post("/scenes", files={"other": ("x", b"abc")}, headers=fx.SUBMIT)
    assert r.status_code == 422 and "'file'" in r.json()["message"]
    r = service.submit(log, origin=json.dumps({"lat_deg": 123, "lon_deg": 0}))
    assert r.status_code == 422 and "origin" in r.json()["message"]
    assert _state(service) == before


def test_failing_job_says_why_and_server_keeps_serving(service) -> None:  # type: ignore[no-untyped-def]
    # A valid log without a GT map: the oracle labeler cannot label it (bad input, no retry).
    resp = service.submit(service.scene("nogt", with_gt=False))
    assert resp.status_code == 202
    job = service.wait_job(resp.json()["job"]["id"])
    assert job["status"] == "failed" and job["error_kind"] == "bad_input" and job["attempts"] == 1
    assert "ground-truth" in job["error"] and ".mcap" in job["error"]
    scene_id = resp.json()["scene"]["id"]
    assert service.client.get(f"/scenes/{scene_id}/map").status_code == 404
    assert not (
        service.settings.artifact_dir / "scenes" / str(scene_id) / "runs" / f"job-{job['id']}"
    ).exists()
    assert service.client.get("/healthz").status_code == 200
    ok = service.submit(service.scene("after"))
    assert service.wait_job(ok.json()["job"]["id"])["status"] == "succeeded"


def test_raw_body_upload(service, tmp_path) -> None:  # type: ignore[no-untyped-def]
    log = service.scene("raw")
    headers = {**fx.SUBMIT, "content-type": "application/octet-stream"}
    r = service.client.post(
        "/scenes", content=log.read_bytes(), params={"name": "raw-one"}, headers=headers
    )
    assert r.status_code == 202, r.text
    assert (
        r.json()["scene"]["name"] == "raw-one"
        and r.json()["scene"]["size_bytes"] == log.stat().st_size
    )
    assert service.wait_job(r.json()["job"]["id"])["status"] == "succeeded"
    before = _state(service)
    bad = service.client.post("/scenes", content=log.read_bytes()[:-100], headers=headers)
    assert bad.status_code == 422 and "truncated" in bad.json()["message"]
    assert _state(service) == before
