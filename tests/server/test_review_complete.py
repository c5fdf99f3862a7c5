"""Completing reviews: added elements, the completion (refused while elements are pending),
the GeoJSON and recording showing both, and the review export; on the real database."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import psycopg
import pytest
from rerun.chunk import RrdReader

from autolabel import geodesy
from server.db.roles import OWNER_ROLE

fx = sys.modules["autolabel_service_fixtures"]

NEW_DIVIDER = {"type": "LineString", "coordinates": [[-10.0, 0.0], [30.0, 0.0]]}


@pytest.fixture(scope="module")
def scene_id(service) -> int:  # type: ignore[no-untyped-def]
    body = service.submit(service.scene("complete")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    return int(body["scene"]["id"])


def _map(service, scene_id: int, **params) -> list[dict]:  # type: ignore[no-untyped-def]
    return service.client.get(f"/scenes/{scene_id}/map", params=params).json()["elements"]


def _add(service, scene_id: int, headers=fx.REVIEW, **body):  # type: ignore[no-untyped-def]
    return service.client.post(f"/scenes/{scene_id}/elements", json=body, headers=headers)


def _complete(service, scene_id: int, headers=fx.REVIEW, **body):  # type: ignore[no-untyped-def]
    return service.client.post(f"/scenes/{scene_id}/review-complete", json=body, headers=headers)


def _counts(service) -> tuple[int, int, int]:  # type: ignore[no-untyped-def]
    return (
        service.sql("SELECT count(*) FROM elements")[0][0],
        service.sql("SELECT count(*) FROM reviews")[0][0],
        service.sql("SELECT count(*) FROM review_completions")[0][0],
    )


def test_add_element_in_local_and_wgs84(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    labeled = {e["id"] for e in _map(service, scene_id)}
    resp = _add(service, scene_id, class_name="divider", geometry=NEW_DIVIDER, crs="local",
                comment="missed centre line")  # fmt: skip
    assert resp.status_code == 201, resp.text
    body = resp.json()
    el = body["element"]
    assert el["review_status"] == "added" and el["class_name"] == "divider" and el["version"] == 1
    assert el["element_key"] == "added/0001" and el["id"] not in labeled
    assert el["geometry"]["coordinates"] == NEW_DIVIDER["coordinates"]
    assert [r["decision"] for r in body["reviews"]] == ["add"]
    hist = service.client.get(f"/elements/{el['id']}/history").json()
    assert [(r["decision"], r["comment"]) for r in hist["reviews"]] == [
        ("add", "missed centre line")
    ]

    # a crossing in WGS84 [lon, lat], stored in map metres
    ring_m = np.array([[20.0, -4.0], [23.0, -4.0], [23.0, 4.0], [20.0, 4.0], [20.0, -4.0]])
    lon, lat = geodesy.to_wgs84(ring_m, origin=fx.ORIGIN)
    ring = [[a, b] for a, b in zip(lon, lat, strict=True)]
    resp = _add(service, scene_id, class_name="ped_crossing",
                geometry={"type": "Polygon", "coordinates": [ring]})  # fmt: skip
    assert resp.status_code == 201, resp.text
    stored = np.asarray(resp.json()["element"]["geometry"]["coordinates"][0])
    assert np.abs(np.sort(stored[:-1], axis=0) - np.sort(ring_m[:-1], axis=0)).max() < 0.01
    assert resp.json()["element"]["element_key"] == "added/0002"

    added = _map(service, scene_id, review_status="added")
    assert {e["element_key"] for e in added} == {"added/0001", "added/0002"}
    fc = service.client.get(f"/scenes/{scene_id}/map.geojson", params={"crs": "local"}).json()
    props = {f["properties"]["db_id"]: f["properties"] for f in fc["features"]}
    assert {props[e["id"]]["review_status"] for e in added} == {"added"}
    assert fc["autolabel"]["review_complete"] is False


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        (
            {
                "class_name": "divider",
                "crs": "local",
                "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]},
            },
            "LineString",
        ),
        (
            {
                "class_name": "divider",
                "crs": "local",
                "geometry": {"type": "LineString", "coordinates": [[0, 0]]},
            },
            "at least 2",
        ),
        (
            {
                "class_name": "divider",
                "crs": "local",
                "geometry": {"type": "LineString", "coordinates": [[0, 0], [1e9, 0]]},
            },
            "extent",
        ),
        (
            {
                "class_name": "boundary",
                "crs": "local",
                "geometry": {"type": "LineString", "coordinates": [[0, 0], [0, 0]]},
            },
            "degenerate",
        ),
        (
            {
                "class_name": "divider",
                "crs": "wgs84",
                "geometry": {"type": "LineString", "coordinates": [[500, 0], [8.4, 49]]},
            },
            "out of range",
        ),
        (
            {
                "class_name": "ped_crossing",
                "crs": "local",
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [[[40, -5], [44, 5], [44, -5], [40, 5], [40, -5]]],
                },
            },
            "not valid",
        ),
        ({"class_name": "lane", "crs": "local", "geometry": NEW_DIVIDER}, "class_name"),
        ({"class_name": "divider", "crs": "local"}, "geometry"),
        ({"class_name": "divider", "crs": "local", "geometry": NEW_DIVIDER, "score": 1}, "score"),
    ],
)
def test_bad_added_elements_are_422_and_write_nothing(service, scene_id, body, needle) -> None:  # type: ignore[no-untyped-def]
    before = _counts(service)
    resp = _add(service, scene_id, **body)
    assert resp.status_code == 422, resp.text
    assert needle in resp.json()["message"]
    assert _counts(service) == before


def test_adding_needs_the_review_scope_and_a_scene(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    body = {"class_name": "divider", "crs": "local", "geometry": NEW_DIVIDER}
    before = _counts(service)
    assert _add(service, scene_id, headers={}, **body).status_code == 401
    wrong = _add(service, scene_id, headers=fx.SUBMIT, **body)
    assert wrong.status_code == 403 and "review" in wrong.json()["message"]
    assert _complete(service, scene_id, headers=fx.SUBMIT).status_code == 403
    missing = _add(service, 999_999, **body)
    assert missing.status_code == 404 and "999999" in missing.json()["message"]
    assert _counts(service) == before


def test_completion_is_refused_while_elements_are_pending(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    pending = _map(service, scene_id, review_status="pending")
    assert pending
    before = _counts(service)
    resp = _complete(service, scene_id)
    assert resp.status_code == 409, resp.text
    msg = resp.json()["message"]
    assert f"{len(pending)} pending element(s)" in msg and str(pending[0]["id"]) in msg
    assert _counts(service) == before
    # no export before a completion
    exp = service.client.get(f"/scenes/{scene_id}/review-export")
    assert exp.status_code == 409 and "no completed review" in exp.json()["message"]


def test_complete_then_export(service, scene_id, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    by_name = {fx.element_name(e): e for e in _map(service, scene_id, review_status="pending")}
    review = "/elements/{}/review"
    ok = [
        service.client.post(review.format(by_name["div-left"]["id"]), json={"decision": "accept"}, headers=fx.REVIEW),
        service.client.post(review.format(by_name["curb-left"]["id"]), json={"decision": "reject"}, headers=fx.REVIEW),
        service.client.post(review.format(by_name["div-right"]["id"]), json={"decision": "edit", "crs": "local",
                            "geometry": {"type": "LineString", "coordinates": [[-20.0, -2.0], [40.0, -2.0]]}}, headers=fx.REVIEW),
        service.client.post(review.format(by_name["curb-right"]["id"]), json={"decision": "accept"}, headers=fx.REVIEW),
        service.client.post(review.format(by_name["xing"]["id"]), json={"decision": "accept"}, headers=fx.REVIEW),
    ]  # fmt: skip
    assert [r.status_code for r in ok] == [201] * 5
    # an added element must not be pending either: it is decided by being added
    done = _complete(service, scene_id, comment="all checked")
    assert done.status_code == 201, done.text
    c = done.json()
    assert (
        c["version"] == 1 and c["comment"] == "all checked" and c["reviewer"].startswith("token-")
    )
    assert c["counts"] == {"accepted": 3, "rejected": 1, "edited": 1, "added": 2}
    assert c["review_watermark"] == service.sql("SELECT max(id) FROM reviews")[0][0]

    fc = service.client.get(f"/scenes/{scene_id}/map.geojson", params={"crs": "local"}).json()
    assert fc["autolabel"]["review_complete"] is True
    assert fc["autolabel"]["review_completed_by"] == c["reviewer"]

    exp = service.client.get(f"/scenes/{scene_id}/review-export")
    assert exp.status_code == 200, exp.text
    e = exp.json()
    scene = service.client.get(f"/scenes/{scene_id}").json()
    assert e["format"] == "autolabel-review-export/1" and e["version"] == 1
    assert e["log"]["sha256"] == scene["sha256"] and Path(e["log"]["path"]).is_file()
    assert e["completion"]["id"] == c["id"] and e["model_version"] == "oracle"
    assert sorted(x["status"] for x in e["elements"]) == ["accepted"] * 3 + ["added"] * 2 + [
        "edited"
    ]
    assert [x["id"] for x in e["rejected"]] == [by_name["curb-left"]["id"]]
    edited = next(x for x in e["elements"] if x["status"] == "edited")
    assert edited["geometry"]["coordinates"] == [[-20.0, -2.0], [40.0, -2.0]]

    # the export is training data as it stands (autolabel/review_samples.py)
    from autolabel.review_samples import load_export, reviewed_samples, reviewed_scene

    (tmp_path / "export.json").write_text(exp.text)
    scene = reviewed_scene(load_export(tmp_path / "export.json"))
    samples = reviewed_samples(scene)
    version = service.client.get(f"/scenes/{scene_id}/versions").json()["versions"][0]
    assert len(samples) == version["summary"]["keyframes"]
    assert samples[0].token.startswith(f"scene-{scene_id}:v1:c{c['id']}/")
    boundaries = [x for s in samples for x in s.elements if x.class_id == 2]
    assert boundaries and max(x.points[:, 1].mean() for x in boundaries) < 0  # rejected left curb

    # later reviews and additions do not change what this completion exported
    later = service.client.post(
        review.format(by_name["div-left"]["id"]), json={"decision": "reject"}, headers=fx.REVIEW
    )
    assert later.status_code == 201
    assert _add(service, scene_id, class_name="boundary", crs="local",
                geometry={"type": "LineString", "coordinates": [[0.0, 8.0], [20.0, 8.0]]}).status_code == 201  # fmt: skip
    assert service.client.get(f"/scenes/{scene_id}/review-export").json() == e
    # ... until the review is completed again
    again = _complete(service, scene_id)
    assert again.status_code == 201
    e2 = service.client.get(f"/scenes/{scene_id}/review-export").json()
    assert e2["completion"]["id"] == again.json()["id"]
    assert by_name["div-left"]["id"] in {x["id"] for x in e2["rejected"]}
    assert "added/0003" in {x["element_key"] for x in e2["elements"]}

    # the served recording shows the added elements in their state
    rrd = service.client.get(f"/scenes/{scene_id}/recording.rrd")
    assert rrd.status_code == 200
    path = tmp_path / "reviewed.rrd"
    path.write_bytes(rrd.content)
    labels = set()
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if str(chunk.entity_path) == "/world/map/divider":
            rb = chunk.to_record_batch()
            if "LineStrips3D:labels" in rb.schema.names:
                labels |= {
                    " ".join(lab.split()[:2])
                    for row in rb.column("LineStrips3D:labels").to_pylist()
                    if row
                    for lab in row
                }
    assert "added/0001 added" in labels


def test_completions_are_append_only(service, scene_id) -> None:  # type: ignore[no-untyped-def]
    assert service.sql("SELECT count(*) FROM review_completions")[0][0] >= 1
    with psycopg.connect(service.url) as conn, pytest.raises(psycopg.errors.InsufficientPrivilege):
        conn.execute("UPDATE review_completions SET reviewer = 'someone'")
    with psycopg.connect(service.url) as conn, pytest.raises(psycopg.errors.InsufficientPrivilege):
        conn.execute("DELETE FROM review_completions")
    with psycopg.connect(service.url) as conn, pytest.raises(psycopg.errors.InsufficientPrivilege):
        conn.execute("TRUNCATE review_completions")
    # the owner (migrations) is refused by the triggers
    info = psycopg.conninfo.conninfo_to_dict(service.url)
    info["user"] = OWNER_ROLE
    owner = psycopg.conninfo.make_conninfo(**{k: str(v) for k, v in info.items() if v is not None})
    for statement, what in (
        ("UPDATE review_completions SET reviewer = 'someone'", "UPDATE"),
        ("DELETE FROM review_completions", "DELETE"),
        ("TRUNCATE review_completions", "TRUNCATE"),
    ):
        with psycopg.connect(owner) as conn, pytest.raises(psycopg.Error) as err:
            conn.execute(statement)
        assert f"append-only: {what} refused" in str(err.value)
