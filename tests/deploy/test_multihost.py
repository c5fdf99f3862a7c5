"""Scale-out on one machine: a database host (PostgreSQL + API) and two worker hosts, each a
network namespace with its own address; one worker host dies mid-run (every process on it
SIGKILLed) and the other finishes all 10 scenes, one version each."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psycopg
import pytest

from server.db.embedded import ensure_database
from tests.deploy import netns
from tests.helpers.scenes import write_straight_road_log

REPO = Path(__file__).resolve().parents[2]
N_SCENES = 10
TOKEN = "deploy-submit"

# Submits every log from a worker host over the LAN (the client is on the network, not on the
# database host), raw body upload; prints the created {scene, job} ids as one JSON line.
SUBMIT = """
import json, sys, httpx
api, token, paths = sys.argv[1], sys.argv[2], sys.argv[3:]
out = []
with httpx.Client(base_url=api, timeout=60) as c:
    for p in paths:
        with open(p, "rb") as f:
            r = c.post("/scenes", params={"name": p.rsplit("/", 1)[-1]}, content=f.read(),
                       headers={"Authorization": "Bearer " + token,
                                "content-type": "application/octet-stream"})
        r.raise_for_status()
        out.append({"scene": r.json()["scene"]["id"], "job": r.json()["job"]["id"]})
print(json.dumps(out))
"""

WAIT_API = """
import sys, time, httpx
deadline = time.monotonic() + 90
while True:
    try:
        if httpx.get(sys.argv[1] + "/healthz", timeout=2).status_code == 200:
            break
    except httpx.HTTPError:
        pass
    if time.monotonic() > deadline:
        sys.exit("API not up")
    time.sleep(0.3)
