"""The one browser test (issue 8): headless Chromium opens GET /scenes/{id}/viewer on a live API,
is redirected to the web viewer that `autolabel serve` runs (rerun_hub.start_hub), which fetches
the served recording cross-origin; the screenshot must not be blank and must show the accepted
divider in its review colour. The image is kept under pytest's tmp dir (path printed)."""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from autolabel.rerun_hub import start_hub
from tests.review.cdp import Browser, chromium_path
from tests.review.live import free_port, live_api, png_rgb

fx = sys.modules["autolabel_service_fixtures"]

ACCEPTED_RGB = np.array([40, 220, 90])  # rerun_log.REVIEW_COLORS["accepted"]


@pytest.mark.slow
def test_web_viewer_shows_the_reviewed_recording(service, tmp_path) -> None:  # type: ignore[no-untyped-def]
    binary = chromium_path()
    if binary is None:
        pytest.skip(
            "Debian chromium is not installed (.ci/run installs it: apt-get install chromium)"
        )
    body = service.submit(service.scene("browser")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    scene_id = body["scene"]["id"]
    els = service.client.get(f"/scenes/{scene_id}/map", params={"class": "divider"}).json()[
        "elements"
    ]
    for e in els:
        r = service.client.post(
            f"/elements/{e['id']}/review", json={"decision": "accept"}, headers=fx.REVIEW
        )
        assert r.status_code == 201

    hub = start_hub(port=free_port(), web_port=free_port(), log_path=tmp_path / "rerun.log")
    assert hub.viewer_url is not None
    web_port = hub.viewer_url.rstrip("/").rsplit(":", 1)[1]
    settings = service.settings.model_copy(
        update={
            "rerun_viewer_url": hub.viewer_url,
            "cors_origins": [f"http://127.0.0.1:{web_port}"],
            "rerun_grpc_url": hub.grpc_url,
        }
    )
    browser = None
    try:
        with live_api(settings, service.url) as api:
            browser = Browser(binary=binary, log=tmp_path / "chromium.log")
            browser.navigate(f"{api}/scenes/{scene_id}/viewer")
            shot = tmp_path / "viewer.png"
            # The viewer loads its wasm, then the recording: poll until the accepted divider shows
            # (REFERENCE.md: ~25 s with SwiftShader), give up after 90 s.
            t0 = time.monotonic()
            green = 0
            img = None
            while time.monotonic() - t0 < 90:
                time.sleep(5)
                png = browser.screenshot_png()
                shot.write_bytes(png)
                img = png_rgb(png)
                green = int((np.abs(img - ACCEPTED_RGB).max(axis=2) < 40).sum())
                if green > 200:
                    break
            print(
                f"\nweb viewer screenshot: {shot} ({time.monotonic() - t0:.0f} s, {green} accepted-colour px)"
            )
            assert img is not None
            assert browser.location().startswith(hub.viewer_url), browser.location()
            assert float(img.std()) > 10.0, "blank screenshot"
            assert len(np.unique(img.reshape(-1, 3) // 16, axis=0)) > 50, (
                "too few colours: not rendered"
            )
            assert green > 200, (
                f"the accepted divider ({ACCEPTED_RGB.tolist()}) is not on screen: {shot}"
            )
    finally:
        if browser is not None:
            browser.close()
        hub.stop()
