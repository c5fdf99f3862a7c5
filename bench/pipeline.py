"""Scene pipeline benchmark: per-stage seconds on a simulated scene, end-to-end time
over the log's duration, per-frame vs scene mAP, duplicate rate, and peak RSS on a short and a
long log (memory must not grow with the log's length).

    .venv/bin/python bench/pipeline.py [--model CKPT | --oracle] [--seconds 20 --long-seconds 120]
        [--variant "--window 1" --variant "--window 2 --moving drop"]

Each labeling run is a separate process (`autolabel label`), so its peak RSS is its own. With
`--variant` (label flags, repeatable) each log is labeled once per variant, side by side, and
the ratios to the first variant are printed.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "autolabel.cli", *args]


def simulate(out: Path, *, seconds: float, seed: int, map_spec: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    subprocess.run(
        _cli(
            "simulate",
            "--map",
            map_spec,
            "--seconds",
            str(seconds),
            "--seed",
            str(seed),
            "-o",
            str(out),
            "--quiet",
        ),
        check=True,
        cwd=ROOT,
    )
    return next(out.glob("*.mcap"))


class Run(NamedTuple):
    """One labeling run: its log ("short" / "long"), label flags, seconds simulated, process
    wall time, peak RSS and summary.json."""

    name: str
    variant: str
    secs: float
    wall: float
    rss_mib: float
    summary: dict


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path)
    ap.add_argument("--oracle", action="store_true")
    ap.add_argument("--map", default="procedural:7")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--long-seconds", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--work", type=Path, help="keep logs and outputs here (default: a temp dir)")
    ap.add_argument(
        "--variant",
        action="append",
        help="label flags of one run, e.g. '--window 1' (repeatable; default: label's defaults)",
    )
    args = ap.parse_args()
    extra = ["--oracle"] if args.oracle else (["--model", str(args.model)] if args.model else [])
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_pipeline_"))

    # Each labeling run is wrapped in its own interpreter that reports its child's peak RSS
    # (RUSAGE_CHILDREN's ru_maxrss is a running max over all children of one process).
    rows = []
    variants = args.variant or [""]
    for name, secs in (("short", args.seconds), ("long", args.long_seconds)):
        log = simulate(work / f"log_{name}", seconds=secs, seed=args.seed, map_spec=args.map)
        for k, variant in enumerate(variants):
            out = work / f"out_{name}_{k}"
            peak_cmd = [
                sys.executable,
                "-c",
                (
                    "import resource,subprocess,sys;"
                    "subprocess.run(sys.argv[1:],check=True,stdout=subprocess.DEVNULL);"
                    "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)"
                ),
                *_cli("label", str(log), "-o", str(out), "--quiet", *extra, *shlex.split(variant)),
            ]
            t0 = time.perf_counter()
            res = subprocess.run(peak_cmd, check=True, capture_output=True, text=True, cwd=ROOT)
            wall = time.perf_counter() - t0
            summary = json.loads((out / "summary.json").read_text())
            rss_mib = int(res.stdout.strip().splitlines()[-1]) / 1024
            rows.append(Run(name, variant, secs, wall, rss_mib, summary))

    print(
        f"map {args.map}, seed {args.seed}, {'oracle' if args.oracle else 'model ' + str(args.model or 'default')}"
    )
    for name, variant, _secs, wall, rss, s in rows:
        moving = "dropped" if s.get("lidar_drop_moving") else "kept"
        print(
            f"\n[{name}] {variant or 'label defaults'}: log {s['duration_s']:.1f} s, {s['keyframes']} keyframes, "
            f"LiDAR window +-{s['lidar_window_s']:g} s, moving objects {moving}"
        )
        print(f"{'stage':<14}{'seconds':>9}{'ms/keyframe':>13}")
        for stage, v in s["timings_s"].items():
            print(f"{stage:<14}{v:>9.2f}{1000 * v / max(s['keyframes'], 1):>13.1f}")
        print(
            f"{'label total':<14}{s['total_s']:>9.2f}   = {s['total_s'] / s['duration_s']:.2f} x the log's duration"
        )
        print(f"{'process wall':<14}{wall:>9.2f}   (with interpreter start-up and model load)")
        print(f"peak RSS {rss:.0f} MiB")
        if "scene" in s:
            for ts in ("0.5,1.0,1.5", "0.2,0.5,1.0"):
                print(
                    f"mAP@{{{ts}}}: per frame {s['per_frame']['mAP'][ts]:.3f}, scene {s['scene']['mAP'][ts]:.3f}"
                )
            print(f"duplicate rate {s['scene']['duplicate_rate']:.4f}; counts {s['counts']}")
    n = len(variants)
    for short, long_ in zip(rows[:n], rows[n:], strict=True):
        print(
            f"\n{short.variant or 'label defaults'}: peak RSS long/short "
            f"{long_.rss_mib / short.rss_mib:.2f} ({long_.secs / short.secs:.0f}x the duration)"
        )
    for k in range(1, n):
        for r0, r1 in ((rows[0], rows[k]), (rows[n], rows[n + k])):
            s0, s1 = r0.summary, r1.summary
            bev0, bev1 = s0["timings_s"].get("bev", 0), s1["timings_s"].get("bev", 0)
            print(
                f"[{r0.name}] {r1.variant!r} / {r0.variant or 'label defaults'!r}: "
                f"label total {s1['total_s'] / s0['total_s']:.2f}x, BEV {bev1 / max(bev0, 1e-9):.2f}x, "
                f"peak RSS {r1.rss_mib / r0.rss_mib:.2f}x"
            )
    print(f"work dir: {work}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
