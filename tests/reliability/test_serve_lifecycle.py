"""`autolabel serve` as production treats it, in a subprocess on free ports with its embedded
PostgreSQL: idle it is quiet; a cancel and a bad input log no traceback; the live hub stays off
when reads need a token; SIGTERM leaves no process; SIGKILL takes its workers with it and a
restart stops what the killed one left; the only worker killed mid-job is restarted and its job
finishes. Figures print with `pytest -s` (docs/RELIABILITY.md)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import psutil
import pytest

from autolabel.service_process import free_port

fx = sys.modules["autolabel_service_fixtures"]

TOKEN = "life-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@dataclass
class Served:
    proc: subprocess.Popen[bytes]
    port: int
    data: Path
    log: Path

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def lines(self) -> list[str]:
        return [ln for ln in self.text().splitlines() if ln.strip()]

    def health(self) -> dict[str, str]:
        return dict(httpx.get(f"{self.base}/healthz", timeout=5).json())

    def workers(self) -> list[psutil.Process]:
        return [
            p
            for p in psutil.Process(self.proc.pid).children(recursive=True)
            if "worker" in p.cmdline()
        ]


def start(data: Path, *args: str, env: dict[str, str] | None = None, name: str = "serve") -> Served:
    port = free_port()
    log = data.parent / f"{name}-{port}.log"
    base_env = {k: v for k, v in os.environ.items() if not k.startswith("AUTOLABEL_")}
    base_env.update(PYTHONUNBUFFERED="1", **(env or {}))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "autolabel.cli",
            "serve",
            "--data-dir",
            str(data),
            "--port",
            str(port),
            f"--token={TOKEN}=submit,review",
            *args,
        ],
        env=base_env,
        cwd=fx.REPO,
        stdout=subprocess.DEVNULL,
        stderr=open(log, "wb"),  # noqa: SIM115
    )
    return Served(proc, port, data, log)


def wait_workers(s: Served, n: int, timeout_s: float = 180.0) -> dict[str, str]:
    """Until /healthz answers and n workers heartbeat."""
    deadline = time.monotonic() + timeout_s
    while True:
        assert s.proc.poll() is None, f"serve exited {s.proc.returncode}:\n{s.text()}"
        try:
            h = s.health()
            if h["workers"] == f"{n}/{n}":
                return h
        except httpx.HTTPError:
            pass
        assert time.monotonic() < deadline, f"not up with {n} workers:\n{s.text()}"
        time.sleep(0.3)


def postgres_of(pgdata: Path) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["name", "cmdline", "status"]):
        cmd = p.info["cmdline"] or []
        if (
            p.info["status"] != psutil.STATUS_ZOMBIE
            and "postgres" in (p.info["name"] or "")
            and str(pgdata) in cmd
        ):
            out.append(p)
    return out


def kill_all(s: Served) -> None:
    """Test cleanup whatever happened: the serve, its children, its PostgreSQL."""
    procs = []
    if s.proc.poll() is None:
        procs += psutil.Process(s.proc.pid).children(recursive=True)
        s.proc.kill()
        s.proc.wait(30)
    for p in procs + postgres_of(s.data / "pg"):
        with contextlib.suppress(psutil.Error):
            p.kill()


def submit(s: Served, path: Path) -> dict:  # type: ignore[type-arg]
    with open(path, "rb") as f:
        r = httpx.post(
            f"{s.base}/scenes",
            files={"file": (path.name, f, "application/octet-stream")},
            headers=AUTH,
            timeout=60,
        )
    assert r.status_code == 202, r.text
    return dict(r.json())


def job(s: Served, job_id: int) -> dict:  # type: ignore[type-arg]
    return dict(httpx.get(f"{s.base}/jobs/{job_id}", headers=AUTH, timeout=10).json())


def wait_job(s: Served, job_id: int, until: tuple[str, ...], timeout_s: float = 180) -> dict:  # type: ignore[type-arg]
    deadline = time.monotonic() + timeout_s
    while (j := job(s, job_id))["status"] not in until:
        assert time.monotonic() < deadline, f"job {job_id} still {j}:\n{s.text()}"
        time.sleep(0.2)
    return j


def wait_progress(s: Served, job_id: int, timeout_s: float = 180) -> dict:  # type: ignore[type-arg]
    deadline = time.monotonic() + timeout_s
    while not ((j := job(s, job_id))["status"] == "running" and j["progress"] > 0):
        assert j["status"] in ("queued", "running"), j
        assert time.monotonic() < deadline, f"no progress: {j}"
        time.sleep(0.1)
    return j


# ---------------------------------------------------------------- one service, reads need a token


@pytest.fixture(scope="module")
def guarded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    root = tmp_path_factory.mktemp("guarded")
    root.chmod(0o755)  # the embedded PostgreSQL runs as its own user when we are root
    s = start(
        root / "data",
        "--workers",
        "2",
        "--oracle",
        "--rerun-port",
        str(free_port()),
        "--rerun-web-port",
        str(free_port()),
        env={"AUTOLABEL_READ_REQUIRES_TOKEN": "true", "AUTOLABEL_SLOW_DOWN_S": "0.3"},
        name="guarded",
    )
    try:
        wait_workers(s, 2)
        yield s
    finally:
        kill_all(s)


@pytest.mark.slow
def test_idle_console_is_quiet(guarded: Served) -> None:
    started = guarded.lines()
    time.sleep(20)
    idle = guarded.lines()[len(started) :]
    print(f"\nstartup: {len(started)} lines; idle 20 s: {len(idle)} lines")
    print("\n".join(started))
    assert len(started) <= 10, started
    assert len(idle) <= 1, idle  # before: 3 INFO lines every 5 s


@pytest.mark.slow
def test_no_live_hub_when_reads_need_a_token(guarded: Served) -> None:
    assert "live Rerun hub off: reads need a token" in guarded.text()
    children = psutil.Process(guarded.proc.pid).children(recursive=True)
    assert not [p for p in children if p.name() == "rerun"]
    cmd = guarded.proc.args
    assert isinstance(cmd, list)
    hub_port = int(cmd[cmd.index("--rerun-port") + 1])
    with socket.socket() as sock, pytest.raises(ConnectionRefusedError):
        sock.connect(("127.0.0.1", hub_port))


@pytest.mark.slow
def test_a_cancel_and_a_bad_input_log_their_outcome_without_a_traceback(
    guarded: Served, tmp_path: Path
) -> None:
    before = len(guarded.lines())
    body = submit(guarded, fx.write_scene(tmp_path / "cancel-me.mcap", seconds=4.0))
    cancel_id = body["job"]["id"]
    wait_progress(guarded, cancel_id)
    r = httpx.post(f"{guarded.base}/jobs/{cancel_id}/cancel", headers=AUTH, timeout=10)
    assert r.status_code in (200, 202), r.text
    assert (
        wait_job(guarded, cancel_id, ("cancelled", "succeeded", "failed"))["status"] == "cancelled"
    )

    no_gt = submit(guarded, fx.write_scene(tmp_path / "no-gt.mcap", with_gt=False))
    failed_id = no_gt["job"]["id"]
    failed = wait_job(guarded, failed_id, ("succeeded", "failed", "cancelled"))
    assert failed["status"] == "failed" and failed["error_kind"] == "bad_input", failed

    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"not really" * 100)
    with open(bad, "rb") as f:
        r = httpx.post(f"{guarded.base}/scenes", files={"file": ("bad.mcap", f)}, headers=AUTH)
    assert r.status_code == 422, r.text
    time.sleep(2)  # the workers' last lines
    new = guarded.lines()[before:]
    print("\n" + "\n".join(new))
    assert not [ln for ln in new if "Traceback" in ln], "\n".join(new)
    text = "\n".join(new)
    assert f"job {cancel_id} started" in text and f"job {cancel_id} cancelled" in text
    assert f"job {failed_id} failed (bad_input)" in text
    assert len(new) <= 8, new  # one line per start and outcome (a cancel once logged 60)


@pytest.mark.slow
def test_submit_refused_does_not_show_a_full_upload(guarded: Served, tmp_path: Path) -> None:
    log = fx.write_scene(tmp_path / "refused.mcap")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "autolabel.cli",
            "submit",
            str(log),
            "--server",
            guarded.base,
            "--token",
            "wrong",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=fx.REPO,
    )
    assert r.returncode == 2 and "401" in r.stderr, r.stderr
    assert "100%" not in r.stderr, r.stderr
    assert "refused: HTTP 401" in r.stderr


@pytest.mark.slow
def test_sigterm_leaves_no_process(guarded: Served) -> None:
    """Last in this module: it stops the module's service."""
    children = psutil.Process(guarded.proc.pid).children(recursive=True)
    assert len([p for p in children if "worker" in p.cmdline()]) == 2
    assert postgres_of(guarded.data / "pg")
    t0 = time.monotonic()
    guarded.proc.send_signal(signal.SIGTERM)
    rc = guarded.proc.wait(30)
    _, alive = psutil.wait_procs(children, timeout=max(0.1, 30 - (time.monotonic() - t0)))
    left = alive + postgres_of(guarded.data / "pg")
    print(f"\nSIGTERM: serve exited {rc} in {time.monotonic() - t0:.1f} s; left: {len(left)}")
    assert rc == 0, guarded.text()
    assert not left, [p.cmdline() for p in left]
    assert "stopped (SIGTERM)" in guarded.text()


