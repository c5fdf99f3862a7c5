"""Load: many small scenes submitted at once to `autolabel serve --workers 2`,
then the read endpoints under sustained concurrent load. Prints its figures.

1. `--scenes` (200) small valid logs (tests/helpers/scenes.py write_straight_road_log) POSTed
   all at once over loopback: submit latency p50 / p99, every job finished, none run twice
   (attempts 1, exactly one version per scene, job ids unique), time to drain the queue.
2. `--clients` (32) keep-alive connections sending GETs back to back for `--read-seconds` (20)
   over a mix of read endpoints (map.geojson, map, scene, job, versions): p50 / p99 per endpoint
   and error counts (non-200 answers, broken connections).
3. With `--kill-workers N`: N fault injections during the drain, each a SIGKILL of a worker
   while it runs a job (mid-job: progress > 0), the next once serve has restarted it. A reader
   polls GET /scenes/{id} and /healthz throughout: requests held (200) and failed; per
   injection the seconds until the killed job runs again; jobs lost (not succeeded) and labeled
   twice (a scene with more than one version). `--slow-down S` (AUTOLABEL_SLOW_DOWN_S) widens
   the window a kill lands in.

    nice -n 10 .venv/bin/python bench/load.py [--scenes 200] [--clients 32] [--read-seconds 20]
    nice -n 10 .venv/bin/python bench/load.py --scenes 120 --kill-workers 20 --slow-down 0.2 \
        --read-seconds 5

Loopback only; the load generator shares the machine's cores with the server, which the
figures include.
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import httpx
import numpy as np

from autolabel.service_process import service_env, start_serve, stop

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.helpers.scenes import write_straight_road_log  # noqa: E402

TOKEN = "load-token"
FINAL = ("succeeded", "failed", "cancelled")


def _pct_ms(values: list[float]) -> str:
    if not values:
        return "n/a"
    p50, p99 = np.percentile(values, [50, 99]) * 1000
    return f"p50 {p50:.1f} ms, p99 {p99:.1f} ms, max {max(values) * 1000:.1f} ms"


async def _submit_all(base: str, logs: list[Path]) -> tuple[list[float], list[dict], Counter]:
    """POST every log at the same moment (one connection each); latencies s, bodies, statuses."""
    limits = httpx.Limits(max_connections=len(logs), max_keepalive_connections=0)
    headers = {"Authorization": f"Bearer {TOKEN}", "content-type": "application/octet-stream"}
    bodies = [p.read_bytes() for p in logs]
    go = asyncio.Event()
    async with httpx.AsyncClient(base_url=base, limits=limits, timeout=300) as client:

        async def one(i: int) -> tuple[float, int, dict]:
            await go.wait()
            t0 = time.perf_counter()
            r = await client.post(
                "/scenes", content=bodies[i], params={"name": f"load-{i}"}, headers=headers
            )
            return time.perf_counter() - t0, r.status_code, r.json()

        tasks = [asyncio.create_task(one(i)) for i in range(len(logs))]
        await asyncio.sleep(0.2)
        go.set()
        out = await asyncio.gather(*tasks)
    return [t for t, _, _ in out], [b for _, s, b in out if s == 202], Counter(s for _, s, _ in out)


def _drain(
    client: httpx.Client, job_ids: set[int], timeout_s: float
) -> tuple[dict[int, dict], float]:
    t0 = time.perf_counter()
    while True:
        jobs = {j["id"]: j for j in client.get("/jobs", params={"limit": 1000}).json()["jobs"]}
        mine = {i: jobs[i] for i in job_ids if i in jobs}
        if all(j["status"] in FINAL for j in mine.values()) and len(mine) == len(job_ids):
            return mine, time.perf_counter() - t0
        if time.perf_counter() - t0 > timeout_s:
            left = Counter(j["status"] for j in mine.values())
            raise RuntimeError(f"queue not drained after {timeout_s:.0f} s: {dict(left)}")
        time.sleep(1.0)


async def _read_load(
    base: str, paths: list[str], *, clients: int, seconds: float
) -> tuple[dict, Counter]:
    """`clients` keep-alive connections, GETs back to back over `paths` for `seconds`.

    A bare asyncio HTTP/1.1 client (as in bench/service.py): httpx would take the CPU it measures.
    """
    host, port = base.removeprefix("http://").split(":")
    latencies: dict[str, list[float]] = defaultdict(list)
    errors: Counter = Counter()
    stop_at = time.perf_counter() + seconds
    order = itertools.cycle(paths)

    async def connection() -> None:
        while time.perf_counter() < stop_at:
            try:
                reader, writer = await asyncio.open_connection(host, int(port))
            except OSError:
                errors["connect"] += 1
                await asyncio.sleep(0.05)
                continue
            try:
                while time.perf_counter() < stop_at:
                    path = next(order)
                    t0 = time.perf_counter()
                    writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
                    head = await reader.readuntil(b"\r\n\r\n")
                    length = 0
                    for line in head.split(b"\r\n"):
                        if line.lower().startswith(b"content-length:"):
                            length = int(line.split(b":")[1])
                    await reader.readexactly(length)
                    key = path.split("?")[0]
                    if not head.startswith(b"HTTP/1.1 200"):
                        errors[f"{key} {head[9:12].decode()}"] += 1
                        continue
                    latencies[key].append(time.perf_counter() - t0)
            except (OSError, asyncio.IncompleteReadError):
                errors["broken connection"] += 1
            finally:
                writer.close()

    await asyncio.gather(*(connection() for _ in range(clients)))
    return latencies, errors


def _reader(base: str, sid: int, done: threading.Event, out: Counter) -> None:
    """GET /scenes/{sid} and /healthz back to back until `done`: what a client sees meanwhile."""
    with httpx.Client(base_url=base, timeout=10) as c:
        while not done.is_set():
            for path in (f"/scenes/{sid}", "/healthz"):
                try:
                    r = c.get(path)
                    out["held" if r.status_code == 200 else f"HTTP {r.status_code}"] += 1
                except httpx.HTTPError as exc:
                    out[type(exc).__name__] += 1
            time.sleep(0.05)


def _inject(
    base: str, state_path: Path, n: int, done: threading.Event, recovered_s: list[float]
) -> int:
    """SIGKILL a worker mid-job, n times, the next once serve has restarted the last one; in
    the meantime note, per killed job, the seconds until it runs again (attempt + 1) or ends.
    Returns the injections made."""
    made = 0
    pending: dict[int, tuple[int, float]] = {}  # job id -> (attempts when killed, kill time)
    with httpx.Client(base_url=base, timeout=30) as c:

        def check() -> None:
            for job_id, (attempts, t0) in list(pending.items()):
                j = c.get(f"/jobs/{job_id}").json()
                if j["status"] in FINAL or j["attempts"] > attempts:
                    recovered_s.append(time.perf_counter() - t0)
                    del pending[job_id]

        while not done.is_set() and (made < n or pending):
            check()
            if made >= n:
                time.sleep(0.2)
                continue
            if "workers_down" in c.get("/healthz").json():
                time.sleep(0.2)  # the last one killed is not back yet
                continue
            running = [
                j
                for j in c.get("/jobs", params={"status": "running", "limit": 100}).json()["jobs"]
                if j["progress"] > 0 and j["worker"] and j["id"] not in pending
            ]
            state = json.loads(state_path.read_text())["workers"]
            pids = {w["name"]: w["pid"] for w in state if w.get("up")}
            target = next((j for j in running if j["worker"] in pids), None)
            if target is None:
                time.sleep(0.2)
                continue
            os.kill(pids[target["worker"]], signal.SIGKILL)
            made += 1
            pending[target["id"]] = (target["attempts"], time.perf_counter())
            time.sleep(0.5)  # serve notices within its 0.5 s poll
    return made


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--clients", type=int, default=32)
    ap.add_argument("--read-seconds", type=float, default=20.0)
    ap.add_argument("--drain-timeout", type=float, default=1800.0)
    ap.add_argument(
        "--kill-workers", type=int, default=0, help="fault injections during the drain (item 3)"
    )
    ap.add_argument(
        "--slow-down", type=float, default=0.0, help="AUTOLABEL_SLOW_DOWN_S of the workers"
    )
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="bench-load-"))
    work.chmod(0o755)  # the embedded PostgreSQL runs as its own user when we are root
    t0 = time.perf_counter()
    (work / "logs").mkdir()
    logs = [
        write_straight_road_log(
            work / "logs" / f"s{i:03d}.mcap", seconds=1.0, points_per_sweep=300, seed=i
        )
        for i in range(args.scenes)
    ]
    size_kb = np.mean([p.stat().st_size for p in logs]) / 1e3
    print(
        f"{args.scenes} scene logs, {size_kb:.0f} kB each, written in {time.perf_counter() - t0:.1f} s"
    )

    env = service_env(keep_settings=False)
    if args.slow_down:
        env["AUTOLABEL_SLOW_DOWN_S"] = str(args.slow_down)
    sp = start_serve(
        work / "data",
        args=[
            "--workers",
            str(args.workers),
            "--oracle",
            "--no-rerun",
            "--token",
            f"{TOKEN}=submit,review",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(work / "serve.log", "wb"),  # noqa: SIM115
        timeout_s=180,
    )
    serve, base = sp.proc, sp.base_url
    try:
        latencies, submitted, statuses = asyncio.run(_submit_all(base, logs))
        print(
            f"submit {args.scenes} at once: statuses {dict(statuses)}, latency {_pct_ms(latencies)}"
        )
        job_ids = {b["job"]["id"] for b in submitted}
        scene_ids = [b["scene"]["id"] for b in submitted]
        done = threading.Event()
        reads: Counter = Counter()
        recovered: list[float] = []
        made = [0]
        threads = []
        if args.kill_workers:
            state = work / "data" / "workers.json"
            threads = [
                threading.Thread(target=_reader, args=(base, scene_ids[0], done, reads)),
                threading.Thread(
                    target=lambda: made.__setitem__(
                        0, _inject(base, state, args.kill_workers, done, recovered)
                    )
                ),
            ]
            for t in threads:
                t.start()
        with httpx.Client(base_url=base, timeout=60) as c:
            try:
                jobs, drain_s = _drain(c, job_ids, args.drain_timeout)
            finally:
                done.set()
                for t in threads:
                    t.join()
            final = Counter(j["status"] for j in jobs.values())
            attempts = Counter(j["attempts"] for j in jobs.values())
            workers = Counter(j["worker"] for j in jobs.values())
            versions = Counter(c.get(f"/scenes/{s}/versions").json()["count"] for s in scene_ids)
        if args.kill_workers and made[0] < args.kill_workers:
            print(f"the queue drained after {made[0]} of {args.kill_workers} injections")
        print(
            f"drained in {drain_s:.1f} s ({len(jobs) / drain_s:.2f} jobs/s with {args.workers} workers): "
            f"final {dict(final)}, attempts {dict(attempts)}, per worker {dict(workers)}"
        )
        rerun = sum(n for a, n in attempts.items() if a != 1)
        twice = sum(n * (v - 1) for v, n in versions.items() if v > 1)
        lost = args.scenes - final.get("succeeded", 0)
        print(
            f"versions per scene {dict(versions)}; job ids unique: {len(job_ids) == len(submitted)}; "
            f"lost {lost}, labeled twice {twice}, re-run after a kill {rerun}"
        )
        if args.kill_workers:
            rec = np.asarray(recovered or [float("nan")])
            print(
                f"faults: {made[0]} worker SIGKILLs mid-job; killed job running again after "
                f"median {np.median(rec):.1f} s, max {rec.max():.1f} s ({len(rec)} measured); "
                f"reads meanwhile {dict(reads)}"
            )

        sid, jid = scene_ids[0], min(job_ids)
        paths = [
            f"/scenes/{sid}/map.geojson",
            f"/scenes/{sid}/map",
            f"/scenes/{sid}",
            f"/jobs/{jid}",
            f"/scenes/{sid}/versions",
        ]
        asyncio.run(_read_load(base, paths, clients=4, seconds=2.0))  # warm the caches and pools
        lat, errors = asyncio.run(
            _read_load(base, paths, clients=args.clients, seconds=args.read_seconds)
        )
        total = sum(len(v) for v in lat.values())
        print(
            f"reads: {args.clients} concurrent clients for {args.read_seconds:.0f} s, {total} ok "
            f"({total / args.read_seconds:.0f} req/s), errors {dict(errors) or 0}"
        )
        for key in sorted(lat):
            print(f"  GET {key}: {len(lat[key])} requests, {_pct_ms(lat[key])}")
        allv = [x for v in lat.values() for x in v]
        print(f"  all reads: {_pct_ms(allv)}")
    finally:
        stop(serve)
        shutil.rmtree(work, ignore_errors=True)
    print(f"cpu cores: {os.cpu_count()}, load average now: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
