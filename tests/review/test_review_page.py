"""The review page (GET /scenes/{id}/review, issue 39 part 4): the route's answers and auth, and
a reviewer clearing a 40-element scene's queue with the keys alone in headless Chromium, beside
the Rerun web viewer that `autolabel serve` runs (rerun_hub.start_hub)."""

from __future__ import annotations

import hashlib
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from autolabel import rerun_log
from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.rerun_hub import start_hub
from server.app import create_app
from tests.review.cdp import Browser, chromium_path
from tests.review.live import free_port, live_api, png_rgb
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
            MapElement(
                c,
                pts,
                score=float(s),
                element_id=f"{prefix}/{i}",
                attrs={"review_state": "pending"},
            )
            for i, ((c, pts), s) in enumerate(zip(els, conf, strict=True))
        ),
        frame="map",
        origin=fx.ORIGIN,
    )


def scene_with_forty(svc, name: str, *, recording: bool = True) -> int:  # type: ignore[no-untyped-def]
    """A submitted scene whose version 1 holds the 40 elements and (by default) a recording of
    them, written as a worker writes its result (rerun_log, then write_version)."""
    body = svc.submit(svc.scene(name)).json()
    scene_id = int(body["scene"]["id"])
    vmap = forty_elements(name)
    files = {}
    if recording:
        files["recording.rrd"] = rrd = svc.data_dir / "artifacts" / f"{name}.rrd"
        rec = rerun_log.open_recording(f"scene-{scene_id}", 1, path=rrd)
        rerun_log.log_trajectory(rec, [Pose.from_xy_yaw(x, 0.0, 0.0) for x in range(0, 160, 10)])
        rerun_log.log_scene_map(rec, vmap)
        rerun_log.close_recording(rec)
        del rec
    outcome = LabelOutcome(
        vector_map=vmap,
        origin=fx.ORIGIN,
        summary={},
        files=files,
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
    assert (
        "default-src 'none'" in csp and "script-src 'self'" in csp and "connect-src 'self'" in csp
    )
    assert "frame-src https://app.rerun.io;" in csp  # the default viewer's origin only
    assert "unsafe-inline" not in csp and "frame-ancestors 'none'" in csp
    for asset, ctype in (("review.js", "javascript"), ("review.css", "text/css")):
        a = svc.client.get(f"/static/{asset}")
        assert a.status_code == 200 and ctype in a.headers["content-type"], asset
    # what the page reads: the recording's viewer link (iframe) and the queue
    v = svc.client.get(f"/scenes/{scene_id}/versions").json()["versions"][-1]
    assert v["viewer_url"].startswith("https://app.rerun.io/version/0.41.0/?url=")
    assert (
        svc.client.get(f"/scenes/{scene_id}/review-queue", params={"limit": 500}).json()["total"]
        == N_ELEMENTS
    )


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
        ok = client.get(
            f"/scenes/{scene_id}/review-queue", headers={"Authorization": "Bearer read-token"}
        )
        assert ok.status_code == 200 and ok.json()["total"] == N_ELEMENTS


def _wait(browser: Browser, expression: str, *, timeout_s: float = 30.0) -> object:
    """Poll a page expression until it is truthy (false while the page is still loading)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = browser.evaluate(
            f"(() => {{ try {{ return {expression}; }} catch (e) {{ return false; }} }})()"
        )
        if value:
            return value
        if time.monotonic() > deadline:
            state = browser.evaluate(
                "JSON.stringify({...document.body.dataset, status: document.getElementById('status').textContent})"
            )
            raise AssertionError(f"page never had {expression} within {timeout_s:.0f} s: {state}")
        time.sleep(0.05)


# Which key a reviewer presses for the element at a given step: every 7th element is skipped
# once (n) and decided when it comes back; the rest accepted, every third rejected.
def _key_for(step: int, element_id: int, skipped: set[int]) -> str:
    if step % 7 == 3 and element_id not in skipped:
        return "n"
    return "r" if element_id % 3 == 0 else "a"


@pytest.mark.slow
def test_a_reviewer_clears_a_40_element_queue_with_the_keys(svc, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    binary = chromium_path()
    if binary is None:
        pytest.skip(
            "Debian chromium is not installed (.ci/run installs it: apt-get install chromium)"
        )
    scene = scene_with_forty(svc, "keys")
    hub = start_hub(port=free_port(), web_port=free_port(), log_path=tmp_path / "rerun.log")
    assert hub.viewer_url is not None
    viewer_origin = hub.viewer_url.rstrip("/")
    settings = svc.settings.model_copy(
        update={"rerun_viewer_url": hub.viewer_url, "cors_origins": [viewer_origin]}
    )
    browser = None
    t_start = time.monotonic()
    try:
        with live_api(settings, svc.url) as api:
            browser = Browser(binary=binary, width=1400, height=900, log=tmp_path / "chromium.log")
            browser.navigate(f"{api}/scenes/{scene}/review")
            # the page asks for the token once, with the focus in its field
            _wait(
                browser,
                "document.body.dataset.token === 'missing' && document.activeElement.id === 'token'",
            )
            # a token without the review scope: the decision is refused, nothing is written,
            # and the page asks again
            _enter_token(browser, "read-token")
            _wait(
                browser,
                f"document.body.dataset.state === 'ready' && document.body.dataset.total === '{N_ELEMENTS}'",
            )
            refused = int(browser.evaluate("document.body.dataset.current"))
            browser.press("a")
            _wait(
                browser,
                "document.body.dataset.token === 'missing' && document.activeElement.id === 'token'",
            )
            assert "lacks the 'review' scope" in browser.evaluate(
                "document.getElementById('token-error').textContent"
            )
            assert svc.client.get(f"/elements/{refused}/history").json()["reviews"] == []
            _enter_token(browser, "rev-token")
            _wait(
                browser,
                "document.body.dataset.token === 'set' && document.body.dataset.state === 'ready'",
            )
            assert (
                browser.evaluate("sessionStorage.getItem('autolabel.review.token')") == "rev-token"
            )
            assert "rev-token" not in browser.location()
            assert browser.evaluate("document.getElementById('viewer').src").startswith(
                hub.viewer_url
            )
            first = int(browser.evaluate("document.body.dataset.current"))
            assert browser.evaluate(
                "document.querySelector('#queue li.current').dataset.element"
            ) == str(first)

            decided: dict[int, str] = {}
            skipped: set[int] = set()
            page_ms: list[int] = []
            t_keys = time.monotonic()
            for step in range(3 * N_ELEMENTS):
                if browser.evaluate("document.body.dataset.state") == "done":
                    break
                current = int(browser.evaluate("document.body.dataset.current"))
                assert current not in decided, f"element {current} came back after its decision"
                key = _key_for(step, current, skipped)
                n_before = len(decided)
                # the viewer takes the focus when it reloads (after a pause in the decisions,
                # which a loaded machine makes between any two keys); the page takes it back
                # (review.js), and a key pressed in between would go to the viewer, as a
                # reviewer's would: press once the page has it again
                _wait(browser, "document.activeElement !== document.getElementById('viewer')")
                browser.press(key)
                if key == "n":
                    skipped.add(current)
                    _wait(browser, f"document.body.dataset.current !== '{current}'")
                    # a skipped element stays pending, with no history
                    hist = svc.client.get(f"/elements/{current}/history").json()
                    assert hist["reviews"] == [] and hist["element"]["review_status"] == "pending"
                else:
                    decided[current] = {"a": "accept", "r": "reject"}[key]
                    done = f"document.body.dataset.decided === '{n_before + 1}' && document.body.dataset.decisionMs && document.body.dataset.state !== 'busy'"
                    for _ in range(2):  # a key the reloading viewer took: pressed again
                        try:
                            _wait(browser, done, timeout_s=10)
                            break
                        except AssertionError:
                            unchanged = f"document.body.dataset.decided === '{n_before}' && document.body.dataset.current === '{current}' && document.body.dataset.state === 'ready'"
                            if not browser.evaluate(unchanged):
                                raise
                            _wait(
                                browser,
                                "document.activeElement !== document.getElementById('viewer')",
                            )
                            browser.press(key)
                    else:
                        _wait(browser, done)
                    page_ms.append(int(browser.evaluate("document.body.dataset.decisionMs")))
                    browser.evaluate("delete document.body.dataset.decisionMs")
                    if len(decided) == N_ELEMENTS // 2:  # to look at: the list mid-review
                        (tmp_path / "review-midway.png").write_bytes(browser.screenshot_png())
            keys_s = time.monotonic() - t_keys
            assert browser.evaluate("document.body.dataset.state") == "done"
            assert len(decided) == N_ELEMENTS and len(skipped) >= 5, (len(decided), len(skipped))
            assert "Queue cleared" in browser.evaluate(
                "document.getElementById('current').textContent"
            )

            # through the API: the queue is empty, and each element has one decision by the reviewer
            assert svc.client.get(f"/scenes/{scene}/review-queue").json()["total"] == 0
            els = svc.client.get(f"/scenes/{scene}/map").json()["elements"]
            assert {e["id"] for e in els} == set(decided)
            for e in els:
                reviews = svc.client.get(f"/elements/{e['id']}/history").json()["reviews"]
                assert [(r["decision"], r["reviewer"]) for r in reviews] == [
                    (decided[e["id"]], REVIEWER)
                ]
                assert (
                    e["review_status"]
                    == {"accept": "accepted", "reject": "rejected"}[decided[e["id"]]]
                )

            # the viewer reloads the reviewed recording after the last decision: the accepted
            # elements' green must show inside the viewer's frame
            _wait(browser, "Number(document.body.dataset.viewerLoads) >= 2", timeout_s=15)
            x, y, w, h = (
                int(v)
                for v in browser.evaluate(
                    "(() => { const r = document.getElementById('viewer').getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()"
                )
            )
            assert w > 600 and h > 600, (w, h)
            shot = tmp_path / "review.png"
            t0 = time.monotonic()
            green = 0
            while time.monotonic() - t0 < 90:
                time.sleep(3)
                png = browser.screenshot_png()
                shot.write_bytes(png)
                area = png_rgb(png)[y : y + h, x : x + w]
                green = int((np.abs(area - ACCEPTED_RGB).max(axis=2) < 40).sum())
                if green > 200:
                    break
            print(
                f"\nreview page screenshot: {shot}; {N_ELEMENTS} decisions ({len(skipped)} skips) "
                f"with keys in {keys_s:.1f} s (page: key to refreshed queue median "
                f"{int(np.median(page_ms))} ms, max {max(page_ms)} ms); {green} accepted-colour px in the viewer "
                f"{time.monotonic() - t0:.0f} s later; test {time.monotonic() - t_start:.0f} s"
            )
            assert float(area.std()) > 10.0, f"blank viewer: {shot}"
            assert green > 200, f"the accepted elements are not on screen in the viewer: {shot}"
    finally:
        if browser is not None:
            browser.close()
        hub.stop()


@pytest.mark.slow
def test_with_token_reads_the_page_reads_with_the_token(svc, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    binary = chromium_path()
    if binary is None:
        pytest.skip(
            "Debian chromium is not installed (.ci/run installs it: apt-get install chromium)"
        )
    scene = scene_with_forty(svc, "closed", recording=False)
    settings = svc.settings.model_copy(
        # nothing listens there: the page must not frame a viewer for a version without a recording
        update={"read_requires_token": True, "rerun_viewer_url": f"http://127.0.0.1:{free_port()}/"}
    )
    browser = None
    try:
        with live_api(settings, svc.url) as api:
            browser = Browser(binary=binary, log=tmp_path / "chromium.log")
            browser.navigate(f"{api}/scenes/{scene}/review")
            _wait(
                browser,
                "document.getElementById('token-error').textContent.includes('Reads need a token')",
            )
            assert browser.evaluate("document.body.dataset.total") is None  # nothing was read
            _enter_token(browser, "rev-token")
            _wait(
                browser,
                f"document.body.dataset.state === 'ready' && document.body.dataset.total === '{N_ELEMENTS}'",
            )
            assert browser.evaluate("document.getElementById('viewer').hidden") is True
            assert "has no Rerun recording" in browser.evaluate(
                "document.getElementById('viewer-empty').textContent"
            )
            current = int(browser.evaluate("document.body.dataset.current"))
            browser.press("r")
            _wait(
                browser,
                f"document.body.dataset.decided === '1' && document.body.dataset.total === '{N_ELEMENTS - 1}'",
            )
            reviews = svc.client.get(f"/elements/{current}/history").json()["reviews"]
            assert [(r["decision"], r["reviewer"]) for r in reviews] == [("reject", REVIEWER)]
            (tmp_path / "review-no-recording.png").write_bytes(browser.screenshot_png())
    finally:
        if browser is not None:
            browser.close()


def _enter_token(browser: Browser, token: str, *, tries: int = 3) -> None:
    """Type the token into the page's field and submit it, as a reviewer does: the viewer takes
    the focus when it loads (the page takes it back, review.js), so keys typed in between go to
    the viewer; a reviewer sees the field short of the token and types it again."""
    for _ in range(tries):
        _wait(browser, "document.activeElement.id === 'token'")
        browser.evaluate("document.getElementById('token').value = ''")
        browser.type_text(token)
        if browser.evaluate("document.getElementById('token').value") != token:
            continue
        browser.press("Enter")
        try:
            _wait(browser, "document.getElementById('token-form').hidden", timeout_s=10)
            return
        except AssertionError:
            continue  # the Enter went to the viewer: the form is still open
    raise AssertionError(f"the token form never took {token!r} in {tries} tries")