# ---------------------------------------------------------------- killed outright


@pytest.mark.slow
def test_sigkill_takes_the_workers_and_a_restart_stops_what_was_left(tmp_path: Path) -> None:
    tmp_path.chmod(0o755)
    data = tmp_path / "data"
    first = start(data, "--workers", "2", "--oracle", "--no-rerun", name="first")
    second = None
    stale = None
    try:
        wait_workers(first, 2)
        workers = first.workers()
        assert len(workers) == 2
        t0 = time.monotonic()
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(10)
        _, alive = psutil.wait_procs(workers, timeout=30)
        print(f"\nSIGKILL: workers gone in {time.monotonic() - t0:.1f} s; left {len(alive)}")
        assert not alive, "workers outlived their serve"
        assert postgres_of(data / "pg"), "PostgreSQL is a daemon: it stays for the next start"
        assert first.proc.pid in json.loads((data / "pg" / ".handle_pids.json").read_text())

        # a worker an earlier serve left running (one without PR_SET_PDEATHSIG, say)
        stale = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(300)"])
        entry = {
            "name": "worker-0",
            "up": True,
            "pid": stale.pid,
            "create_time": psutil.Process(stale.pid).create_time(),
        }
        (data / "workers.json").write_text(json.dumps({"workers": [entry]}))

        second = start(data, "--workers", "1", "--oracle", "--no-rerun", name="second")
        wait_workers(second, 1)
        assert stale.wait(15) is not None, "the stale worker still runs"
        assert f"worker worker-0 (pid {stale.pid}) of an earlier serve" in second.text()
        second.proc.send_signal(signal.SIGINT)
        assert second.proc.wait(60) == 0, second.text()
        deadline = time.monotonic() + 30
        while postgres_of(data / "pg") and time.monotonic() < deadline:
            time.sleep(0.5)
        assert not postgres_of(data / "pg"), "PostgreSQL left running after a clean stop"
        assert "embedded PostgreSQL under" in second.text() and "stopped" in second.text()
    finally:
        if stale is not None and stale.poll() is None:
            stale.kill()
        for s in (first, second):
            if s is not None:
                kill_all(s)


