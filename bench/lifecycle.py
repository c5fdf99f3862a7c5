"""The service's lifecycle under what production does to it: `autolabel serve` in a subprocess
(embedded PostgreSQL, free loopback ports, oracle labels), measured, not asserted.

1. `serve --workers 2`: console lines at startup and in `--idle-seconds` (20) idle; then SIGTERM:
   seconds until `serve` exits and processes left 30 s after the signal (its children, and any
   `postgres -D <its data dir>`). Target: 0 left.
2. `serve --workers 1`, AUTOLABEL_SLOW_DOWN_S=0.3 (widens the window the kill lands in): a 4 s
   drive submitted, its only worker SIGKILLed mid-job; seconds until the job runs again and
   until it succeeds (`--recover-limit` 120 s: "not recovered"). Target: <= 60 s.

    nice -n 10 .venv/bin/python bench/lifecycle.py [--idle-seconds 20]

It talks HTTP and signals only, so it measures any checkout: `PYTHONPATH=OTHER_TREE` runs that
tree's `autolabel.cli` (the settings it passes are environment variables an older tree ignores).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.helpers.scenes import write_straight_road_log  # noqa: E402

TOKEN = "lifecycle-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(data: Path, workers: int, **env: str) -> tuple[subprocess.Popen[bytes], str, Path]:
    port = _free_port()
    log = data.parent / f"serve-{port}.log"
    full = {k: v for k, v in os.environ.items() if not k.startswith("AUTOLABEL_")}
    full.update(AUTOLABEL_ORACLE="true", PYTHONUNBUFFERED="1", **env)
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
            "--workers",
            str(workers),
            "--no-rerun",
            f"--token={TOKEN}=submit,review",
        ],
        env=full,
        stdout=subprocess.DEVNULL,
        stderr=open(log, "wb"),  # noqa: SIM115
    )
    return proc, f"http://127.0.0.1:{port}", log


def _workers(proc: subprocess.Popen[bytes]) -> list[psutil.Process]:
    try:
        kids = psutil.Process(proc.pid).children(recursive=True)
    except psutil.Error:
        return []
    return [p for p in kids if "worker" in p.cmdline()]


def _wait_ready(proc: subprocess.Popen[bytes], base: str, log: Path, n: int) -> None:
    """/healthz answers and n workers have logged that they are ready."""
    deadline = time.monotonic() + 240
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"serve exited {proc.returncode}: {log.read_text()[-2000:]}")
        try:
            up = httpx.get(f"{base}/healthz", timeout=2).status_code == 200
        except httpx.HTTPError:
            up = False
        if up and len(re.findall(r"worker worker-\d+ ready", log.read_text(errors="replace"))) >= n:
            return
        if time.monotonic() > deadline:
            raise RuntimeError("serve not ready in 240 s")
        time.sleep(0.3)


def _postgres_of(pgdata: Path) -> list[psutil.Process]:
    out = []
    for p in psutil.process_iter(["name", "cmdline", "status"]):
        if (
            p.info["status"] != psutil.STATUS_ZOMBIE
            and "postgres" in (p.info["name"] or "")
            and str(pgdata) in (p.info["cmdline"] or [])
        ):
            out.append(p)
    return out


def _cleanup(procs: list[psutil.Process], pgdata: Path) -> None:
    for p in procs + _postgres_of(pgdata):
        with contextlib.suppress(psutil.Error):
            p.kill()


def _lines(log: Path) -> list[str]:
    return [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]


def sigterm(work: Path, idle_s: float) -> None:
    data = work / "term" / "data"
    data.parent.mkdir(parents=True)
    proc, base, log = _start(data, 2)
    kids: list[psutil.Process] = []
    try:
        _wait_ready(proc, base, log, 2)
        kids = psutil.Process(proc.pid).children(recursive=True)
        start = len(_lines(log))
        time.sleep(idle_s)
        idle = len(_lines(log)) - start
        print(f"console: {start} lines to ready, {idle} lines in {idle_s:.0f} s idle")
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        try:
            rc: int | str = proc.wait(30)
            exit_s = f"{time.monotonic() - t0:.1f} s"
        except subprocess.TimeoutExpired:
            rc, exit_s = "still running", "> 30 s"
        time.sleep(max(0.0, 30 - (time.monotonic() - t0)))
        left = [p for p in kids if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
        pg = _postgres_of(data / "pg")
        print(
            f"SIGTERM: serve exit {rc} after {exit_s}; 30 s after the signal: "
            f"{len(left)} of its {len(kids)} children and {len(pg)} postgres processes left"
        )
    finally:
        if proc.poll() is None:
            proc.kill()
        _cleanup(kids, data / "pg")


def one_worker_killed(work: Path, limit_s: float) -> None:
    data = work / "kill" / "data"
    data.parent.mkdir(parents=True)
    proc, base, log = _start(data, 1, AUTOLABEL_SLOW_DOWN_S="0.3")
    kids: list[psutil.Process] = []
    try:
        _wait_ready(proc, base, log, 1)
        scene = write_straight_road_log(work / "kill" / "victim.mcap", seconds=4.0)
        with httpx.Client(base_url=base, headers=AUTH, timeout=30) as c:
            r = c.post(
                "/scenes",
                content=scene.read_bytes(),
                headers={"content-type": "application/octet-stream"},
            )
            r.raise_for_status()
            job_id = r.json()["job"]["id"]
            while not (
                (j := c.get(f"/jobs/{job_id}").json())["status"] == "running" and j["progress"] > 0
            ):
                time.sleep(0.1)
            kids = psutil.Process(proc.pid).children(recursive=True)
            (victim,) = _workers(proc)
            victim.kill()
            t0 = time.monotonic()
            again = done = None
            degraded = None
            while time.monotonic() - t0 < limit_s:
                j = c.get(f"/jobs/{job_id}").json()
                if degraded is None and c.get("/healthz").json()["status"] != "ok":
                    degraded = time.monotonic() - t0
                if again is None and j["attempts"] >= 2:
                    again = time.monotonic() - t0
                if j["status"] in ("succeeded", "failed", "cancelled"):
                    done = time.monotonic() - t0
                    break
                time.sleep(0.2)
            kids += psutil.Process(proc.pid).children(recursive=True)

        def s(x: float | None) -> str:
            return f"{x:.1f} s" if x is not None else f"not within {limit_s:.0f} s"

        print(
            f"only worker SIGKILLed mid-job: /healthz not ok after {s(degraded)}; job running "
            f"again after {s(again)}; {j['status']} after {s(done)} (attempts {j['attempts']})"
        )
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
        _cleanup(kids, data / "pg")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--idle-seconds", type=float, default=20.0)
    ap.add_argument("--recover-limit", type=float, default=120.0)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-lifecycle-"))
    work.chmod(0o755)  # the embedded PostgreSQL runs as its own user when we are root
    try:
        sigterm(work, args.idle_seconds)
        one_worker_killed(work, args.recover_limit)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"cpu cores: {os.cpu_count()}, load average now: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
