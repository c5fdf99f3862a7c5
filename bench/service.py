"""Service overhead and GeoJSON latency. Prints its figures.

1. Submit -> GeoJSON for one scene through `autolabel serve` (embedded PostgreSQL, one worker
   process, HTTP on loopback) vs `label_scene` called directly on the same scene, both warm
   (the worker has labeled one scene before; the direct call runs twice and the second counts),
   and vs `autolabel label` run as a user runs it (a fresh process: the baseline).
   Ratio = service / autolabel label (aim <= 1.2), and service / warm direct call (stricter),
   with the warm service run broken down (read, upload, queue, label, store, seen, GET).
2. GET /scenes/{id}/map.geojson latency p50 / p99 under 50 concurrent clients (aim p99 <= 50 ms),
   then the same with the body's ETag in If-None-Match (304s: what polling clients cost).
3. Review -> changed body: after each of 20 reviews through the API, fresh-connection GETs with
   the old ETag until one answers 200 (with --api-workers 2 they land on either process: the
   other one sees the review once PostgreSQL's NOTIFY reached it).

    .venv/bin/python bench/service.py [--seconds 10] [--requests 1000] [--concurrency 50]
        [--api-workers 1]

The load generator shares the machine's cores with the server; say so with the figures.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from autolabel.service_process import service_env, start_serve, stop

TOKEN = "bench-token"
# GET /jobs/{id} this often while a job runs: at 20 ms the polling (API + PostgreSQL on the
# same 2 cores) slowed the labeling itself by ~20 %; `autolabel submit --wait` polls at 0.5 s
POLL_S = 0.1


def _simulate(out: Path, seconds: float, seed: int) -> Path:
    exe = str(Path(sys.executable).parent / "autolabel")
    subprocess.run(
        [
            exe,
            "simulate",
            "--map",
            f"procedural:{seed}",
            "--seconds",
            str(seconds),
            "--seed",
            str(seed),
            "-o",
            str(out),
            "--quiet",
        ],
        check=True,
    )
    return sorted(out.glob("*.mcap"))[0]


def _direct_s(log: Path, work: Path) -> float:
    from autolabel.pipeline import LabelConfig, label_scene

    label_scene(log, model=None, config=LabelConfig(oracle=True), out_dir=work / "warm")
    t0 = time.perf_counter()
    label_scene(log, model=None, config=LabelConfig(oracle=True), out_dir=work / "direct")
    return time.perf_counter() - t0


def _cli_label_s(log: Path, work: Path) -> float:
    """`autolabel label` on the scene (oracle, recording written): the baseline, a
    fresh process each time as a user runs it."""
    exe = str(Path(sys.executable).parent / "autolabel")
    t0 = time.perf_counter()
    subprocess.run(
        [exe, "label", str(log), "--oracle", "-o", str(work / "cli"), "--quiet"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def _submit_to_geojson_s(
    client: httpx.Client, log: Path, *, by_uri: bool = False
) -> tuple[float, int, dict[str, float]]:
    """Submit -> GeoJSON through the API: (seconds, scene id, where the seconds went).

    The parts, on one clock (the server's timestamps are PostgreSQL's now(), the time its
    transaction began, on this machine): read = reading the log to send; post = the upload
    until the 202 (HTTP, sha256, disk, MCAP check, enqueue); queue = job created -> a worker
    marks it running; label = label_scene inside the worker (its summary's total_s); store =
    the rest of the run until the results transaction begins (finished_at); seen = that
    transaction (version, elements, commit) + this client's next poll (every POLL_S);
    geojson = the GET."""
    t0 = time.time()
    if by_uri:
        t_read = time.time()
        resp = client.post("/scenes", json={"uri": str(log), "name": log.stem})
    else:
        body = log.read_bytes()
        t_read = time.time()
        resp = client.post(
            "/scenes",
            content=body,
            params={"name": log.stem},
            headers={"content-type": "application/octet-stream"},
        )
    resp.raise_for_status()
    t_post = time.time()
    job_id, scene_id = resp.json()["job"]["id"], resp.json()["scene"]["id"]
    while True:
        job = client.get(f"/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(POLL_S)
    t_seen = time.time()
    if job["status"] != "succeeded":
        raise RuntimeError(f"job {job_id} {job['status']}: {job['error']}")
    client.get(f"/scenes/{scene_id}/map.geojson").raise_for_status()
    t_end = time.time()
    version = client.get(f"/scenes/{scene_id}/versions").json()["versions"][-1]

    def ts(key: str) -> float:
        return dt.datetime.fromisoformat(job[key]).timestamp()

    label = float(version["summary"].get("total_s", version["timings"].get("total_s", 0.0)))
    created, started, finished = ts("created_at"), ts("started_at"), ts("finished_at")
    parts = {
        "read": t_read - t0,
        "post": t_post - t_read,
        "queue": started - created,
        "label": label,
        "store": finished - started - label,
        "seen": t_seen - finished,
        "geojson": t_end - t_seen,
    }
    return t_end - t0, scene_id, parts


async def _load(
    base: str, path: str, *, requests: int, concurrency: int, etag: str | None = None
) -> tuple[np.ndarray, int]:
    """`concurrency` keep-alive connections sending GETs back to back; latencies [requests] s.
    With `etag`: sent as If-None-Match, and 304 is the expected answer.

    A bare asyncio HTTP/1.1 client: a heavier one (httpx) would take the CPU this measures.
    """
    host, port = base.removeprefix("http://").split(":")
    extra = f"If-None-Match: {etag}\r\n" if etag else ""
    request = f"GET {path} HTTP/1.1\r\nHost: {host}\r\n{extra}\r\n".encode()
    ok = b"HTTP/1.1 304" if etag else b"HTTP/1.1 200"
    latencies: list[float] = []
    errors = [0]
    todo = iter(range(requests))

    async def one_connection() -> None:
        reader, writer = await asyncio.open_connection(host, int(port))
        try:
            for _ in todo:
                t0 = time.perf_counter()
                writer.write(request)
                head = await reader.readuntil(b"\r\n\r\n")
                length = 0
                for line in head.split(b"\r\n"):
                    if line.lower().startswith(b"content-length:"):
                        length = int(line.split(b":")[1])
                await reader.readexactly(length)
                if not head.startswith(ok):
                    errors[0] += 1
                    continue
                latencies.append(time.perf_counter() - t0)
        finally:
            writer.close()

    await asyncio.gather(*(one_connection() for _ in range(concurrency)))
    return np.asarray(latencies), errors[0]


def _review_to_new_body(base: str, scene_id: int, path: str, etag: str, reviews: int = 20) -> None:
    """Seconds from a review's 201 to the first fresh-connection GET showing a new body."""
    auth = {"Authorization": f"Bearer {TOKEN}"}
    ids = [
        e["id"] for e in httpx.get(f"{base}/scenes/{scene_id}/map", timeout=10).json()["elements"]
    ]
    waits, polls = [], []
    for i in range(reviews):
        decision = "reject" if i % 2 == 0 else "accept"
        r = httpx.post(
            f"{base}/elements/{ids[0]}/review",
            json={"decision": decision},
            headers=auth,
            timeout=10,
        )
        r.raise_for_status()
        t0, n = time.perf_counter(), 0
        while True:
            n += 1
            got = httpx.get(base + path, headers={"If-None-Match": etag}, timeout=10)
            if got.status_code == 200 and got.headers["etag"] != etag:
                etag = got.headers["etag"]
                break
            if time.perf_counter() - t0 > 5:
                raise RuntimeError(f"review {i}: still the old body after 5 s")
        waits.append(time.perf_counter() - t0)
        polls.append(n)
    w50, wmax = np.percentile(waits, 50) * 1000, max(waits) * 1000
    stale = sum(p > 1 for p in polls)
    print(
        f"review -> new body: {stale} of {reviews} first fresh-connection GETs after the 201 "
        f"still had the old body; 201 -> new body p50 {w50:.1f} ms, max {wmax:.1f} ms "
        "(one new httpx connection + GET each)"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the simulated scene")
    ap.add_argument("--requests", type=int, default=1000)
    ap.add_argument("--concurrency", type=int, default=50)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument(
        "--api-workers", type=int, default=1, help="API processes (serve --api-workers)"
    )
    ap.add_argument(
        "--geojson-only", action="store_true", help="one scene, no overhead ratio (parts 2-3 only)"
    )
    args = ap.parse_args()

    work = Path(tempfile.mkdtemp(prefix="bench-service-"))
    work.chmod(0o755)  # the embedded PostgreSQL runs as its own user when we are root
    n_logs = 1 if args.geojson_only else 2
    logs = [_simulate(work / f"scene{i}", args.seconds, args.seed + i) for i in range(n_logs)]
    print(
        f"scene: {logs[-1].name}, {args.seconds:.0f} s drive, {logs[-1].stat().st_size / 1e6:.1f} MB"
    )
    if not args.geojson_only:
        direct = _direct_s(logs[1], work)
        print(f"direct label_scene (oracle, warm): {direct:.2f} s")
        cli = _cli_label_s(logs[1], work)
        print(f"autolabel label --oracle (a fresh process): {cli:.2f} s")

    sp = start_serve(
        work / "data",
        args=[
            "--workers",
            "1",
            "--oracle",
            *(["--api-workers", str(args.api_workers)] if args.api_workers > 1 else []),
            "--token",
            f"{TOKEN}=submit,review",
            "--allowed-root",
            str(work),
        ],
        env=service_env(keep_settings=False),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        timeout_s=180,
    )
    serve, base = sp.proc, sp.base_url
    try:
        print(f"serve up (embedded PG + migrations + API): {sp.startup_s:.1f} s")
        with httpx.Client(
            base_url=base, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=120
        ) as c:
            warm, scene_id, _ = _submit_to_geojson_s(c, logs[0])  # the first job loads kernels
            if not args.geojson_only:
                service, scene_id, parts = _submit_to_geojson_s(c, logs[1])
                by_uri, _, uri_parts = _submit_to_geojson_s(c, logs[1], by_uri=True)
        if not args.geojson_only:
            print(
                f"service submit -> GeoJSON: first (cold worker) {warm:.2f} s, warm {service:.2f} s"
            )
            print(
                f"overhead ratio service / autolabel label: {service / cli:.2f} (the "
                f"measure, aim <= 1.2); service / warm label_scene call: {service / direct:.2f}"
            )
            print(
                "  where the warm run's seconds went: "
                + ", ".join(f"{k} {v:.3f}" for k, v in parts.items())
                + f" (created_at -> post's reply overlaps: sum {sum(parts.values()):.2f} s)"
            )
            print(
                f"the same scene submitted by {{'uri'}} (no upload): {by_uri:.2f} s, ratio "
                f"{by_uri / cli:.2f} / {by_uri / direct:.2f}; "
                + ", ".join(f"{k} {v:.3f}" for k, v in uri_parts.items())
            )

        path = f"/scenes/{scene_id}/map.geojson"
        n_features = len(httpx.get(base + path, timeout=10).json()["features"])
        asyncio.run(_load(base, path, requests=100, concurrency=args.concurrency))  # warm-up
        with httpx.Client(base_url=base, timeout=30) as c:
            seq = []
            for _ in range(200):
                t0 = time.perf_counter()
                c.get(path).raise_for_status()
                seq.append(time.perf_counter() - t0)
        s50, s99 = np.percentile(seq, [50, 99]) * 1000
        print(f"GET map.geojson one at a time (200 requests): p50 {s50:.1f} ms, p99 {s99:.1f} ms")
        load0 = os.getloadavg()[0]
        lat, errors = asyncio.run(
            _load(base, path, requests=args.requests, concurrency=args.concurrency)
        )
        p50, p99 = np.percentile(lat, [50, 99]) * 1000
        print(
            f"GET map.geojson ({n_features} features), {args.requests} requests, "
            f"{args.concurrency} concurrent, {args.api_workers} API process(es): p50 {p50:.1f} ms, "
            f"p99 {p99:.1f} ms, {len(lat) / lat.sum() * args.concurrency:.0f} req/s, {errors} errors "
            f"(aim p99 <= 50 ms); load average {load0:.1f} -> {os.getloadavg()[0]:.1f}"
        )
        etag = httpx.get(base + path, timeout=10).headers.get("etag")
        if etag:
            lat, errors = asyncio.run(
                _load(base, path, requests=args.requests, concurrency=args.concurrency, etag=etag)
            )
            p50, p99 = np.percentile(lat, [50, 99]) * 1000
            print(
                f"GET map.geojson If-None-Match (304), {args.concurrency} concurrent: "
                f"p50 {p50:.1f} ms, p99 {p99:.1f} ms, "
                f"{len(lat) / lat.sum() * args.concurrency:.0f} req/s, {errors} errors"
            )
            _review_to_new_body(base, scene_id, path, etag)
    finally:
        stop(serve)
        shutil.rmtree(work, ignore_errors=True)
    print(f"cpu cores: {os.cpu_count()}, load average now: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
