"""`autolabel submit SCENE.mcap [--wait]`: upload a scene to the service over HTTP.

Prints the scene and job ids; with --wait follows the job with a progress bar and prints where
the GeoJSON is (and saves it with --out)."""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", type=Path, help="scene log (MCAP)")
    parser.add_argument(
        "--server", default=os.environ.get("AUTOLABEL_SERVER", "http://127.0.0.1:8000")
    )
    parser.add_argument(
        "--token",
        default=os.environ.get("AUTOLABEL_TOKEN"),
        help="bearer token with the submit scope (default: AUTOLABEL_TOKEN)",
    )
    parser.add_argument("--origin", help="LAT,LON[,ALT] overriding the log's geodetic origin")
    parser.add_argument(
        "--wait", action="store_true", help="wait for the job and print the GeoJSON location"
    )
    parser.add_argument(
        "--timeout", type=float, default=3600.0, help="seconds to wait (with --wait)"
    )
    parser.add_argument("--out", type=Path, help="with --wait: save the GeoJSON here")


def _origin(text: str | None) -> str | None:
    if not text:
        return None
    parts = [float(v) for v in text.split(",")]
    if len(parts) not in (2, 3):
        raise ValueError(f"--origin must be LAT,LON[,ALT], got {text!r}")
    return json.dumps(
        {"lat_deg": parts[0], "lon_deg": parts[1], "alt_m": parts[2] if len(parts) == 3 else 0.0}
    )


def _error(resp: Any) -> str:
    try:
        body = resp.json()
        return f"HTTP {resp.status_code}: {body.get('message', body)}"
    except ValueError:
        return f"HTTP {resp.status_code}: {resp.text[:200]}"


def run(args: argparse.Namespace) -> int:
    import httpx
    from tqdm import tqdm

    from autolabel.cli import UserError

    if not args.scene.is_file():
        raise FileNotFoundError(f"no such scene log: {args.scene}")
    headers = {"Authorization": f"Bearer {args.token}"} if args.token else {}
    data = {"name": args.scene.stem}
    if (origin := _origin(args.origin)) is not None:
        data["origin"] = origin
    base = args.server.rstrip("/")
    with httpx.Client(base_url=base, headers=headers, timeout=60.0) as client:
        size = args.scene.stat().st_size
        # The bar counts what was sent, all but the last chunk: it reaches 100% when the
        # service has taken the log (202), never on a refusal (401, 413...).
        with tqdm(total=size, unit="B", unit_scale=True, desc="upload") as bar:
            held = [0]

            def chunks() -> Iterator[bytes]:
                with open(args.scene, "rb") as f:
                    while chunk := f.read(1 << 20):
                        bar.update(held[0])
                        held[0] = len(chunk)
                        yield chunk

            # The raw body upload: streamed from disk, one write on the server.
            resp = client.post(
                "/scenes",
                content=chunks(),
                params=data,
                headers={"content-type": "application/octet-stream", "content-length": str(size)},
            )
            if resp.status_code == 202:
                bar.update(held[0])
            else:
                bar.set_postfix_str(f"refused: HTTP {resp.status_code}")
        if resp.status_code != 202:
            raise UserError(f"submit refused: {_error(resp)}")
        body = resp.json()
        scene_id, job_id = body["scene"]["id"], body["job"]["id"]
        print(f"scene {scene_id}, job {job_id}: {body['job']['status']}")
        if not args.wait:
            return 0
        deadline = time.monotonic() + args.timeout
        with tqdm(total=100, desc=f"job {job_id}", unit="%") as bar:
            while True:
                job = client.get(f"/jobs/{job_id}").json()
                bar.n = round(100 * float(job.get("progress", 0.0)))
                bar.set_postfix_str(str(job.get("stage", ""))[:40])
                bar.refresh()
                if job["status"] in ("succeeded", "failed", "cancelled"):
                    break
                if time.monotonic() > deadline:
                    raise UserError(
                        f"job {job_id} still {job['status']} after {args.timeout:.0f} s"
                    )
                time.sleep(0.5)
        if job["status"] != "succeeded":
            raise UserError(f"job {job_id} {job['status']}: {job.get('error')}")
        url = f"{base}/scenes/{scene_id}/map.geojson"
        print(f"job {job_id} succeeded; GeoJSON: {url}")
        if args.out is not None:
            geo = client.get(f"/scenes/{scene_id}/map.geojson")
            if geo.status_code != 200:
                raise UserError(f"GeoJSON download failed: {_error(geo)}")
            args.out.write_bytes(geo.content)
            print(f"saved {len(geo.json()['features'])} features to {args.out}")
    return 0
