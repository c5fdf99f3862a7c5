"""`autolabel demo`: the README's main job, end to end on the embedded default.

Simulates a scene log, starts the service (`autolabel serve`: embedded PostgreSQL, migrations,
API, a worker) as a separate process, submits the log over HTTP, waits for the job, downloads the
GeoJSON and the Rerun recording, prints what was found and how it scores against the log's
embedded GT, and stops everything. Uses the shipped model when there is one, else the oracle.
"""

from __future__ import annotations

import argparse
import json
import secrets
import time
from pathlib import Path

from autolabel.cli import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("demo-output"), help="where everything goes")
    p.add_argument("--map", default="procedural:1000", help="map spec of the simulated scene")
    p.add_argument("--seconds", type=float, default=20.0, help="length of the simulated drive")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--model", type=Path, help="checkpoint (default: the shipped model, else oracle)"
    )
    p.add_argument("--oracle", action="store_true", help="label with the GT oracle, not the model")
    p.add_argument("--timeout", type=float, default=900.0, help="seconds to wait for the job")


def demo_serve_args(token: str, model: str | Path | None) -> list[str]:
    """`autolabel serve` arguments of the demo's service (model None: oracle labels). The token
    goes in as --token=VALUE: a random url-safe token starts with "-" one time in 64, and as a
    separate argument argparse would take it for an option."""
    out = ["--workers", "1", f"--token={token}=submit,review,admin"]
    out += ["--oracle"] if model is None else ["--checkpoint", str(Path(model).resolve())]
    return out


def run(args: argparse.Namespace) -> int:
    import httpx

    from autolabel.logs.simulated import write_simulated_log
    from autolabel.maps import load_world
    from autolabel.model.shipped import DEFAULT_MODEL
    from autolabel.service_process import ServiceStartError, free_port, serve_process, service_env

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    model = (
        None
        if args.oracle
        else (args.model or (DEFAULT_MODEL if DEFAULT_MODEL.is_file() else None))
    )
    if args.model is not None and not args.model.is_file():
        raise UserError(f"no model at {args.model}")

    t0 = time.perf_counter()
    log_path = out / "scene.mcap"
    print(f"[1/5] simulating {args.seconds:.0f} s through {args.map} -> {log_path}")
    write_simulated_log(
        load_world(args.map, seed=args.seed), log_path, seconds=args.seconds, seed=args.seed
    )

    token = secrets.token_urlsafe(16)
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    serve_args = demo_serve_args(token, model)
    print(
        f"[2/5] starting the service on {base} ({'model ' + Path(model).name if model else 'oracle labels'})"
    )
    # service_env(): the demo always runs on the embedded database
    service = serve_process(out / "service", args=serve_args, port=port, env=service_env())
    try:
        with (
            service,
            httpx.Client(
                base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=60.0
            ) as client,
        ):
            print(
                f"[3/5] submitting {log_path.name} ({log_path.stat().st_size / 1e6:.1f} MB) over HTTP"
            )
            with open(log_path, "rb") as f:
                resp = client.post(
                    "/scenes",
                    content=f.read(),
                    params={"name": log_path.stem},
                    headers={"content-type": "application/octet-stream"},
                )
            if resp.status_code != 202:
                raise UserError(f"submit refused: HTTP {resp.status_code}: {resp.text[:300]}")
            scene_id, job_id = resp.json()["scene"]["id"], resp.json()["job"]["id"]
            print(f"      scene {scene_id}, job {job_id}")
            deadline = time.monotonic() + args.timeout
            last = ""
            while True:
                job = client.get(f"/jobs/{job_id}").json()
                line = f"      job {job['status']} {100 * float(job.get('progress') or 0):.0f}% {job.get('stage') or ''}"
                if line != last:
                    print(line)
                    last = line
                if job["status"] in ("succeeded", "failed", "cancelled"):
                    break
                if time.monotonic() > deadline:
                    raise UserError(
                        f"job {job_id} still {job['status']} after {args.timeout:.0f} s"
                    )
                time.sleep(1.0)
            if job["status"] != "succeeded":
                raise UserError(f"job {job_id} {job['status']}: {job.get('error')}")

            print("[4/5] exporting the GeoJSON and the Rerun recording")
            geo = client.get(f"/scenes/{scene_id}/map.geojson")
            geo.raise_for_status()
            (out / "map.geojson").write_bytes(geo.content)
            rrd = client.get(f"/scenes/{scene_id}/recording.rrd")
            rrd.raise_for_status()
            (out / "recording.rrd").write_bytes(rrd.content)
            versions = client.get(f"/scenes/{scene_id}/versions").json()["versions"]
            print("[5/5] stopping the service")
    except ServiceStartError as e:
        raise UserError(str(e)) from None

    features = json.loads((out / "map.geojson").read_text())["features"]
    counts: dict[str, int] = {}
    for f in features:
        counts[f["properties"]["class"]] = counts.get(f["properties"]["class"], 0) + 1
    metrics = versions[-1]["metrics"] if versions else {}
    print(
        f"\nfound {len(features)} elements: "
        + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
    )
    if "scene" in metrics:
        for ts in ("0.5,1.0,1.5", "0.2,0.5,1.0"):
            print(
                f"mAP@{{{ts}}} against the log's GT: per frame {metrics['per_frame']['mAP'][ts]:.3f}, "
                f"fused scene {metrics['scene']['mAP'][ts]:.3f}"
            )
    print(f"\nGeoJSON   {out / 'map.geojson'}")
    print(
        f"recording {out / 'recording.rrd'}  (open with: .venv/bin/rerun {out / 'recording.rrd'})"
    )
    print(f"done in {time.perf_counter() - t0:.0f} s")
    return 0
