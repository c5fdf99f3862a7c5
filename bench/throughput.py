"""Throughput of the labeling service with 1 and 2 worker processes, and where a job's time goes.

    .venv/bin/python bench/throughput.py --scenes 8 --workers 1 2

1. Throughput: an embedded PostgreSQL, the API in this process (TestClient), N `autolabel
   worker` subprocesses; each worker warms up on one scene, then --scenes scenes are submitted
   at once (as {"uri"} submissions: no upload copy in the timed span) and the span from the
   first job's creation to the last job's finish (database clock) gives scenes per minute.
   PostgreSQL's CPU time (postmaster + backends, /proc) over the span is reported per scene.
2. Split: the same jobs run by a JobRunner in this process whose database sessions are timed
   (every transaction a job opens: claim, progress updates, the version write), with the
   pipeline's own stage timings (summary.json timings_s): database | read (MCAP decode) |
   compute (BEV, rasterize GT or inference, vectorize, fusion, evaluate) | write (GeoJSON,
   frames.json, Rerun recording) | rest (the runner's own bookkeeping).

Oracle labels (no checkpoint): on a GPU worker the compute column shrinks, the database and
I/O columns do not, which is what the per-scene database figures are for (docs/DEPLOY.md).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import psutil  # noqa: E402
import psycopg  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from server.app import create_app  # noqa: E402
from server.db.embedded import EmbeddedPostgres, ensure_database  # noqa: E402
from server.db.migrate import upgrade  # noqa: E402
from server.settings import Settings  # noqa: E402
from tests.helpers.scenes import write_straight_road_log  # noqa: E402

TOKEN = "bench"
COMPUTE = ("bev", "rasterize_gt", "inference", "vectorize", "fusion", "evaluate")
WRITE = ("write", "recording")


def pg_cpu_s(pid: int) -> float:
    """CPU seconds of the PostgreSQL server so far: postmaster, reaped and live backends."""
    p = psutil.Process(pid)
    t = p.cpu_times()
    total = t.user + t.system + t.children_user + t.children_system
    for c in p.children():
        with contextlib.suppress(psutil.NoSuchProcess):
            ct = c.cpu_times()
            total += ct.user + ct.system
    return total


def rows(url: str, query: str, *args: Any) -> list[tuple[Any, ...]]:
    with psycopg.connect(url) as conn:
        return conn.execute(query, args).fetchall()


def wait_all(url: str, job_ids: list[int], timeout_s: float) -> None:
    """Poll on one connection, twice a second: the bench's own queries stay a small share of
    the PostgreSQL CPU it reports (a fresh connection per poll costs more than a job's work)."""
    deadline = time.monotonic() + timeout_s
    with psycopg.connect(url, autocommit=True) as conn:
        while True:
            q = "SELECT status, count(*) FROM jobs WHERE id = ANY(%s) GROUP BY status"
            status = dict(conn.execute(q, (job_ids,)).fetchall())
            if status.get("succeeded", 0) == len(job_ids):
                return
            if status.get("failed"):
                raise RuntimeError(f"jobs failed: {status}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"timeout: {status}")
            time.sleep(0.5)


def submit_uri(client: TestClient, path: Path) -> int:
    r = client.post(
        "/scenes", json={"uri": str(path)}, headers={"Authorization": f"Bearer {TOKEN}"}
    )
    r.raise_for_status()
    return int(r.json()["job"]["id"])


def settings_for(data_dir: Path) -> Settings:
    return Settings(
        data_dir=data_dir,
        tokens={TOKEN: ["submit"]},
        allowed_roots=[data_dir / "logs"],
        worker_heartbeat_s=1.0,
        retry_wait_s=0,
    )


def throughput(
    pg: EmbeddedPostgres, pg_pid: int, logs: list[Path], n_workers: int, work: Path
) -> dict[str, Any]:
    url = ensure_database(pg.url, f"bench_w{n_workers}_{os.getpid()}")
    upgrade(url)
    data = work / f"w{n_workers}"
    (data / "logs").mkdir(parents=True)
    for p in logs:  # under the allowed root
        data.joinpath("logs", p.name).write_bytes(p.read_bytes())
    settings = settings_for(data)
    env = dict(
        os.environ,
        AUTOLABEL_DATABASE_URL=url,
        AUTOLABEL_DATA_DIR=str(data),
        AUTOLABEL_TOKENS=json.dumps(settings.tokens),
        AUTOLABEL_WORKER_HEARTBEAT_S="1",
        AUTOLABEL_ORACLE="true",
        PYTHONUNBUFFERED="1",
    )
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "autolabel.cli",
                "worker",
                "--name",
                f"bench-{i}",
                "--device",
                "cpu",
            ],
            cwd=REPO,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=open(data / f"w{i}.log", "wb"),  # noqa: SIM115
        )
        for i in range(n_workers)
    ]
    try:
        with TestClient(create_app(settings, database_url=url)) as client:
            files = sorted((data / "logs").iterdir())
            warm = [submit_uri(client, f) for f in files[:n_workers]]
            wait_all(url, warm, 600)
            cpu0 = pg_cpu_s(pg_pid)
            jobs = [submit_uri(client, f) for f in files[n_workers:]]
            time.sleep(0.5)
            # every connection to this database while the workers label (API + workers + bench)
            ((conns,),) = rows(
                url, "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database()"
            )
            wait_all(url, jobs, 1800)
            cpu1 = pg_cpu_s(pg_pid)
        (span,) = rows(
            url,
            "SELECT extract(epoch FROM max(finished_at) - min(created_at)) FROM jobs WHERE id = ANY(%s)",
            jobs,
        )[0]
        by_worker = dict(
            rows(url, "SELECT worker, count(*) FROM jobs WHERE id = ANY(%s) GROUP BY worker", jobs)
        )
        per_job = rows(
            url,
            "SELECT extract(epoch FROM finished_at - started_at) FROM jobs WHERE id = ANY(%s)",
            jobs,
        )
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
    span = float(span)
    return {
        "workers": n_workers,
        "scenes": len(jobs),
        "span_s": span,
        "scenes_per_min": 60.0 * len(jobs) / span,
        "job_wall_s_mean": sum(float(r[0]) for r in per_job) / len(per_job),
        "pg_cpu_s_per_scene": (cpu1 - cpu0) / len(jobs),
        "jobs_by_worker": by_worker,
        "connections": conns,
    }


