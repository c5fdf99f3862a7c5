"""Per-class Chamfer AP (0.5/1.0/1.5 m, canonical order, raw scores) and the number of elements
drawn, per checkpoint, over the unseen drives of bench/review_loop.py.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python experiments/review_loop_per_class.py \
        autolabel/assets/polymap_default.pt runs/review_loop/data/artifacts/models/model-job-13.pt \
        --logs runs/review_loop/logs/median-08000.mcap,...
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoints", nargs="+", type=Path)
    ap.add_argument("--logs", required=True, help="comma-separated scene logs")
    args = ap.parse_args()

    import torch

    from autolabel.metrics import chamfer_ap
    from autolabel.model.checkpoint import load_checkpoint
    from autolabel.pipeline import LabelConfig, label_scene

    torch.set_num_threads(1)
    logs = [Path(p) for p in args.logs.split(",")]
    config = LabelConfig(write_recording=False, calibrated=False)
    for path in args.checkpoints:
        model = load_checkpoint(path)
        pred: dict[str, list] = {}
        gt: dict[str, list] = {}
        for log in logs:
            res = label_scene(log, model=model, config=config, out_dir=None)
            assert res.gt_frames is not None
            pred |= {f"{log.stem}/{t}": v for t, v in res.frames.items()}
            gt |= {f"{log.stem}/{t}": v for t, v in res.gt_frames.items()}
        per_class = chamfer_ap(pred, gt, canonical_order=True).to_dict()["class_ap"]["0.5,1.0,1.5"]
        drawn = sum(len(v) for v in pred.values())
        print(f"{path}: " + ", ".join(f"{k} {v:.3f}" for k, v in per_class.items())
              + f"; {drawn} elements drawn")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
