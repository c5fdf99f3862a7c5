"""`autolabel serve` (embedded PostgreSQL + migrations + API + workers) with `autolabel submit
--wait` as the client; Ctrl-C (SIGINT) stops everything cleanly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import psutil
import pytest

from autolabel.service_process import free_port

fx = sys.modules["autolabel_service_fixtures"]


# The console script users run (python -m autolabel.cli would load a second copy of cli.py).
AUTOLABEL = str(Path(sys.executable).parent / "autolabel")


@pytest.mark.slow
def test_serve_submit_wait_and_ctrl_c(tmp_path) -> None:  # type: ignore[no-untyped-def]
    port = free_port()
    data = tmp_path / "data"
    env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOLABEL_")}
    serve = subprocess.Popen(
        [
            AUTOLABEL,
            "serve",
            "--data-dir",
            str(data),
            "--port",
            str(port),
            "--workers",
            "1",
            "--oracle",
            "--token",
            "tok=submit,review",
        ],
        env=env,
        cwd=fx.REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert serve.poll() is None, serve.stdout.read().decode() if serve.stdout else ""
            assert time.monotonic() < deadline, "serve did not come up"
            time.sleep(0.3)
        children = psutil.Process(serve.pid).children(recursive=True)
        log = fx.write_scene(tmp_path / "cli.mcap")
        out = tmp_path / "out.geojson"
        sub = subprocess.run(
            [
                AUTOLABEL,
                "submit",
                str(log),
                "--server",
                f"http://127.0.0.1:{port}",
                "--token",
                "tok",
                "--wait",
                "--timeout",
                "120",
                "--out",
                str(out),
            ],
            env=env,
            cwd=fx.REPO,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert sub.returncode == 0, sub.stderr
        assert "succeeded; GeoJSON: " in sub.stdout and "/map.geojson" in sub.stdout
        fc = json.loads(out.read_text())
        assert len(fc["features"]) == 5
        refused = subprocess.run(
            [
                AUTOLABEL,
                "submit",
                str(log),
                "--server",
                f"http://127.0.0.1:{port}",
                "--token",
                "wrong",
            ],
            env=env,
            cwd=fx.REPO,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert refused.returncode == 2 and "401" in refused.stderr
    finally:
        serve.send_signal(signal.SIGINT)
        try:
            rc = serve.wait(60)
        except subprocess.TimeoutExpired:
            serve.kill()
            raise
    assert rc == 0
    gone = psutil.wait_procs(children, timeout=10)[1]
    assert not gone, f"left running after Ctrl-C: {[p.pid for p in gone]}"
    assert not (data / "pg" / "postmaster.pid").exists()
