"""Bad input the service tests did not cover yet (issue 9 item 1): a log truncated at 10 random
offsets, 0-point and NaN/inf sweeps through a real job, unknown and out-of-range ids, malformed
JSON bodies, and review edits with millions of vertices. Each is a clear 4xx (or a job that
ends with a reason) and leaves no rows or files behind."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from autolabel.elements import Pose
from autolabel.io.mcap_writer import SceneLogWriter
from autolabel.scene import POINT_DTYPE, LidarSweep, SceneInfo
from schemas.elements import MAX_EDIT_VERTICES
from server.body_limit import MAX_JSON_BODY_BYTES

fx = sys.modules["autolabel_service_fixtures"]
RAW = {**fx.SUBMIT, "content-type": "application/octet-stream"}


def _state(service) -> tuple:  # type: ignore[no-untyped-def]
    """Row counts of every table a request could write, and the files in the upload dir."""
    rows = service.sql(
        "SELECT (SELECT count(*) FROM scenes), (SELECT count(*) FROM jobs),"
        " (SELECT count(*) FROM procrastinate_jobs WHERE task_name = 'label_scene'), (SELECT count(*) FROM reviews),"
        " (SELECT count(*) FROM label_versions)"
    )[0]
    up = service.settings.upload_dir
    return rows, sorted(p.name for p in up.iterdir()) if up.exists() else []


@pytest.fixture(scope="module")
def labeled(service) -> dict:  # type: ignore[no-untyped-def]
    """One labeled scene: its id and the id of an element (a curb LineString)."""
    body = service.submit(service.scene("base")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    scene_id = body["scene"]["id"]
    els = service.client.get(f"/scenes/{scene_id}/map").json()["elements"]
    curb = next(e for e in els if e["class_name"] == "boundary")
    return {"scene": scene_id, "element": curb["id"], "job": body["job"]["id"]}


def test_truncated_at_ten_random_offsets(service) -> None:  # type: ignore[no-untyped-def]
    good = service.scene("cut").read_bytes()
    offsets = sorted(np.random.default_rng(9).integers(1, len(good), size=10).tolist())
    before = _state(service)
    for cut in offsets:
        r = service.client.post("/scenes", content=good[:cut], headers=RAW)
        assert r.status_code == 422, (cut, r.text)
        assert r.json()["code"] == "invalid_log" and r.json()["message"], cut
        assert _state(service) == before, f"cut at {cut} of {len(good)} left rows or files"


def _log_with_points(path: Path, make_points) -> Path:  # type: ignore[no-untyped-def]
    """A straight-road log (GT embedded) whose sweep k has the points `make_points(k, rng)`."""
    rng = np.random.default_rng(1)
    info = SceneInfo(name=path.stem, origin=fx.ORIGIN, location="test")
    with SceneLogWriter(path, info=info, sensor_to_ego=Pose.from_xy_yaw(0, 0, 0, z=1.8)) as w:
        w.write_gt_map(fx.straight_road_gt())
        for k in range(20):
            t = k * 100_000_000
            w.write_sweep(
                Pose.from_xy_yaw(k, 0.0, 0.0, timestamp_ns=t), LidarSweep(t, make_points(k, rng))
            )
    return path


def _points(n: int, rng: np.random.Generator) -> np.ndarray:
    pts = np.zeros(n, POINT_DTYPE)
    pts["x"], pts["y"] = rng.uniform(-30, 30, n), rng.uniform(-15, 15, n)
    pts["z"], pts["intensity"] = -1.8, rng.uniform(0, 50, n)
    return pts


def _nonfinite(k: int, rng: np.random.Generator) -> np.ndarray:
    pts = _points(400, rng)
    if k % 2 == 0:
        pts["x"][::7] = np.nan
        pts["y"][::11] = np.inf
        pts["intensity"][::13] = -np.inf
    if k == 5:
        pts["z"][:] = np.nan  # a sweep with no finite point at all
    return pts


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(lambda k, rng: _points(0 if k % 3 == 0 else 300, rng), id="zero_point_sweeps"),
        pytest.param(_nonfinite, id="nan_inf_points"),
    ],
)
def test_degenerate_sweeps_label_or_fail_with_a_reason(service, tmp_path, make) -> None:  # type: ignore[no-untyped-def]
    log = _log_with_points(tmp_path / "odd.mcap", make)
    r = service.submit(log)
    assert r.status_code == 202, r.text
    job = service.wait_job(r.json()["job"]["id"])
    # Oracle labels come from the GT map, so the drive still labels; the bad points are dropped.
    assert job["status"] == "succeeded", job
    scene_id = r.json()["scene"]["id"]
    assert service.client.get(f"/scenes/{scene_id}/versions").json()["count"] == 1
    els = service.client.get(f"/scenes/{scene_id}/map").json()["elements"]
    assert {e["class_name"] for e in els} == {"divider", "boundary", "ped_crossing"}
    for e in els:
        coords = np.asarray(
            e["geometry"]["coordinates"][0]
            if e["geometry"]["type"] == "Polygon"
            else e["geometry"]["coordinates"]
        )
        assert np.isfinite(coords).all(), e


def test_all_nonfinite_log_is_a_failed_job_or_a_4xx(service, tmp_path) -> None:  # type: ignore[no-untyped-def]
    def all_nan(k: int, rng: np.random.Generator) -> np.ndarray:
        pts = _points(200, rng)
        pts["x"][:] = np.nan
        return pts

    r = service.submit(_log_with_points(tmp_path / "nan.mcap", all_nan))
    if r.status_code != 202:
        assert r.status_code == 422 and r.json()["message"], r.text
        return
    job = service.wait_job(r.json()["job"]["id"])
    if job["status"] == "failed":
        assert job["error_kind"] == "bad_input" and job["error"], job
        run = (
            service.settings.artifact_dir
            / "scenes"
            / str(r.json()["scene"]["id"])
            / "runs"
            / f"job-{job['id']}"
        )
        assert not run.exists()
    else:  # the oracle still labels from the embedded GT: then the map is finite
        assert job["status"] == "succeeded", job


UNKNOWN = 987_654_321


@pytest.mark.parametrize(
    ("method", "path", "headers"),
    [
        ("GET", "/scenes/{id}", {}),
        ("GET", "/scenes/{id}/versions", {}),
        ("GET", "/scenes/{id}/map", {}),
        ("GET", "/scenes/{id}/map.geojson", {}),
        ("GET", "/scenes/{id}/frames.json", {}),
        ("GET", "/scenes/{id}/recording.rrd", {}),
        ("POST", "/scenes/{id}/relabel", fx.SUBMIT),
        ("GET", "/jobs/{id}", {}),
        ("POST", "/jobs/{id}/cancel", fx.SUBMIT),
        ("GET", "/elements/{id}/history", {}),
        ("POST", "/elements/{id}/review", fx.REVIEW),
    ],
)
def test_unknown_and_out_of_range_ids(service, method, path, headers) -> None:  # type: ignore[no-untyped-def]
    before = _state(service)
    body = {"decision": "accept"} if path.endswith("review") else None
    r = service.client.request(method, path.format(id=UNKNOWN), json=body, headers=headers)
    assert r.status_code == 404 and r.json()["code"] == "not_found", r.text
    # Past PostgreSQL's integer range and not an integer at all: a 4xx, never a 500.
    for bad in (2**31, 2**63, -1, "abc", "1.5"):
        r = service.client.request(method, path.format(id=bad), json=body, headers=headers)
        assert r.status_code in (404, 422), (bad, r.status_code, r.text)
    assert _state(service) == before


def test_unknown_version_and_filters_are_4xx(service, labeled) -> None:  # type: ignore[no-untyped-def]
    sid = labeled["scene"]
    for params in (
        {"version": 99},
        {"version": 2**40},
        {"bbox": "1,2,3"},
        {"bbox": "a,b,c,d"},
        {"class": "tree"},
        {"min_score": "nan"},
        {"review_status": "maybe"},
    ):
        for route in ("map", "map.geojson"):
            if route == "map.geojson" and "review_status" in params:
                continue
            r = service.client.get(f"/scenes/{sid}/{route}", params=params)
            assert 400 <= r.status_code < 500, (route, params, r.status_code, r.text)


@pytest.mark.parametrize(
    "raw",
    [
        b"{not json",
        b"",
        b"[]",
        b"null",
        b'"accept"',
        b'{"decision": "accept"',
        b"\xff\xfe\x00",
        b'{"decision": "accept", "comment": ' + b'"x' * 3 + b"}",
        b'{"decision": 1}',
    ],
)
def test_malformed_review_bodies_are_422(service, labeled, raw) -> None:  # type: ignore[no-untyped-def]
    before = _state(service)
    r = service.client.post(
        f"/elements/{labeled['element']}/review",
        content=raw,
        headers={**fx.REVIEW, "content-type": "application/json"},
    )
    # 400 only for bytes that are not text at all (FastAPI cannot decode them)
    assert r.status_code == (400 if raw.startswith(b"\xff") else 422), (raw, r.status_code, r.text)
    assert (
        r.json()["code"] in ("invalid_request", "invalid_input", "http_error")
        and r.json()["message"]
    )
    assert _state(service) == before


def test_malformed_uri_submissions_are_422(service) -> None:  # type: ignore[no-untyped-def]
    before = _state(service)
    for raw in (b"{not json", b"[]", b'{"uri": 5}', b'{"uri": null}', b'{"name": "x"}', b""):
        r = service.client.post(
            "/scenes", content=raw, headers={**fx.SUBMIT, "content-type": "application/json"}
        )
        assert r.status_code == 422, (raw, r.text)
    assert _state(service) == before


def _line(n: int) -> dict:
    xs = np.linspace(-20.0, 40.0, n)
    return {"type": "LineString", "coordinates": [[round(float(x), 3), 5.0] for x in xs]}


def test_edit_vertex_cap_is_422(service, labeled) -> None:  # type: ignore[no-untyped-def]
    before = _state(service)
    url = f"/elements/{labeled['element']}/review"
    body = {"decision": "edit", "crs": "local", "geometry": _line(MAX_EDIT_VERTICES + 1)}
    assert len(json.dumps(body)) < MAX_JSON_BODY_BYTES  # under the byte cap: the vertex cap answers
    r = service.client.post(url, json=body, headers=fx.REVIEW)
    assert r.status_code == 422 and f"at most {MAX_EDIT_VERTICES}" in r.json()["message"], r.text
    assert _state(service) == before
    ok = service.client.post(url, json={**body, "geometry": _line(500)}, headers=fx.REVIEW)
    assert ok.status_code == 201, ok.text


def test_million_vertex_edit_is_413_while_streaming(service, labeled) -> None:  # type: ignore[no-untyped-def]
    before = _state(service)
    url = f"/elements/{labeled['element']}/review"
    head = (
        b'{"decision": "edit", "crs": "local", "geometry": {"type": "LineString", "coordinates": ['
    )
    vertices = b",".join([b"[1.0,5.0]"] * 2_000_000)

    def chunks():  # type: ignore[no-untyped-def]
        # No Content-Length (chunked): the cap must trip on the bytes that arrived, not a header.
        yield from (
            head,
            *(vertices[i : i + 65536] for i in range(0, len(vertices), 65536)),
            b"]}}",
        )

    r = service.client.post(
        url, content=chunks(), headers={**fx.REVIEW, "content-type": "application/json"}
    )
    assert r.status_code == 413 and r.json()["code"] == "too_large", r.text
    assert _state(service) == before
    # and with a declared length over the cap
    r = service.client.post(
        url,
        content=head + vertices + b"]}}",
        headers={**fx.REVIEW, "content-type": "application/json"},
    )
    assert r.status_code == 413 and r.json()["code"] == "too_large", r.text
    assert _state(service) == before
    # the same cap guards the JSON branch of POST /scenes
    big_uri = json.dumps({"uri": "/" + "a" * (MAX_JSON_BODY_BYTES + 10)}).encode()
    r = service.client.post(
        "/scenes", content=big_uri, headers={**fx.SUBMIT, "content-type": "application/json"}
    )
    assert r.status_code == 413 and r.json()["code"] == "too_large", r.text