# ---------------------------------------------------------------- the only worker dies


@pytest.mark.slow
def test_the_only_worker_killed_mid_job_is_restarted_and_its_job_finishes(tmp_path: Path) -> None:
    tmp_path.chmod(0o755)
    s = start(
        tmp_path / "data",
        "--workers",
        "1",
        "--oracle",
        "--no-rerun",
        env={"AUTOLABEL_SLOW_DOWN_S": "0.3"},
        name="one",
    )
    try:
        wait_workers(s, 1)
        body = submit(s, fx.write_scene(tmp_path / "victim.mcap", seconds=4.0))
        job_id = body["job"]["id"]
        wait_progress(s, job_id)
        (victim,) = s.workers()
        t0 = time.monotonic()
        victim.kill()
        degraded_at = None
        rerun_at = None
        deadline = t0 + 180
        while (j := job(s, job_id))["status"] != "succeeded":
            assert j["status"] in ("running", "queued"), j
            assert time.monotonic() < deadline, f"job {job_id} not recovered: {j}\n{s.text()}"
            if degraded_at is None and (h := s.health())["status"] == "degraded":
                degraded_at = time.monotonic() - t0
                assert h["workers_down"] == "worker-0", h
                metrics = httpx.get(f"{s.base}/metrics", timeout=5).text
                assert "autolabel_degraded 1" in metrics
            if rerun_at is None and j["attempts"] == 2:
                rerun_at = time.monotonic() - t0
            time.sleep(0.2)
        done_s = time.monotonic() - t0
        print(
            f"\nonly worker SIGKILLed: /healthz degraded after {degraded_at} s, job running "
            f"again after {rerun_at} s, succeeded after {done_s:.1f} s"
        )
        assert degraded_at is not None, "nothing reported the dead worker"
        assert j["attempts"] == 2 and j["worker"] == "worker-0"
        assert "exited with signal SIGKILL; restarting it" in s.text()
        versions = httpx.get(f"{s.base}/scenes/{body['scene']['id']}/versions", timeout=10).json()
        assert versions["count"] == 1
        assert wait_workers(s, 1)["status"] == "ok"
    finally:
        kill_all(s)
