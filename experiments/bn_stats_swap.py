"""A fine-tune's weights with the base model's BatchNorm running statistics put back, scored
per frame (bench/review_loop.py's per_frame_map) on unseen drives and on the tuned ones: how
much of a fine-tune's loss on unseen drives the statistics carry.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python experiments/bn_stats_swap.py FINETUNE.pt \
        --unseen runs/review_diag/logs/unmarked-08000.mcap,runs/review_diag/logs/unmarked-08001.mcap \
        --tuned runs/review_diag/logs/unmarked-07000.mcap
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
    ap.add_argument("finetune", type=Path)
    ap.add_argument(
        "--base", type=Path, default=ROOT / "autolabel" / "assets" / "polymap_default.pt"
    )
    ap.add_argument("--unseen", required=True)
    ap.add_argument("--tuned", required=True)
    args = ap.parse_args()

    import torch

    from autolabel.model.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
    from autolabel.model.polymap import ModelConfig

    torch.set_num_threads(1)
    base, ft = read_checkpoint(args.base), read_checkpoint(args.finetune)
    state = dict(ft["state_dict"])
    stats = [
        k
        for k in base["state_dict"]
        if k.endswith(("running_mean", "running_var", "num_batches_tracked"))
    ]
    state |= {k: base["state_dict"][k] for k in stats}
    model = load_checkpoint(args.finetune)
    model.model.load_state_dict(state)
    out = args.finetune.with_name(args.finetune.stem + "-base-bn.pt")
    save_checkpoint(out, model.model, ModelConfig.from_dict(ft["config"]), meta=ft["meta"],
                    channels=ft["meta"]["channels"])  # fmt: skip
    unseen = [Path(p) for p in args.unseen.split(",")]
    tuned = [Path(p) for p in args.tuned.split(",")]
    print(f"{len(stats)} statistics put back: unseen {rl.per_frame_map(out, unseen):.3f}, "
          f"tuned {rl.per_frame_map(out, tuned):.3f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
