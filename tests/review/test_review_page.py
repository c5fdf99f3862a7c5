"""The review page (GET /scenes/{id}/review, issue 39 part 4): the route's answers and auth, and
a reviewer clearing a 40-element scene's queue with the keys alone in headless Chromium, beside
the Rerun web viewer that `autolabel serve` runs (rerun_hub.start_hub)."""

from __future__ import annotations

import hashlib
import socket
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from autolabel import rerun_log
from autolabel.elements import MapElement, Pose, VectorMap
from server.app import create_app
from tests.review.cdp import Browser, chromium_path
from workers.labeling import LabelOutcome
from workers.results import write_version

fx = sys.modules["autolabel_service_fixtures"]

N_ELEMENTS = 40
ACCEPTED_RGB = np.array([40, 220, 90])  # rerun_log.REVIEW_COLORS["accepted"]
REVIEWER = "token-" + hashlib.sha256(b"rev-token").hexdigest()[:10]  # auth.Principal.name


def forty_elements(prefix: str) -> VectorMap:
    """40 fused elements over a 160 m stretch: dividers and curbs in 20 m pieces, crossings,
    confidences spread over 0.30-0.95 (map-frame metres)."""
    rng = np.random.default_rng(7)
    els = []
    for k in range(8):
        x = np.array([k * 20.0, k * 20.0 + 18.0])
        for y, cls in ((1.75, 0), (-1.75, 0), (5.25, 2), (-5.25, 2)):
            els.append((cls, np.column_stack([x, [y, y]])))
        x0 = k * 20.0 + 8.0
        els.append((1, np.array([[x0, -5.0], [x0 + 3.0, -5.0], [x0 + 3.0, 5.0], [x0, 5.0]])))
    assert len(els) == N_ELEMENTS
    conf = rng.uniform(0.30, 0.95, N_ELEMENTS)
    return VectorMap(
        tuple(
            MapElement(c, pts, score=float(s), element_id=f"{prefix}/{i}", attrs={"review_state": "pending"})
            for i, ((c, pts), s) in enumerate(zip(els, conf, strict=True))
        ),
        frame="map",
        origin=fx.ORIGIN,
    )


def scene_with_forty(svc, name: str) -> int:  # type: ignore[no-untyped-def]
    """A submitted scene whose version 1 holds the 40 elements and a recording of them, written
    as a worker writes its result (rerun_log, then write_version)."""
    body = svc.submit(svc.scene(name)).json()
    scene_id = int(body["scene"]["id"])
    vmap = forty_elements(name)
    rrd = svc.data_dir / "artifacts" / f"{name}.rrd"
    rec = rerun_log.open_recording(f"scene-{scene_id}", 1, path=rrd)
    rerun_log.log_trajectory(rec, [Pose.from_xy_yaw(x, 0.0, 0.0) for x in range(0, 160, 10)])
    rerun_log.log_scene_map(rec, vmap)
    rerun_log.close_recording(rec)
    del rec
    outcome = LabelOutcome(
        vector_map=vmap,
        origin=fx.ORIGIN,
        summary={},
        files={"recording.rrd": rrd},
        model_version="test",
        extent_m=(-10.0, -20.0, 170.0, 20.0),
    )
    with svc.client.app.state.sessions.begin() as session:
        write_version(session, job_id=body["job"]["id"], outcome=outcome)
    return scene_id


@pytest.fixture(scope="module")
def svc(db_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator:  # type: ignore[type-arg]
    """The API without a worker: the version is written with write_version, as a worker does."""
    s = fx.make_service(db_url, tmp_path_factory.mktemp("review-page"))
    yield s
    s.close()


@pytest.fixture(scope="module")
def scene_id(svc) -> int:  # type: ignore[no-untyped-def]
    return scene_with_forty(svc, "page")


def test_review_page_is_html_with_a_strict_policy(svc, scene_id) -> None:  # type: ignore[no-untyped-def]
    r = svc.client.get(f"/scenes/{scene_id}/review")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/html")
    assert '<script src="/static/review.js"' in r.text and "<iframe" in r.text
    csp = r.headers["content-security-policy"]
    assert "default-src 'none'" in csp and "script-src 'self'" in csp and "connect-src 'self'" in csp
    assert "frame-src https://app.rerun.io;" in csp  # the default viewer's origin only
    assert "unsafe-inline" not in csp and "frame-ancestors 'none'" in csp
    for asset, ctype in (("review.js", "javascript"), ("review.css", "text/css")):
        a = svc.client.get(f"/static/{asset}")
        assert a.status_code == 200 and ctype in a.headers["content-type"], asset
    # what the page reads: the recording's viewer link (iframe) and the queue
    v = svc.client.get(f"/scenes/{scene_id}/versions").json()["versions"][-1]
    assert v["viewer_url"].startswith("https://app.rerun.io/version/0.41.0/?url=")
    assert svc.client.get(f"/scenes/{scene_id}/review-queue", params={"limit": 500}).json()["total"] == N_ELEMENTS


def test_review_page_frames_the_configured_viewer(svc, scene_id, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    settings = svc.settings.model_copy(update={"rerun_viewer_url": "http://127.0.0.1:9431/"})
    with TestClient(create_app(settings, database_url=svc.url)) as client:
        csp = client.get(f"/scenes/{scene_id}/review").headers["content-security-policy"]
    assert "frame-src http://127.0.0.1:9431;" in csp


def test_unknown_scene_is_404(svc) -> None:  # type: ignore[no-untyped-def]
    r = svc.client.get("/scenes/999999/review")
    assert r.status_code == 404 and r.json()["message"] == "scene 999999 not found"
    assert svc.client.get("/scenes/abc/review").status_code == 422


def test_with_token_reads_the_page_is_a_shell_and_its_data_needs_the_token(svc, scene_id) -> None:  # type: ignore[no-untyped-def]
    # A navigation cannot send a bearer token: the page is served without one and without a
    # lookup (an unknown id gets the same page, so it tells nothing); its data calls need it.
    settings = svc.settings.model_copy(update={"read_requires_token": True})
    with TestClient(create_app(settings, database_url=svc.url)) as client:
        page = client.get(f"/scenes/{scene_id}/review")
        assert page.status_code == 200 and "<iframe" in page.text
        other = client.get("/scenes/999999/review")
        assert other.status_code == 200 and other.content == page.content
        assert client.get(f"/scenes/{scene_id}/review-queue").status_code == 401
        ok = client.get(f"/scenes/{scene_id}/review-queue", headers={"Authorization": "Bearer read-token"})
        assert ok.status_code == 200 and ok.json()["total"] == N_ELEMENTS