class TimedSessions:
    """A sessionmaker stand-in: the same sessions, with the time inside each `begin()` summed."""

    def __init__(self, maker: Any) -> None:
        self.maker = maker
        self.seconds = 0.0
        self.transactions = 0

    @contextlib.contextmanager
    def begin(self) -> Iterator[Any]:
        t0 = time.perf_counter()
        try:
            with self.maker.begin() as s:
                yield s
        finally:
            self.seconds += time.perf_counter() - t0
            self.transactions += 1


def split(pg: EmbeddedPostgres, pg_pid: int, logs: list[Path], work: Path) -> dict[str, Any]:
    from server.db.engine import build_engine, build_sessionmaker
    from workers.labeling import Models
    from workers.runner import JobRunner

    url = ensure_database(pg.url, f"bench_split_{os.getpid()}")
    upgrade(url)
    data = work / "split"
    (data / "logs").mkdir(parents=True)
    for p in logs:
        data.joinpath("logs", p.name).write_bytes(p.read_bytes())
    settings = settings_for(data)
    engine = build_engine(url, pool_size=2, lock_timeout_s=settings.db_lock_timeout_s)
    sessions = TimedSessions(build_sessionmaker(engine))
    runner = JobRunner(
        sessions=sessions,
        artifact_dir=settings.artifact_dir,
        models=Models(oracle=True, checkpoint=None),
        worker_name="split",
        max_attempts=1,
    )  # type: ignore[arg-type]
    out: list[dict[str, float]] = []
    with TestClient(create_app(settings, database_url=url)) as client:
        jobs = [submit_uri(client, f) for f in sorted((data / "logs").iterdir())]
    runner.run(jobs[0], attempt=1, should_abort=lambda: False)  # warm-up (imports, kernels)
    cpu0 = pg_cpu_s(pg_pid)
    for job_id in jobs[1:]:
        sessions.seconds, sessions.transactions = 0.0, 0
        t0 = time.perf_counter()
        runner.run(job_id, attempt=1, should_abort=lambda: False)
        wall = time.perf_counter() - t0
        ((timings, total_s),) = rows(
            url,
            "SELECT timings, (summary->>'total_s')::float FROM label_versions WHERE job_id = %s",
            job_id,
        )
        read = timings.get("decode", 0.0)
        compute = sum(timings.get(k, 0.0) for k in COMPUTE)
        write = sum(timings.get(k, 0.0) for k in WRITE)
        out.append(
            {
                "wall": wall,
                "db": sessions.seconds,
                "transactions": sessions.transactions,
                "read": read,
                "compute": compute,
                "write": write,
                "rest": wall - sessions.seconds - read - compute - write,
            }
        )
    cpu1 = pg_cpu_s(pg_pid)
    engine.dispose()
    n = len(out)
    mean = {k: sum(o[k] for o in out) / n for k in out[0]}
    mean["pg_cpu_s_per_scene"] = (cpu1 - cpu0) / n
    return mean


