"""Which world style the shipped LiDAR model labels worst: per-frame mAP (Chamfer AP,
0.5/1.0/1.5 m, canonical order) pooled over drives of each style (bench/review_loop.py's
simulate and per_frame_map, the drives the bench's unseen set uses: seeds 8000, 8001, ...).

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python experiments/review_loop_styles.py \
        --styles median,unmarked,wide --drives 2 --seconds 15
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import review_loop as rl  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--styles", default="median,unmarked,wide")
    ap.add_argument("--drives", type=int, default=2)
    ap.add_argument("--seed", type=int, default=8000)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--work", type=Path, default=ROOT / "runs" / "review_diag")
    args = ap.parse_args()

    import torch

    from autolabel.model.shipped import shipped_model_path

    torch.set_num_threads(1)
    base = shipped_model_path("lidar")
    for style in args.styles.split(","):
        logs = [
            rl.simulate(style, args.seed + k, args.seconds, args.work / "logs")
            for k in range(args.drives)
        ]
        each = [rl.per_frame_map(base, [log]) for log in logs]
        print(f"{style:>9}: pooled {rl.per_frame_map(base, logs):.3f}, per drive "
              + ", ".join(f"{v:.3f}" for v in each), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
