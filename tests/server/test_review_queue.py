"""The review queue (riskiest pending first, with reasons, paginated, per scene and across
scenes) and auto-accepts as `auto` reviews in the append-only history, on the real database."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from autolabel.elements import MapElement, VectorMap
from server.db.models import AUTO_REVIEWER
from workers.labeling import LabelOutcome
from workers.results import write_version

fx = sys.modules["autolabel_service_fixtures"]


def _el(
    cls: int, pts, conf: float, key: str, *, agree: float = 1.0, state: str = "pending"
) -> MapElement:  # type: ignore[no-untyped-def]
    attrs = {
        "frames_seen": "10",
        "keyframes_covering": "10",
        "keyframe_agreement": f"{agree:.3f}",
        "review_state": state,
        "raw_score": "0.8",
    }
    return MapElement(cls, np.asarray(pts, float), score=conf, element_id=key, attrs=attrs)


def _outcome(prefix: str) -> LabelOutcome:
    x = [0.0, 40.0]
    els = [
        _el(0, np.column_stack([x, [0.0, 0.0]]), 0.95, f"{prefix}/A"),  # duplicate of C
        _el(0, np.column_stack([x, [8.0, 8.0]]), 0.60, f"{prefix}/B", agree=0.5),
        _el(0, np.column_stack([x, [0.3, 0.3]]), 0.90, f"{prefix}/C"),
        _el(2, [[0.0, 20.0], [40.0, 30.0]], 0.80, f"{prefix}/D"),  # D and E cross
        _el(2, [[0.0, 30.0], [40.0, 20.0]], 0.85, f"{prefix}/E"),
        _el(
            1,
            [[50.0, -4.0], [54.0, -4.0], [54.0, 4.0], [50.0, 4.0]],
            0.99,
            f"{prefix}/F",
            state="auto_accepted",
        ),
    ]
    summary = {"auto_accept": {"precision_target": 0.98, "accepted": 1, "pending": 5}}
    return LabelOutcome(
        vector_map=VectorMap(tuple(els), frame="map", origin=fx.ORIGIN),
        origin=fx.ORIGIN,
        summary=summary,
        files={},
        model_version="test",
        extent_m=(-50.0, -50.0, 100.0, 100.0),
    )


@pytest.fixture(scope="module")
def svc(db_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator:  # type: ignore[type-arg]
    """The API without a worker: versions are written with write_version, as a worker does."""
    s = fx.make_service(db_url, tmp_path_factory.mktemp("queue"))
    yield s
    s.close()


def _scene_with_version(svc, name: str) -> int:  # type: ignore[no-untyped-def]
    body = svc.submit(svc.scene(name)).json()
    with svc.client.app.state.sessions.begin() as session:
        write_version(session, job_id=body["job"]["id"], outcome=_outcome(name))
    return int(body["scene"]["id"])


@pytest.fixture(scope="module")
def scenes(svc) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    return _scene_with_version(svc, "qa"), _scene_with_version(svc, "qb")


def _keys(page: dict) -> list[str]:
    return [it["element_key"].split("/")[-1] for it in page["items"]]


def test_queue_orders_pending_by_risk_with_reasons(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    a, _ = scenes
    r = svc.client.get(f"/scenes/{a}/review-queue")
    assert r.status_code == 200, r.text
    page = r.json()
    # B: 0.40 + half its keyframes disagree (0.25); D, E cross (0.20 / 0.15 + 0.25);
    # C, A near-duplicates (0.10 / 0.05 + 0.25); F was auto-accepted: not pending
    assert _keys(page) == ["B", "D", "E", "C", "A"]
    assert page["total"] == 5 and page["next_offset"] is None
    assert [it["position"] for it in page["items"]] == [1, 2, 3, 4, 5]
    items = {k: it for k, it in zip(_keys(page), page["items"], strict=True)}
    assert items["B"]["risk"] == pytest.approx(0.65)
    assert "held by 5 of the 10 keyframes that see it" in items["B"]["reasons"]
    assert items["D"]["reasons"][-1] == f"crosses element {items['E']['element_id']}"
    assert items["A"]["reasons"][-1].startswith(
        f"near-duplicate of element {items['C']['element_id']} (0.3 m)"
    )
    assert items["A"]["reason"].startswith("confidence 0.95; near-duplicate")
    assert items["A"]["centroid_m"] == pytest.approx([20.0, 0.0])
    assert items["A"]["geometry"]["type"] == "LineString" and items["A"]["class_name"] == "divider"


def test_queue_pages_and_filters(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    a, _ = scenes
    first = svc.client.get(f"/scenes/{a}/review-queue", params={"limit": 2}).json()
    assert _keys(first) == ["B", "D"] and first["next_offset"] == 2
    second = svc.client.get(f"/scenes/{a}/review-queue", params={"limit": 2, "offset": 2}).json()
    assert _keys(second) == ["E", "C"] and [it["position"] for it in second["items"]] == [3, 4]
    curbs = svc.client.get(f"/scenes/{a}/review-queue", params={"class": "boundary"}).json()
    assert _keys(curbs) == ["D", "E"] and curbs["total"] == 2


def test_auto_accept_is_an_auto_review_a_person_can_reverse(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    _, b = scenes
    els = svc.client.get(f"/scenes/{b}/map").json()["elements"]
    f = next(e for e in els if e["element_key"].endswith("/F"))
    assert f["review_status"] == "accepted"
    assert sum(e["review_status"] == "pending" for e in els) == 5
    hist = svc.client.get(f"/elements/{f['id']}/history").json()
    assert [(r["decision"], r["reviewer"]) for r in hist["reviews"]] == [("accept", AUTO_REVIEWER)]
    r = svc.client.post(
        f"/elements/{f['id']}/review", json={"decision": "reject"}, headers=fx.REVIEW
    )
    assert r.status_code == 201, r.text
    hist = svc.client.get(f"/elements/{f['id']}/history").json()
    assert [r["reviewer"] == AUTO_REVIEWER for r in hist["reviews"]] == [True, False]
    assert hist["element"]["review_status"] == "rejected"
    rows = svc.sql(
        "SELECT count(*) FROM reviews r JOIN elements e ON e.id = r.element_id WHERE e.scene_id = %s AND r.reviewer = 'auto'",
        b,
    )
    assert rows[0][0] == 1


def test_decisions_leave_the_queue_and_the_cross_scene_queue_merges(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    a, b = scenes
    page = svc.client.get(f"/scenes/{b}/review-queue").json()
    by = dict(zip(_keys(page), page["items"], strict=True))
    # rejecting C: it leaves the queue, and A is no longer anyone's duplicate
    r = svc.client.post(
        f"/elements/{by['C']['element_id']}/review", json={"decision": "reject"}, headers=fx.REVIEW
    )
    assert r.status_code == 201
    after = svc.client.get(f"/scenes/{b}/review-queue").json()
    assert _keys(after) == ["B", "D", "E", "A"]
    a_item = after["items"][-1]
    assert a_item["risk"] == pytest.approx(0.05) and a_item["reasons"] == ["confidence 0.95"]
    every = svc.client.get("/review-queue", params={"limit": 4}).json()
    assert every["total"] == 9
    assert [(it["scene_id"], k) for it, k in zip(every["items"], _keys(every), strict=True)] == [
        (a, "B"),
        (b, "B"),
        (a, "D"),
        (b, "D"),
    ]
    assert every["next_offset"] == 4


def test_bad_queue_requests_are_named(svc, scenes) -> None:  # type: ignore[no-untyped-def]
    a, _ = scenes
    assert svc.client.get("/scenes/999999/review-queue").status_code == 404
    assert svc.client.get(f"/scenes/{a}/review-queue", params={"version": 7}).status_code == 404
    bad = svc.client.get(f"/scenes/{a}/review-queue", params={"class": "lane"})
    assert bad.status_code == 422 and "unknown class 'lane'" in bad.text
    assert svc.client.get("/review-queue", params={"limit": 0}).status_code == 422


def test_auto_accept_settings_are_checked(tmp_path: Path) -> None:
    from server.settings import Settings

    assert Settings(data_dir=tmp_path).auto_accept is True
    off = Settings(data_dir=tmp_path, _env_file=None, auto_accept=False, auto_accept_precision=0.99)
    assert (off.auto_accept, off.auto_accept_precision) == (False, 0.99)
    with pytest.raises(ValueError, match="auto_accept_precision"):
        Settings(data_dir=tmp_path, auto_accept_precision=1.5)