def make_logs(src: Path, n: int, *, source: str, seconds: float, points: int) -> list[Path]:
    """n scene logs: straight-road test logs (seed i), or one procedural simulator drive copied
    n times (distinct files, so n scenes and n jobs)."""
    if source == "straight":
        return [
            write_straight_road_log(
                src / f"s{i:03d}.mcap", seconds=seconds, points_per_sweep=points, seed=i
            )
            for i in range(n)
        ]
    sim = src / "sim"
    exe = str(Path(sys.executable).parent / "autolabel")
    cmd = [
        exe,
        "simulate",
        "--map",
        "procedural:3",
        "--seconds",
        str(seconds),
        "--seed",
        "3",
        "-o",
        str(sim),
        "--quiet",
    ]
    subprocess.run(cmd, check=True)
    one = sorted(sim.glob("*.mcap"))[0]
    out = []
    for i in range(n):
        dst = src / f"p{i:03d}.mcap"
        dst.write_bytes(one.read_bytes())
        out.append(dst)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=8, help="timed scenes per configuration")
    ap.add_argument(
        "--workers", type=int, nargs="+", default=[1, 2], help="worker processes to try"
    )
    ap.add_argument("--source", choices=("straight", "procedural"), default="straight")
    ap.add_argument("--seconds", type=float, default=4.0, help="drive length of each scene")
    ap.add_argument("--points", type=int, default=4000, help="LiDAR points per sweep (straight)")
    ap.add_argument("--split-jobs", type=int, default=5, help="jobs timed in the split pass")
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="al-bench-tp-") as tmp:
        work = Path(tmp)
        work.chmod(0o755)
        src = work / "src"
        src.mkdir()
        n = max(args.scenes + max(args.workers), args.split_jobs + 1)
        logs = make_logs(src, n, source=args.source, seconds=args.seconds, points=args.points)
        size_mb = sum(p.stat().st_size for p in logs) / len(logs) / 1e6
        print(
            f"scenes: {args.source}, {args.seconds:g} s drive, {size_mb:.1f} MB each; oracle labels; "
            f"{os.cpu_count()} CPUs, load average {load0:.1f} at start"
        )
        with EmbeddedPostgres(pgdata=work / "pg") as pg:
            pid = pg._server.get_pid()  # type: ignore[attr-defined]
            results = []
            for w in args.workers:
                r = throughput(pg, pid, logs[: args.scenes + w], w, work)
                results.append(r)
                print(
                    f"workers={w}: {r['scenes']} scenes in {r['span_s']:.1f} s = "
                    f"{r['scenes_per_min']:.1f} scenes/min; job wall {r['job_wall_s_mean']:.2f} s mean; "
                    f"PostgreSQL CPU {1000 * r['pg_cpu_s_per_scene']:.0f} ms/scene; "
                    f"by worker {r['jobs_by_worker']}; {r['connections']} connections"
                )
            if len(results) > 1:
                a, b = results[0], results[-1]
                print(
                    f"scaling {a['workers']} -> {b['workers']} workers: "
                    f"x{b['scenes_per_min'] / a['scenes_per_min']:.2f}"
                )
            s = split(pg, pid, logs[: args.split_jobs + 1], work)
            print(
                f"split per job (in-process runner, mean of {args.split_jobs} jobs): wall "
                f"{s['wall']:.3f} s; {s['transactions']:.0f} transactions; PostgreSQL CPU "
                f"{1000 * s['pg_cpu_s_per_scene']:.0f} ms/scene"
            )
            names = {
                "db": "database (all job transactions)",
                "read": "read + decode the log",
                "compute": "compute",
                "write": "write outputs + recording",
                "rest": "rest (runner, progress hook)",
            }
            for k, label in names.items():
                print(f"  {label:34s} {s[k]:7.3f} s  {100 * s[k] / s['wall']:5.1f} %")
    print(f"load average at end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
