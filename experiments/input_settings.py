"""Speed per keyframe of each input setting: LiDAR, camera, fused.

Simulates one scene log with LiDAR and the 6-camera rig (an unseen procedural map), then
labels it with each model given, one `autolabel label` process per model, in one run side by
side. Prints, per model, the pipeline's stages per keyframe (decode = reading + JPEG decoding,
bev = building the input, inference, vectorize, all wall ms on this machine) and the per-frame
mAP on that scene against its GT.

    .venv/bin/python experiments/input_settings.py --model runs/setting_lidar/model.pt \\
        --model runs/setting_camera/model.pt --model runs/setting_fused/model.pt [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

STAGES = ("decode", "bev", "inference", "vectorize")
SETS = ("0.5,1.0,1.5", "0.2,0.5,1.0")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "autolabel.cli", *args]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, action="append", required=True, help="repeatable")
    ap.add_argument("--map", default="procedural:1000", help="map of the simulated scene")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--lidar", default="av2")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1, help="OMP/torch threads of each run")
    ap.add_argument("--terrain", action="store_true", help="simulate with off-road terrain")
    args = ap.parse_args()

    env = {"OMP_NUM_THREADS": str(args.threads)}
    import os

    env = os.environ | env
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        subprocess.run(
            _cli("simulate", "--map", args.map, "--seconds", str(args.seconds), "--lidar",
                 args.lidar, "--seed", str(args.seed), "--cameras", "-o", str(logs), "--quiet",
                 *(["--terrain"] if args.terrain else [])),
            check=True, env=env,
        )  # fmt: skip
        log = next(logs.glob("*.mcap"))
        terrain = " with terrain" if args.terrain else ""
        print(
            f"scene {log.name}: {args.map}{terrain}, {args.seconds:g} s, {args.lidar} LiDAR + 6 cameras"
        )
        header = f"{'model':<22}{'input':<8}" + "".join(f"{s + ' ms':>14}" for s in STAGES)
        header += f"{'total ms':>10}" + "".join(f"{'mAP@{' + s + '}':>18}" for s in SETS)
        rows = []
        for i, model in enumerate(args.model):
            out = Path(tmp) / f"out{i}"
            subprocess.run(
                _cli("label", str(log), "--model", str(model), "-o", str(out), "--no-recording",
                     "--quiet"),
                check=True, env=env, stdout=subprocess.DEVNULL,
            )  # fmt: skip
            s = json.loads((out / "summary.json").read_text())
            n = s["keyframes"]
            t = s["timings_s"]
            name = model.parent.name if model.name == "model.pt" else model.name
            ms = [1000 * t.get(k, 0.0) / n for k in STAGES]
            pf = s.get("per_frame", {}).get("mAP", {})
            rows.append(
                f"{name:<22}{s['input']:<8}"
                + "".join(f"{v:>14.1f}" for v in ms)
                + f"{sum(ms):>10.1f}"
                + "".join(f"{pf.get(k, float('nan')):>18.3f}" for k in SETS)
            )
        print(f"{n} keyframes; wall ms per keyframe, {args.threads} thread(s) per run")
        print(header)
        print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
