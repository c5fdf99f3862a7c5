"""`autolabel train`: train the segmentation model on a training-sample cache."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        required=True,
        type=Path,
        help="training-sample cache (dir of .npz shards), or a mix file (*.json) listing caches",
    )
    parser.add_argument("--out", required=True, type=Path, help="run directory (checkpoints, logs)")
    parser.add_argument(
        "--val", type=Path, help="validation cache: IoU and Chamfer AP after each epoch"
    )
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--batch", type=int, default=4, help="batch size")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--warmup", type=int, default=100, help="linear warm-up steps")
    parser.add_argument("--max-steps", type=int, help="stop after this many optimizer steps")
    parser.add_argument(
        "--checkpoint-every", type=int, default=200, help="steps between last.pt writes"
    )
    parser.add_argument(
        "--epoch-checkpoints",
        type=int,
        default=1,
        metavar="N",
        help="keep epoch-NNN.pt every N epochs",
    )
    parser.add_argument(
        "--val-every", type=int, default=1, metavar="N", help="validate every N epochs"
    )
    parser.add_argument("--resume", action="store_true", help="continue from RUN_DIR/last.pt")
    parser.add_argument(
        "--init",
        type=Path,
        metavar="CHECKPOINT",
        help="start from these weights (fine-tuning): same model config and input channels",
    )
    parser.add_argument("--no-augment", action="store_true", help="train without augmentation")
    parser.add_argument(
        "--dilation",
        type=int,
        default=3,
        help="matcher dilation kernel in px at stride 2 (1 = off)",
    )
    parser.add_argument(
        "--divider-width",
        type=int,
        default=3,
        help="divider training-mask width in px, odd (1 = Algorithm 1's 1-px lines)",
    )
    parser.add_argument(
        "--boundary-mode",
        choices=("polygon", "polyline"),
        help="draw the GT masks again from the cache's GT vectors with boundaries as regions "
        "(Algorithm 1) or thin lines (the paper's ablation); default: the cache's masks",
    )
    parser.add_argument(
        "--semantic-weight",
        type=float,
        default=5.0,
        help="weight of the auxiliary dense per-class loss (0 = off)",
    )
    parser.add_argument(
        "--input",
        choices=("lidar", "camera", "fused"),
        help="train on this part of the cache (a fused cache holds all three; default: all of it)",
    )
    parser.add_argument(
        "--model-config", type=Path, help="JSON of ModelConfig fields (default: the ~5M model)"
    )
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's choice)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from autolabel.model.polymap import ModelConfig
    from autolabel.train import TrainConfig, train

    if args.threads:
        torch.set_num_threads(args.threads)
    model_cfg = None
    if args.model_config is not None:
        model_cfg = ModelConfig.from_dict(json.loads(args.model_config.read_text()))
    cfg = TrainConfig(
        data=args.data,
        out=args.out,
        val=args.val,
        epochs=args.epochs,
        batch_size=args.batch,
        lr=args.lr,
        warmup_steps=args.warmup,
        seed=args.seed,
        max_steps=args.max_steps,
        checkpoint_every=args.checkpoint_every,
        epoch_checkpoint_every=args.epoch_checkpoints,
        val_every=args.val_every,
        augment=not args.no_augment,
        dilation_px=args.dilation,
        divider_width_px=args.divider_width,
        boundary_mode=args.boundary_mode,
        semantic_weight=args.semantic_weight,
        input=args.input,
        model=model_cfg,
        init=args.init,
    )
    bar = tqdm(desc="train", unit="step", disable=args.no_progress)

    def on_step(info) -> None:
        bar.total = info.total_steps
        bar.set_postfix(
            epoch=info.epoch, loss=f"{info.loss:.3f}", lr=f"{info.lr:.2e}", refresh=False
        )
        bar.update(info.step - bar.n)

    try:
        result = train(cfg, resume=args.resume, on_step=on_step)
    finally:
        bar.close()
    summary = {
        "model": str(result.model_path),
        "model_version": result.model_version,
        "steps": result.steps,
        "seconds": round(result.seconds, 1),
        "last_loss": result.last_loss,
        "val": result.val,
    }
    print(json.dumps(summary, indent=2))
    return 0