"""

_reason = netns.unavailable_reason()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(_reason is not None, reason=f"network namespaces unavailable: {_reason}"),
]


def _rows(url: str, query: str, *args: object) -> list[tuple]:  # type: ignore[type-arg]
    with psycopg.connect(url) as conn:
        return conn.execute(query, args).fetchall()


def _env(data_dir: Path, db_url: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        AUTOLABEL_DATABASE_URL=db_url,
        AUTOLABEL_DATA_DIR=str(data_dir),
        AUTOLABEL_TOKENS=json.dumps({TOKEN: ["submit"]}),
        AUTOLABEL_WORKER_HEARTBEAT_S="0.5",
        AUTOLABEL_STALLED_AFTER_S="2",
        AUTOLABEL_RECOVERY_EVERY_S="1",
        AUTOLABEL_RETRY_WAIT_S="0",
        # widens each job so the kill lands while host a is labeling
        AUTOLABEL_SLOW_DOWN_S="0.15",
        PYTHONUNBUFFERED="1",
        PYTHONPATH=str(REPO),
    )
    return env


def test_worker_host_dies_other_host_finishes_all_scenes() -> None:
    # not under pytest's tmp_path: the server runs as its own user and needs a short socket path
    root = Path(tempfile.mkdtemp(prefix="al-mh-"))
    root.chmod(0o755)  # the server's system user must reach its data dir below
    data_dir = root / "data"
    logs = root / "logs"
    logs.mkdir(parents=True)
    data_dir.mkdir()
    paths = [
        write_straight_road_log(logs / f"s{i}.mcap", seconds=2.5, points_per_sweep=1500, seed=i)
        for i in range(N_SCENES)
    ]
    try:
        procs: list[subprocess.Popen[bytes]] = []
        pg = None
        with netns.Lan(hub="db", hosts=("a", "b")) as lan:
            try:
                pg, tcp_url, socket_url = netns.start_tcp_postgres(
                    lan, "db", root=root / "pgroot", log=root / "pg.log"
                )
                # the database over the socket (this process is outside the namespaces); the hosts
                # use the same database over TCP at the db host's address
                sock_db = ensure_database(socket_url, "autolabel")
                db_on_lan = tcp_url.rsplit("/", 1)[0] + "/autolabel"
                env = _env(data_dir, db_on_lan)
                api = f"http://{lan.addr['db']}:8000"

                def start(host: str, argv: list[str], log: str) -> subprocess.Popen[bytes]:
                    p = subprocess.Popen(
                        [*lan.prefix(host), sys.executable, "-m", "autolabel.cli", *argv],
                        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=open(root / log, "wb"),  # noqa: SIM115
                    )  # fmt: skip
                    procs.append(p)
                    return p

                # API (runs the migrations) on the database host, no local workers
                start(
                    "db",
                    ["serve", "--workers", "0", "--host", lan.addr["db"], "--port", "8000"],
                    "api.log",
                )
                subprocess.run(
                    [*lan.prefix("b"), sys.executable, "-c", WAIT_API, api], check=True, timeout=120
                )
                start("a", ["worker", "--name", "host-a", "--device", "cpu", "--oracle"], "a.log")
                start("b", ["worker", "--name", "host-b", "--device", "cpu", "--oracle"], "b.log")

                sub = subprocess.run(
                    [*lan.prefix("b"), sys.executable, "-c", SUBMIT, api, TOKEN, *map(str, paths)],
                    capture_output=True, text=True, timeout=120, check=True,
                )  # fmt: skip
                ids = json.loads(sub.stdout)
                assert len({i["scene"] for i in ids}) == N_SCENES

                # host a is mid-job (claimed, progressing) and both hosts are connected over TCP
                deadline = time.monotonic() + 120
                while not _rows(
                    sock_db,
                    "SELECT id FROM jobs WHERE worker = 'host-a' AND status = 'running' AND progress > 0",
                ):
                    assert time.monotonic() < deadline, (root / "a.log").read_text()[-3000:]
                    time.sleep(0.1)
                clients = {
                    str(r[0])
                    for r in _rows(sock_db, "SELECT client_addr FROM pg_stat_activity WHERE datname = 'autolabel' AND client_addr IS NOT NULL")
                }  # fmt: skip
                assert {lan.addr["a"], lan.addr["b"]} <= clients, clients
                assert lan.kill_host("a"), "nothing to kill on host a"
                gone = time.monotonic() + 10
                while lan.pids("a"):  # host a is down: no process left in its namespace
                    assert time.monotonic() < gone, lan.pids("a")
                    time.sleep(0.1)
                # after the kill: what host a held when it died (a job it committed just before
                # the kill is simply done)
                orphaned = {
                    r[0]
                    for r in _rows(
                        sock_db,
                        "SELECT id FROM jobs WHERE worker = 'host-a' AND status = 'running'",
                    )
                }

                deadline = time.monotonic() + 150
                while True:
                    status = dict(
                        _rows(sock_db, "SELECT status, count(*) FROM jobs GROUP BY status")
                    )
                    if status.get("succeeded", 0) == N_SCENES or status.get("failed"):
                        break
                    assert time.monotonic() < deadline, (
                        status,
                        (root / "b.log").read_text()[-3000:],
                    )
                    time.sleep(0.3)
                assert status == {"succeeded": N_SCENES}, status

                by_worker = dict(
                    _rows(sock_db, "SELECT worker, count(*) FROM jobs GROUP BY worker")
                )
                assert (
                    orphaned and set(by_worker) <= {"host-a", "host-b"} and by_worker["host-b"] >= 1
                )
                per_scene = _rows(
                    sock_db, "SELECT scene_id, count(*) FROM label_versions GROUP BY scene_id"
                )
                assert sorted(per_scene) == sorted((i["scene"], 1) for i in ids)
                # the orphaned job(s) were recovered and finished on host b, on a second attempt
                for job_id in orphaned:
                    ((worker, attempts),) = _rows(
                        sock_db, "SELECT worker, attempts FROM jobs WHERE id = %s", job_id
                    )
                    assert (worker, attempts) == ("host-b", 2), (job_id, worker, attempts)
                # each version's labels are real: the straight road's 5 elements
                for (count,) in _rows(sock_db, "SELECT count(*) FROM elements GROUP BY version_id"):
                    assert count == 5
            finally:
                for p in procs:
                    if p.poll() is None:
                        p.terminate()
                for p in procs:
                    try:
                        p.wait(15)
                    except subprocess.TimeoutExpired:
                        p.kill()
                if pg is not None:
                    netns.stop_tcp_postgres(pg, root=root / "pgroot")
    finally:
        shutil.rmtree(root, ignore_errors=True)
