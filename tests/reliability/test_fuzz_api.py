"""Schemathesis against the app's own OpenAPI document (issue 40 item 8): `st run --checks all`
(status codes, content types, response headers and schemas, schema-valid data accepted and
invalid data rejected, unsupported methods with their `Allow`, missing headers, ignored auth,
use after free, resource availability...) in all four phases (examples, coverage, fuzzing,
stateful), with an admin token, over a real HTTP server on the module's database with a worker
and one labeled scene. Zero failures of any check.

Bounded for CI: AUTOLABEL_FUZZ_EXAMPLES cases per operation and phase (default 10), a fixed
seed (AUTOLABEL_FUZZ_SEED, default 40), and the run killed past AUTOLABEL_FUZZ_SECONDS (default 240 s; `st --max-time` would
instead repeat fuzzing until the time is spent). The bigger run by hand is
`AUTOLABEL_FUZZ_EXAMPLES=100 AUTOLABEL_FUZZ_SECONDS=1800 .venv/bin/python -m pytest -q -s
tests/reliability/test_fuzz_api.py` (docs/RELIABILITY.md, "API and data faults", has its
figures). schemathesis.toml beside this file says where a schema cannot tell valid input.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

# In the dev extra of pyproject.toml: skip, with the reason, where it is not installed.
pytest.importorskip("schemathesis", reason="pip install -e .[dev] (schemathesis)")
import uvicorn  # noqa: E402

from server.app import create_app  # noqa: E402

fx = sys.modules["autolabel_service_fixtures"]
EXAMPLES = int(os.environ.get("AUTOLABEL_FUZZ_EXAMPLES", "10"))
SECONDS = int(os.environ.get("AUTOLABEL_FUZZ_SECONDS", "240"))
SEED = int(os.environ.get("AUTOLABEL_FUZZ_SEED", "40"))
CONFIG = Path(__file__).with_name("schemathesis.toml")


@pytest.fixture(scope="module")
def base_url(service):  # type: ignore[no-untyped-def]
    """The module's app behind real uvicorn on a loopback port (schemathesis speaks HTTP), with
    one labeled scene so fuzzed ids also hit real rows."""
    body = service.submit(service.scene("fuzz")).json()
    assert service.wait_job(body["job"]["id"])["status"] == "succeeded"
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    app = create_app(service.settings, database_url=service.url)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(30)


@pytest.mark.slow
def test_schemathesis_all_checks_pass_with_a_token(base_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    report = tmp_path / "report.json"
    cmd = [
        sys.executable, "-m", "schemathesis.cli", "--config-file", str(CONFIG),
        "run", f"{base_url}/openapi.json",
        "--checks", "all",
        "-H", "Authorization: Bearer adm-token",
        "--max-examples", str(EXAMPLES),
        "--seed", str(SEED),
        "--workers", "1",
        "--no-shrink",
        "--report", "json", "--report-json-path", str(report),
    ]  # fmt: skip
    # cwd: schemathesis keeps a cache directory where it runs (not in the checkout)
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=SECONDS, cwd=tmp_path)
    assert report.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    result = json.loads(report.read_text())
    failures = Counter(f.get("title") or f.get("code") or "?" for f in result["failures"])
    cases = result["test_cases"]
    phases = ", ".join(f"{k}: {v['status']}" for k, v in result["phases"].items())
    print(
        f"\nschemathesis {result['schemathesis_version']}: {cases['generated']} cases,"
        f" {result['operations']['tested']} operations, {result['running_time']:.0f} s,"
        f" phases {{{phases}}},"
        f" failures {dict(failures) or 0}, errors {len(result['errors'])}"
    )
    assert result["operations"]["tested"] == result["operations"]["total"] >= 15
    assert cases["generated"] >= 15 * min(EXAMPLES, 10)  # operations with little to vary give fewer
    assert not result["failures"] and not result["errors"], run.stdout[-6000:]
    assert run.returncode == 0, run.stdout[-6000:]
