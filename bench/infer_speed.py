"""Inference speed of the segmentation model: ms per 200 x 100 tile at batch 8, forward only,
forward + postprocess (masks, classes, scores), and predict_instances as labeling calls it,
without and with the test-time flip (two forward passes and the merge). Vectorization is timed
separately (bench/trace_speed.py). With --val the tiles are a cache's first keyframes (a
trained model finds realistic instances there), else random input.

    .venv/bin/python bench/infer_speed.py [--threads 2] [--batch 8] [--repeats 10] [--model M.pt]
        [--val CACHE]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--model", help="checkpoint (default: an untrained default-size model)")
    ap.add_argument("--val", help="sample cache whose first --batch keyframes are the input")
    args = ap.parse_args()

    from autolabel.grid import BevGrid
    from autolabel.model.checkpoint import load_checkpoint
    from autolabel.model.polymap import ModelConfig, build_model, count_parameters
    from autolabel.predict import postprocess, predict_instances

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.model:
        loaded = load_checkpoint(args.model)
        model, cfg = loaded.model, loaded.config
    else:
        cfg = ModelConfig()
        model = build_model(cfg).eval()
    grid = BevGrid()
    x = torch.randn(args.batch, cfg.in_channels, *grid.shape)
    if args.val:
        import itertools

        import numpy as np

        from autolabel.dataset import iter_samples

        tiles = [s.bev for s in itertools.islice(iter_samples(args.val), args.batch)]
        if len(tiles) < args.batch:
            raise SystemExit(f"{args.val}: fewer than {args.batch} keyframes")
        x = torch.as_tensor(np.stack(tiles))

    def timed(fn) -> tuple[list[float], list[float]]:
        """Wall and process-CPU ms per tile. On a shared machine the CPU time at --threads 1 is
        the figure that other people's load does not inflate (an idle core's wall time)."""
        with torch.inference_mode():
            fn()  # warm-up
            wall, cpu = [], []
            for _ in range(args.repeats):
                t, c = time.perf_counter(), time.process_time()
                fn()
                wall.append((time.perf_counter() - t) * 1000 / args.batch)
                cpu.append((time.process_time() - c) * 1000 / args.batch)
        return wall, cpu

    fwd = timed(lambda: model(x))
    full = timed(lambda: postprocess(model(x)[-1], grid.shape, score_threshold=0.0))
    label = timed(lambda: predict_instances(model, x, batch_size=args.batch))
    flip = timed(lambda: predict_instances(model, x, batch_size=args.batch, flip_tta=True))
    print(
        f"model: {count_parameters(model) / 1e6:.2f} M parameters, {cfg.decoder_layers} decoder layers"
    )
    print(
        f"threads {args.threads}, batch {args.batch}, tile {grid.shape[0]} x {grid.shape[1]}, {args.repeats} repeats"
    )
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    rows = (
        ("forward", fwd),
        ("forward + postprocess (all queries)", full),
        ("predict_instances (score > 0.5)", label),
        ("predict_instances, flip_tta", flip),
    )
    for name, (wall, cpu) in rows:
        print(
            f"{name:<36} wall median {statistics.median(wall):6.1f} min {min(wall):6.1f}"
            f"   cpu median {statistics.median(cpu):6.1f} ms/tile"
        )


if __name__ == "__main__":
    main()
