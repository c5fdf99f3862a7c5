"""`autolabel train`: train the segmentation model on a training-sample cache.

With `--from-reviews EXPORT...` (what `GET /scenes/{id}/review-export` gives) the reviewed
scenes become samples first (autolabel/review_samples.py) in RUN_DIR/reviews-cache; with
`--data` too, the run trains on RUN_DIR/MIX.json: the data once and the reviewed samples
`--reviews-repeat` times, a mix that `config.json` records with the scene versions.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        type=Path,
        help="training-sample cache (dir of .npz shards), or a mix file (*.json) listing caches",
    )
    parser.add_argument(
        "--from-reviews",
        nargs="+",
        type=Path,
        metavar="EXPORT",
        help="review exports (GET /scenes/{id}/review-export): their scenes' keyframes as "
        "samples, GT from the reviewed map, unobserved cells left out of the loss",
    )
    parser.add_argument(
        "--reviews-repeat",
        type=int,
        default=1,
        metavar="N",
        help="with --data and --from-reviews: the reviewed samples N times per epoch in the mix",
    )
    parser.add_argument(
        "--log",
        action="append",
        type=Path,
        default=[],
        metavar="PATH",
        help="with --from-reviews: the log of each export in order, where it is not at the "
        "export's stored path (checked by sha256)",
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
    parser.add_argument(
        "--schedule",
        choices=("poly", "cosine"),
        default="poly",
        help="learning-rate decay after the warm-up: Mask2Former's poly (power 0.9, the "
        "schedule of the shipped models) or half a cosine, both to 0 at the last step",
    )
    parser.add_argument(
        "--ema",
        type=float,
        metavar="DECAY",
        help="keep an exponential moving average of the weights with this decay (e.g. 0.999, "
        "an average over ~1,000 steps): model.pt and epoch-NNN.pt hold it, validation scores "
        "it, last.pt keeps both for --resume (default: off)",
    )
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


def _review_data(args: argparse.Namespace) -> Path:
    """Build RUN_DIR/reviews-cache from the exports; the path training reads (the cache, or
    RUN_DIR/MIX.json with --data)."""
    from autolabel.cli import UserError
    from autolabel.model_input import input_kind_of_channels
    from autolabel.review_samples import build_review_cache, load_export, reviewed_scene

    if args.log and len(args.log) != len(args.from_reviews):
        raise UserError(
            f"{len(args.log)} --log for {len(args.from_reviews)} exports: one per export"
        )
    if args.reviews_repeat < 1:
        raise UserError(f"--reviews-repeat must be >= 1, got {args.reviews_repeat}")
    kind = args.input
    if kind is None and args.init is not None:
        from autolabel.model.checkpoint import read_checkpoint

        channels = read_checkpoint(args.init).get("meta", {}).get("channels")
        kind = input_kind_of_channels(channels) if channels else None
    if kind is None and args.data is not None:
        from autolabel.datagen import cache_channels

        kind = input_kind_of_channels(cache_channels(args.data))
    kind = kind or "lidar"
    scenes = []
    for i, export_path in enumerate(args.from_reviews):
        try:
            export = load_export(export_path)
            scenes.append(
                reviewed_scene(
                    export,
                    log_path=args.log[i] if args.log else None,
                    base_dir=export_path.parent,
                )
            )
        except (ValueError, FileNotFoundError) as exc:
            raise UserError(str(exc)) from None
    cache = args.out / "reviews-cache"
    try:
        build_review_cache(scenes, cache, kind=kind)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    log.info("%d reviewed scenes -> %s (%s input)", len(scenes), cache, kind)
    if args.data is None:
        return cache
    mix = args.out / "MIX.json"
    parts = [
        {"path": str(args.data.resolve())},
        {"path": cache.name, "repeat": args.reviews_repeat},
    ]
    mix.write_text(json.dumps({"caches": parts}, indent=2) + "\n")
    return mix


def run(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from autolabel.cli import UserError
    from autolabel.model.polymap import ModelConfig
    from autolabel.train import TrainConfig, train

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.data is None and not args.from_reviews:
        raise UserError("give the training data: --data CACHE, --from-reviews EXPORT, or both")
    data = args.data
    if args.from_reviews:
        args.out.mkdir(parents=True, exist_ok=True)
        data = _review_data(args)
    model_cfg = None
    if args.model_config is not None:
        model_cfg = ModelConfig.from_dict(json.loads(args.model_config.read_text()))
    cfg = TrainConfig(
        data=data,
        out=args.out,
        val=args.val,
        epochs=args.epochs,
        batch_size=args.batch,
        lr=args.lr,
        warmup_steps=args.warmup,
        schedule=args.schedule,
        ema=args.ema,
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
