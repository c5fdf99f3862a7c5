"""Faults (issue 9 item 3), injected for real: PostgreSQL restarted under a running worker, a
full and a read-only artifact directory (tiny tmpfs mounts), a job that keeps failing until its
retry budget is spent, and the API process SIGKILLed in the middle of an upload."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import psycopg
import pytest

from server.db.embedded import EmbeddedPostgres, ensure_database
from server.db.migrate import upgrade

fx = sys.modules["autolabel_service_fixtures"]
AUTOLABEL = str(Path(sys.executable).parent / "autolabel")


@pytest.mark.slow
def test_database_restart_while_a_worker_runs(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # Our own server: the session's shared one must not go down under other tests.
    root = Path(tempfile.mkdtemp(prefix="autolabel-restart-pg-"))
    root.chmod(0o755)
    pg = EmbeddedPostgres(pgdata=root / "pg").start()
    svc = None
    try:
        url = ensure_database(pg.url, "restart")
        upgrade(url)
        svc = fx.make_service(url, tmp_path, slow_down_s=0.2)
        svc.start_worker("survivor")
        first = svc.submit(svc.scene("before"))
        assert svc.wait_job(first.json()["job"]["id"])["status"] == "succeeded"

        running = svc.submit(svc.scene("during", seconds=3.0))
        job_id = running.json()["job"]["id"]
        svc.wait_job(job_id, until=("running", "succeeded", "failed"))
        pg.stop()  # mid-job: progress writes and the queue's connections now fail
        time.sleep(1.5)
        pg = EmbeddedPostgres(pgdata=root / "pg").start()
        done = svc.wait_job(job_id, timeout_s=180)
        assert done["status"] == "succeeded", done
        assert svc.sql("SELECT count(*) FROM label_versions WHERE job_id = %s", job_id) == [(1,)]

        # the same worker, still alive, takes new work
        after = svc.submit(svc.scene("after"))
        assert svc.wait_job(after.json()["job"]["id"])["status"] == "succeeded"
        assert svc.workers[0].thread.is_alive()
        rows = svc.sql("SELECT status, count(*) FROM jobs GROUP BY status")
        assert rows == [("succeeded", 3)], rows
        assert svc.sql("SELECT count(*), count(DISTINCT job_id) FROM label_versions") == [(3, 3)]
    finally:
        if svc is not None:
            svc.close()
        pg.stop()
        subprocess.run(["rm", "-rf", str(root)], check=False)


@contextlib.contextmanager
def _tmpfs(path: Path, *options: str) -> Iterator[Path]:
    path.mkdir(parents=True, exist_ok=True)
    opts = ",".join(("size=96k", *options))
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {r.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("options", "needle"), [((), "No space left"), (("ro",), "Read-only file system")]
)
def test_full_or_read_only_artifacts_fail_after_the_retry_budget(
    db_url, tmp_path, options, needle
) -> None:  # type: ignore[no-untyped-def]
    with _tmpfs(tmp_path / "data" / "artifacts", *options) as artifacts:
        if not options:  # fill it up, as a busy disk would be
            with open(artifacts / "ballast", "wb") as f, contextlib.suppress(OSError):
                f.write(b"\0" * (200 * 1024))
        svc = fx.make_service(db_url, tmp_path / "data", job_max_attempts=3, retry_wait_s=0)
        try:
            svc.start_worker()
            r = svc.submit(svc.scene("nospace"))
            assert r.status_code == 202
            job = svc.wait_job(r.json()["job"]["id"], timeout_s=240)
            assert job["status"] == "failed" and needle in job["error"], job
            # A disk fault is transient (space may come back): retried to the budget, then failed.
            # (Rerun's writer wraps ENOSPC in a RuntimeError "(os error 28)": classified alike.)
            attempts = 3
            assert job["error_kind"] == "transient" and job["attempts"] == attempts, job
            scene_id = r.json()["scene"]["id"]
            assert svc.sql("SELECT count(*) FROM label_versions WHERE scene_id = %s", scene_id) == [
                (0,)
            ]
            # The queue's own row is finished by the worker just after our job row (the last
            # attempt's failure is recorded first): give it a moment on a loaded machine.
            deadline = time.monotonic() + 30
            while True:
                q = svc.sql(
                    "SELECT status, attempts FROM procrastinate_jobs WHERE id = (SELECT queue_job_id FROM jobs WHERE id = %s)",
                    job["id"],
                )
                if q == [("failed", attempts)] or time.monotonic() > deadline:
                    break
                time.sleep(0.2)
            assert q == [("failed", attempts)], q
            left = [p.name for p in artifacts.rglob("*") if p.is_file() and p.name != "ballast"]
            assert left == [], f"half-written artifacts: {left}"
            assert svc.client.get("/healthz").status_code == 200
        finally:
            svc.close()


def _sql(url: str, query: str) -> list[tuple]:
    with psycopg.connect(url) as conn:
        return conn.execute(query).fetchall()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(db_url: str, data: Path, port: int, **env_extra: str) -> subprocess.Popen[bytes]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOLABEL_")}
    env.update(AUTOLABEL_DATABASE_URL=db_url, AUTOLABEL_TOKENS=json.dumps(fx.TOKENS), **env_extra)
    return subprocess.Popen(
        [AUTOLABEL, "serve", "--data-dir", str(data), "--port", str(port), "--workers", "0"],
        env=env,
        cwd=fx.REPO,
        stdout=subprocess.DEVNULL,
        stderr=open(data.parent / f"serve-{port}.log", "ab"),  # noqa: SIM115
    )


def _wait_up(port: int, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        assert proc.poll() is None, "serve exited"
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                return
        time.sleep(0.2)
    raise AssertionError("serve did not come up")


@pytest.mark.slow
def test_server_killed_during_an_upload_leaves_nothing(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    data = tmp_path / "data"
    data.mkdir()
    log = fx.write_scene(tmp_path / "big.mcap", seconds=3.0, points=20_000)
    body = log.read_bytes()
    uploads = data / "uploads"
    counts = "SELECT (SELECT count(*) FROM scenes), (SELECT count(*) FROM jobs), (SELECT count(*) FROM procrastinate_jobs WHERE task_name = 'label_scene')"
    before = _sql(db_url, counts)
    port = _free_port()
    serve = _serve(db_url, data, port)
    try:
        _wait_up(port, serve)
        sock = socket.create_connection(("127.0.0.1", port))
        head = (
            f"POST /scenes?name=partial HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer sub-token\r\n"
            f"Content-Type: application/octet-stream\r\nContent-Length: {len(body)}\r\n\r\n"
        ).encode()
        sock.sendall(head + body[: len(body) // 2])
        deadline = time.monotonic() + 20
        while not any(
            p.name.startswith(".incoming-") and p.stat().st_size > 0 for p in uploads.glob(".*")
        ):
            assert time.monotonic() < deadline, "the partial upload never reached the disk"
            time.sleep(0.05)
        serve.send_signal(signal.SIGKILL)  # mid-upload: no handler, no cleanup runs
        serve.wait(10)
        sock.close()
        partial = [p for p in uploads.iterdir() if p.name.startswith(".incoming-")]
        assert len(partial) == 1 and 0 < partial[0].stat().st_size < len(body)
        assert _sql(db_url, counts) == before

        serve = _serve(db_url, data, port)
        _wait_up(port, serve)
        # removed at startup: its process is gone
        assert not any(p.name.startswith(".incoming-") for p in uploads.iterdir())
        r = httpx.post(
            f"http://127.0.0.1:{port}/scenes",
            content=body,
            params={"name": "whole"},
            timeout=60,
            headers={**fx.SUBMIT, "content-type": "application/octet-stream"},
        )
        assert r.status_code == 202, r.text
        # the dead upload's file is gone, the new one is stored whole under its hash
        names = sorted(p.name for p in uploads.iterdir())
        assert not any(n.startswith(".incoming-") for n in names), names
        assert len(names) == 1 and names[0].endswith(".mcap")
        assert (uploads / names[0]).read_bytes() == body
        scenes = _sql(db_url, "SELECT name FROM scenes WHERE name IN ('partial', 'whole')")
        assert scenes == [("whole",)]
    finally:
        if serve.poll() is None:
            serve.send_signal(signal.SIGINT)
            try:
                serve.wait(20)
            except subprocess.TimeoutExpired:
                serve.kill()
                serve.wait(10)


@pytest.mark.slow
def test_oversized_upload_is_refused_while_streaming(db_url, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """A chunked upload (no Content-Length to judge by) over the limit gets its 413 while the
    client is still sending: the server stops reading, it does not swallow the whole body."""
    import select

    data = tmp_path / "data"
    data.mkdir()
    port = _free_port()
    limit = 200_000
    scenes_before = _sql(db_url, "SELECT count(*) FROM scenes")
    serve = _serve(db_url, data, port, AUTOLABEL_MAX_UPLOAD_BYTES=str(limit))
    total = 50_000_000
    try:
        _wait_up(port, serve)
        sock = socket.create_connection(("127.0.0.1", port))
        sock.sendall(
            b"POST /scenes HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer sub-token\r\n"
            b"Content-Type: application/octet-stream\r\nTransfer-Encoding: chunked\r\n\r\n"
        )
        chunk = b"\0" * 65536
        frame = b"%x\r\n" % len(chunk) + chunk + b"\r\n"
        sent = 0
        answered = False
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            while sent < total:
                if select.select([sock], [], [], 0)[0]:
                    answered = True
                    break
                sock.sendall(frame)
                sent += len(chunk)
        sock.settimeout(30)
        head = b""
        while b"\r\n\r\n" not in head or not head.rstrip().endswith(b"}"):
            part = sock.recv(4096)
            if not part:
                break
            head += part
        sock.close()
        assert head.startswith(b"HTTP/1.1 413"), head[:200]
        assert b"too_large" in head
        print(
            f"\n413 after {sent / 1e6:.2f} MB of a {total / 1e6:.0f} MB body (limit {limit / 1e6:.1f} MB)"
        )
        assert answered or sent < total
        assert sent < 20 * limit + 4 * 1024 * 1024, sent  # socket buffers, not the whole body
        assert not [p for p in (data / "uploads").iterdir()], "a partial file was left"
        assert _sql(db_url, "SELECT count(*) FROM scenes") == scenes_before
    finally:
        serve.send_signal(signal.SIGINT)
        try:
            serve.wait(20)
        except subprocess.TimeoutExpired:
            serve.kill()
            serve.wait(10)
