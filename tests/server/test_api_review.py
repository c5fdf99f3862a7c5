"""Review accept / reject / edit with history; the export reflects reviews; re-runs keep them."""

from __future__ import annotations

import sys

import psycopg
import pytest
import shapely

fx = sys.modules["autolabel_service_fixtures"]


@pytest.fixture(scope="module")
def scene_id(service) -> int:  # type: ignore[no-untyped-def]
    body = service.submit(service.scene("review")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    return int(body["scene"]["id"])


def _by_key(service, scene_id: int, **params) -> dict:  # type: ignore[no-untyped-def]
    m = service.client.get(f"/scenes/{scene_id}/map", params=params).json()
    return {fx.element_name(e): e for e in m["elements"]}


def _features_by_name(service, scene_id: int, fc: dict) -> dict:  # type: ignore[no-untyped-def]
    version = fc["autolabel"]["version"]
    names = {
        e["id"]: fx.element_name(e)
        for e in service.client.get(f"/scenes/{scene_id}/map", params={"version": version}).json()[
            "elements"
        ]
    }
    return {names[f["properties"]["db_id"]]: f for f in fc["features"]}


def _review(service, element_id: int, headers=fx.REVIEW, **body):  # type: ignore[no-untyped-def]
    return service.client.post(f"/elements/{element_id}/review", json=body, headers=headers)


def test_accept_reject_edit_and_history(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    els = _by_key(service, scene_id)
    acc = _review(service, els["div-left"]["id"], decision="accept", comment="looks right")
    assert acc.status_code == 201 and acc.json()["reviewer"].startswith("token-")
    assert _review(service, els["curb-left"]["id"], decision="reject").status_code == 201
    new_line = {"type": "LineString", "coordinates": [[-20.0, -2.0], [40.0, -2.0]]}
    edit = _review(service, els["div-right"]["id"], decision="edit", geometry=new_line, crs="local")
    assert edit.status_code == 201, edit.text
    # a second decision on the same element is appended, never replacing the first
    assert (
        _review(
            service, els["div-left"]["id"], decision="reject", comment="on 2nd look"
        ).status_code
        == 201
    )

    hist = service.client.get(f"/elements/{els['div-left']['id']}/history").json()
    assert [r["decision"] for r in hist["reviews"]] == ["accept", "reject"]
    assert hist["reviews"][0]["comment"] == "looks right"
    assert hist["element"]["review_status"] == "rejected"

    after = _by_key(service, scene_id)
    assert after["div-right"]["review_status"] == "edited"
    assert after["div-right"]["geometry"]["coordinates"] == [[-20.0, -2.0], [40.0, -2.0]]
    pending = _by_key(service, scene_id, review_status="pending")
    assert set(pending) == {"curb-right", "xing"}

    fc = service.client.get(f"/scenes/{scene_id}/map.geojson", params={"crs": "local"}).json()
    feats = _features_by_name(service, scene_id, fc)
    assert "curb-left" not in feats and "div-left" not in feats  # rejected elements are out
    assert feats["div-right"]["properties"]["review_status"] == "edited"
    assert feats["div-right"]["geometry"]["coordinates"] == [[-20.0, -2.0], [40.0, -2.0]]


def test_edit_in_wgs84(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    from autolabel import geodesy

    el = _by_key(service, scene_id)["xing"]
    ring_m = [[41.0, -5.0], [43.0, -5.0], [43.0, 5.0], [41.0, 5.0]]
    import numpy as np

    lon, lat = geodesy.to_wgs84(np.array(ring_m), origin=fx.ORIGIN)
    ring = [[a, b] for a, b in zip(lon, lat, strict=True)]
    resp = _review(
        service,
        el["id"],
        decision="edit",
        geometry={"type": "Polygon", "coordinates": [ring + ring[:1]]},
    )
    assert resp.status_code == 201, resp.text
    stored = shapely.Polygon(resp.json()["geometry"]["coordinates"][0])
    assert stored.symmetric_difference(shapely.Polygon(ring_m)).area < 0.05  # 1e-8 deg ~ 1 mm
    assert stored.exterior.is_ccw


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ({"decision": "edit"}, "geometry: Field required"),
        (
            {
                "decision": "edit",
                "crs": "local",
                "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]},
            },
            "LineString",
        ),
        (
            {
                "decision": "edit",
                "crs": "local",
                "geometry": {"type": "LineString", "coordinates": [[0, 0], ["x", 1]]},
            },
            "number",
        ),
        (
            {
                "decision": "edit",
                "crs": "local",
                "geometry": {"type": "LineString", "coordinates": [[0, 0]]},
            },
            "at least 2",
        ),
        (
            {
                "decision": "edit",
                "crs": "local",
                "geometry": {"type": "LineString", "coordinates": [[0, 0], [1e9, 0]]},
            },
            "extent",
        ),
        (
            {
                "decision": "edit",
                "crs": "local",
                "geometry": {"type": "LineString", "coordinates": [[0, 0], [0, 0]]},
            },
            "degenerate",
        ),
        (
            {
                "decision": "edit",
                "crs": "wgs84",
                "geometry": {"type": "LineString", "coordinates": [[500, 0], [8.4, 49]]},
            },
            "out of range",
        ),
        (
            {
                "decision": "accept",
                "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 0]]},
            },
            "accept.geometry: Extra inputs are not permitted",
        ),
        ({"decision": "approve"}, "decision"),
    ],
)
def test_malformed_edits_are_422_and_write_nothing(service, scene_id, body, needle) -> None:  # type: ignore[no-untyped-def]
    el = _by_key(service, scene_id)["curb-right"]
    before = service.sql("SELECT count(*) FROM reviews")[0][0]
    resp = _review(service, el["id"], **body)
    assert resp.status_code == 422, resp.text
    assert needle in resp.json()["message"]
    assert service.sql("SELECT count(*) FROM reviews")[0][0] == before


def test_self_intersecting_polygon_rejected(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    el = _by_key(service, scene_id)["xing"]
    bowtie = {"type": "Polygon", "coordinates": [[[40, -5], [44, 5], [44, -5], [40, 5], [40, -5]]]}
    resp = _review(service, el["id"], decision="edit", geometry=bowtie, crs="local")
    assert resp.status_code == 422 and "not valid" in resp.json()["message"]


def test_review_needs_review_scope(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    el = _by_key(service, scene_id)["xing"]
    no = _review(service, el["id"], headers={}, decision="accept")
    assert no.status_code == 401 and "bearer" in no.json()["message"]
    wrong = _review(service, el["id"], headers=fx.SUBMIT, decision="accept")
    assert wrong.status_code == 403 and "review" in wrong.json()["message"]
    bad = _review(service, el["id"], headers={"Authorization": "Bearer nope"}, decision="accept")
    assert bad.status_code == 401
    assert _review(service, el["id"], headers=fx.ADMIN, decision="accept").status_code == 201


def test_history_rows_are_append_only(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    with psycopg.connect(service.url) as conn, pytest.raises(psycopg.errors.InsufficientPrivilege):
        conn.execute("UPDATE reviews SET decision = 'accept'")
    with psycopg.connect(service.url) as conn, pytest.raises(psycopg.errors.InsufficientPrivilege):
        conn.execute("DELETE FROM elements")


def test_relabel_makes_a_new_version_and_keeps_reviews(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    v1 = _by_key(service, scene_id)
    reviews_before = service.sql(
        "SELECT id, element_id, decision, geometry::text FROM reviews ORDER BY id"
    )
    resp = service.client.post(f"/scenes/{scene_id}/relabel", headers=fx.SUBMIT)
    assert resp.status_code == 202, resp.text
    assert service.wait_job(resp.json()["job"]["id"])["status"] == "succeeded"
    versions = service.client.get(f"/scenes/{scene_id}/versions").json()
    assert [v["number"] for v in versions["versions"]] == [1, 2]
    v2 = _by_key(service, scene_id)
    assert {e["version"] for e in v2.values()} == {2}
    assert {e["review_status"] for e in v2.values()} == {"pending"}
    # version 1 and its reviews are untouched
    again = _by_key(service, scene_id, version=1)
    assert {k: e["review_status"] for k, e in again.items()} == {
        k: e["review_status"] for k, e in v1.items()
    }
    assert again["div-right"]["geometry"] == v1["div-right"]["geometry"]
    assert (
        service.sql("SELECT id, element_id, decision, geometry::text FROM reviews ORDER BY id")
        == reviews_before
    )
    fc1 = service.client.get(
        f"/scenes/{scene_id}/map.geojson", params={"version": 1, "crs": "local"}
    ).json()
    assert "curb-left" not in _features_by_name(service, scene_id, fc1)


def test_relabel_conflicts_while_a_job_is_active(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    service.sql("SELECT 1")
    first = service.client.post(f"/scenes/{scene_id}/relabel", headers=fx.SUBMIT)
    second = service.client.post(f"/scenes/{scene_id}/relabel", headers=fx.SUBMIT)
    statuses = {first.status_code, second.status_code}
    assert 202 in statuses
    if second.status_code != 202:
        assert second.status_code == 409 and "already has job" in second.json()["message"]
    for r in (first, second):
        if r.status_code == 202:
            service.wait_job(r.json()["job"]["id"])


def test_cached_geojson_follows_new_reviews(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    url = f"/scenes/{scene_id}/map.geojson"
    before = service.client.get(url, params={"crs": "local"}).json()
    assert service.client.get(url, params={"crs": "local"}).json() == before  # served from cache
    el = _by_key(service, scene_id)["curb-right"]
    assert _review(service, el["id"], decision="reject").status_code == 201
    after = service.client.get(url, params={"crs": "local"}).json()
    assert len(after["features"]) == len(before["features"]) - 1
    assert el["id"] not in {f["properties"]["db_id"] for f in after["features"]}
