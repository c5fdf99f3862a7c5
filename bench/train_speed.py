"""Training-step time of the default model: batch 4 of 200 x 100 tiles, forward + matching and
losses on all 7 predictions + backward + AdamW step.

    .venv/bin/python bench/train_speed.py [--threads 1] [--batch 4] [--steps 5] [--data CACHE]
        [--ema DECAY]

Without --data the targets are synthetic (8 instances per tile: 5 thin dividers, 1 crossing,
2 boundary regions, like the simulated cache's average of 8.4). Prints wall and process-CPU
seconds per step; on a shared machine the CPU time at --threads 1 is the stable figure.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch


def _synthetic(batch: int, h: int, w: int, rng: np.random.Generator):
    bev = torch.randn(batch, 8, h, w)
    targets = []
    for _ in range(batch):
        masks = torch.zeros(8, h, w, dtype=torch.bool)
        for k in range(5):
            c = int(rng.integers(0, w - 2))
            masks[k, :, c : c + 2] = True
        masks[5, 80:100, 20:80] = True
        masks[6, :, :10] = True
        masks[7, :, 90:] = True
        targets.append({"labels": torch.tensor([0, 0, 0, 0, 0, 1, 2, 2]), "masks": masks})
    return bev, targets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--data", help="a training-sample cache to draw real batches from")
    ap.add_argument(
        "--ema",
        type=float,
        metavar="DECAY",
        help="also update a weight EMA each step (train --ema)",
    )
    args = ap.parse_args()

    from autolabel.dataset import Augmentation, SampleDataset, collate
    from autolabel.model.criterion import build_criterion
    from autolabel.model.polymap import ModelConfig, build_model
    from autolabel.train import WeightEma

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    ds = SampleDataset(args.data, augmentation=Augmentation()) if args.data else None
    model = build_model(ModelConfig(in_channels=ds.in_channels if ds else 8)).train()
    criterion = build_criterion(num_classes=3)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    ema = WeightEma(model, args.ema) if args.ema is not None else None
    wall, cpu = [], []
    for step in range(args.steps + 1):
        if ds is not None:
            idx = rng.choice(len(ds), size=args.batch, replace=False)
            bev, targets, _ = collate([ds[int(i)] for i in idx])
        else:
            bev, targets = _synthetic(args.batch, 200, 100, rng)
        t, c = time.perf_counter(), time.process_time()
        loss = criterion(model(bev), targets)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        if ema is not None:
            ema.update(model)
        if step > 0:  # the first step pays for allocator warm-up
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
    print(
        f"threads {args.threads}, batch {args.batch}, {args.steps} steps, "
        f"{'no EMA' if ema is None else f'EMA {args.ema}'}, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(
        f"s/step  wall median {statistics.median(wall):.2f} min {min(wall):.2f}   "
        f"cpu median {statistics.median(cpu):.2f}"
    )


if __name__ == "__main__":
    main()
