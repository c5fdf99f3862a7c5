"""The training loop: fixed seed, periodic checkpoints, exact resume, a validation pass.

Everything a run writes lives in its RUN_DIR:
  config.json     the TrainConfig and ModelConfig of the run (and, training on a mix file, the
                  caches it listed; and the reviewed scene versions of its caches' scenes.json)
  last.pt         model + optimizer + schedule + position (+ the EMA weights, with `ema`),
                  rewritten every `checkpoint_every` steps and at each epoch end (atomic
                  rename: a killed run resumes from it)
  epoch-NNN.pt    the model after epoch NNN (no optimizer state), every epoch_checkpoint_every
  model.pt        the final model, what `--model` takes
  log.jsonl       one line per `log_every` steps and per validation pass
With `ema` (a decay, e.g. 0.999) the run keeps an exponential moving average of its weights
(WeightEma): epoch-NNN.pt and model.pt hold the averaged weights and validation scores them;
last.pt holds the raw weights and the average, so a resumed run continues both exactly.
The batch order of epoch e is a permutation seeded by (seed, e), and each sample's
augmentation by (seed, e, index), so a resumed run sees exactly the batches of an
uninterrupted one.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from autolabel.dataset import (
    MIX_SUFFIX,
    Augmentation,
    SampleDataset,
    TrainSample,
    cache_scene_versions,
    collate,
    iter_samples,
    mix_parts,
    select_channels,
)
from autolabel.grid import CLASSES, BevGrid
from autolabel.model.checkpoint import read_checkpoint, save_checkpoint
from autolabel.model.criterion import build_criterion
from autolabel.model.polymap import ModelConfig, PolyMapModel, build_model
from autolabel.model_input import (
    INPUT_CHANNELS,
    INPUT_KINDS,
    InputKind,
    channel_indices,
    input_kind_of_channels,
)
from autolabel.predict import TileInstances, predict_instances
from autolabel.tracing.vectorize import (
    VectorizeOptions,
    options_for_boundary_mode,
    vectorize_instances,
)

log = logging.getLogger(__name__)

# the learning-rate decay after the linear warm-up (lr_factor): "poly" is Mask2Former's (power
# 0.9), the schedule of every shipped model; "cosine" is half a cosine down to 0
SCHEDULES = ("poly", "cosine")


@dataclass(frozen=True)
class TrainConfig:
    data: Path
    out: Path
    val: Path | None = None
    epochs: int = 10
    batch_size: int = 4
    lr: float = 3e-4
    weight_decay: float = 0.05
    warmup_steps: int = 100
    grad_clip: float = 1.0
    seed: int = 0
    max_steps: int | None = None  # stop after this many optimizer steps in total
    checkpoint_every: int = 200
    epoch_checkpoint_every: int = 1  # keep epoch-NNN.pt every this many epochs (20 MB each)
    log_every: int = 10
    val_every: int = 1  # run the validation pass every this many epochs (and after the last step)
    augment: bool = True
    dilation_px: int = 3  # the matcher's dilation (paper Sec. 3.1.2); 1 = plain Mask2Former
    divider_width_px: int = 3  # training targets only (dataset.widen_dividers); 1 = Algorithm 1
    # None: the cache's masks; "polygon" | "polyline": drawn again from the GT vectors in that
    # mode (the paper's ablation; a polyline model's boundaries are vectorized as lines)
    boundary_mode: str | None = None
    semantic_weight: float = 5.0  # the auxiliary dense loss, when the model has the head
    val_score_threshold: float = 0.5
    # lidar | camera | fused: train on that part of the cache; None: all of its channels
    input: InputKind | None = None
    model: ModelConfig | None = None  # None: the default sizes with the data's channel count
    # start from these weights (fine-tuning; a --resume from out/last.pt takes precedence):
    # a checkpoint of the same model config and input channels
    init: Path | None = None
    schedule: str = "poly"  # the decay after the warm-up, one of SCHEDULES
    # the decay of a weight EMA (WeightEma), e.g. 0.999: an average over the last ~1/(1 - ema)
    # steps is what model.pt holds and validation scores; None: the raw weights
    ema: float | None = None
    # BatchNorm layers keep the running statistics they start with (--init's) and normalise
    # with them in training too: a fine-tune on a few drives at batch 2 would otherwise replace
    # them with those drives' (set_train_mode)
    freeze_norm_stats: bool = False
    grid: BevGrid = field(default_factory=BevGrid)

    def __post_init__(self) -> None:
        for name in (
            "epochs",
            "batch_size",
            "checkpoint_every",
            "epoch_checkpoint_every",
            "log_every",
            "val_every",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.max_steps is not None and self.max_steps < 0:
            raise ValueError(f"max_steps must be >= 0, got {self.max_steps}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if self.divider_width_px < 1 or self.divider_width_px % 2 == 0:
            raise ValueError(f"divider_width_px must be odd and >= 1, got {self.divider_width_px}")
        if self.input is not None and self.input not in INPUT_KINDS:
            raise ValueError(f"input must be one of {INPUT_KINDS}, got {self.input!r}")
        if not self.semantic_weight >= 0:
            raise ValueError(f"semantic_weight must be >= 0, got {self.semantic_weight}")
        options_for_boundary_mode(self.boundary_mode)  # ValueError names a bad one
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.ema is not None and not 0.0 < self.ema < 1.0:
            raise ValueError(f"ema must be a decay in (0, 1), e.g. 0.999, got {self.ema}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["data"], d["out"] = str(self.data), str(self.out)
        d["val"] = None if self.val is None else str(self.val)
        d["init"] = None if self.init is None else str(self.init)
        d["model"] = None if self.model is None else self.model.to_dict()
        return d


@dataclass(frozen=True)
class StepInfo:
    """What the progress callback sees after each optimizer step."""

    step: int  # optimizer steps done in total
    total_steps: int
    epoch: int
    loss: float
    lr: float


@dataclass(frozen=True)
class TrainResult:
    model_path: Path
    model_version: str
    steps: int
    seconds: float
    last_loss: float | None
    val: dict[str, Any] | None


def finetune_config(
    base: Path, *, data: Path, out: Path, max_steps: int, batch_size: int, lr: float
) -> TrainConfig:
    """The recipe of a fine-tune from checkpoint `base` (the service's fine-tune job and
    `bench/review_loop.py`): the targets and matching the base model was trained with (its
    checkpoint's meta: dilation, divider width, boundary mode), `max_steps` optimizer steps
    with a warm-up of a tenth of them (at most 100), checkpoints every quarter, and BatchNorm's
    running statistics kept (`freeze_norm_stats`)."""
    meta = read_checkpoint(base).get("meta", {})
    return TrainConfig(
        dilation_px=int(meta.get("dilation_px", 3)),
        divider_width_px=int(meta.get("divider_width_px", 3)),
        # reviewed samples are drawn in polygon mode; a polyline model's are drawn again
        boundary_mode=None
        if meta.get("boundary_mode", "polygon") == "polygon"
        else meta["boundary_mode"],
        data=data,
        out=out,
        init=base,
        epochs=max_steps,  # max_steps bounds it
        max_steps=max_steps,
        batch_size=batch_size,
        lr=lr,
        warmup_steps=max(1, min(100, max_steps // 10)),
        checkpoint_every=max(1, min(50, max_steps // 4)),
        log_every=max(1, min(10, max_steps)),
        # a few drives at batch 2 would make BatchNorm's statistics those drives' (5 median
        # drives, 150 steps: unseen drives 0.332 -> 0.387 per frame frozen,
        # docs/experiments/2026-12-24-review-loop.md)
        freeze_norm_stats=True,
    )


def set_train_mode(model: torch.nn.Module, *, freeze_norm_stats: bool) -> None:
    """Training mode; with `freeze_norm_stats` the BatchNorm layers stay in eval mode (their
    running statistics are used and not updated; their affine weights still train)."""
    model.train()
    if freeze_norm_stats:
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.eval()


def lr_factor(step: int, *, warmup_steps: int, total_steps: int, schedule: str = "poly") -> float:
    """Linear warm-up, then a decay to 0 at total_steps: Mask2Former's poly (power 0.9), or
    half a cosine."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    frac = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    if schedule == "cosine":
        return 0.5 * (1.0 + math.cos(math.pi * frac))
    if schedule != "poly":
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    return (1.0 - frac) ** 0.9


class WeightEma:
    """An exponential moving average of a model's weights: after each optimizer step every
    floating-point entry of the state dict (parameters and BatchNorm statistics) moves to
    decay * average + (1 - decay) * current; integer buffers (BatchNorm's batch count) are
    copied. It starts at the model's weights when created (the --init model, or the fresh one)."""

    def __init__(self, model: PolyMapModel, decay: float) -> None:
        self.decay = decay
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: PolyMapModel) -> None:
        current = model.state_dict()
        for name, avg in self.model.state_dict().items():
            if avg.is_floating_point():
                avg.lerp_(current[name], 1.0 - self.decay)
            else:
                avg.copy_(current[name])


def sweep_counts(counts: Sequence[int | None]) -> dict[str, Any] | None:
    """What the training samples' LiDAR sweep counts were (TrainSample.num_sweeps; None
    where a sample does not record it): min, median, max and the share of 1 to 5 sweeps, over
    the samples that record one (and how many do); None where none does."""
    known = np.array([c for c in counts if c is not None])
    if not len(known):
        return None
    return {
        "samples": len(known),
        "min": int(known.min()),
        "median": float(np.median(known)),
        "max": int(known.max()),
        "share_1_to_5": float(((known >= 1) & (known <= 5)).mean()),
    }


def _check_init(
    path: Path, payload: dict[str, Any], model_cfg: ModelConfig, channels: Sequence[str]
) -> None:
    """A fine-tuning start must be the same model reading the same channels."""
    if ModelConfig.from_dict(payload["config"]) != model_cfg:
        raise ValueError(f"--init {path} holds a different model config than this run")
    have = payload.get("meta", {}).get("channels")
    if have is not None and tuple(have) != tuple(channels):
        raise ValueError(
            f"--init {path} reads the channels {tuple(have)}, this run's data gives {tuple(channels)}"
        )


def train(
    cfg: TrainConfig, *, resume: bool = False, on_step: Callable[[StepInfo], None] | None = None
) -> TrainResult:
    """Train on the cache at cfg.data; with resume, continue from cfg.out/last.pt if present."""
    t0 = time.perf_counter()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    from autolabel.datagen import (
        cache_bev_config,
        cache_channels,
        cache_road_surface,
        cache_window_range,
    )

    # the channels stored in every checkpoint: labeling builds these
    cache = cache_channels(cfg.data)
    lidar_input = cache_bev_config(cfg.data)
    window_range = cache_window_range(cfg.data)
    parts = mix_parts(cfg.data)
    # which road surfaces the samples' heights are above (bev.ROAD_SURFACE; a mix may hold two)
    surfaces = sorted({cache_road_surface(part) for part, _ in parts})
    # a mix file can change after the run: record the caches it listed then
    data_mix = None
    if Path(cfg.data).suffix == MIX_SUFFIX:
        data_mix = [[str(part), repeat] for part, repeat in parts]
    # reviewed scenes (autolabel/review_samples.py): which scene versions the samples come from
    scene_versions = [str(s.get("scene_version")) for s in cache_scene_versions(cfg.data)]
    kind = cfg.input or input_kind_of_channels(cache)
    channels = INPUT_CHANNELS[kind]
    take = None if channels == cache else channel_indices(cache, kind)
    dataset = SampleDataset(
        cfg.data,
        grid=cfg.grid,
        augmentation=Augmentation.for_channels(channels) if cfg.augment else None,
        seed=cfg.seed,
        divider_width_px=cfg.divider_width_px,
        channels=take,
        boundary_mode=cfg.boundary_mode,
    )
    sweeps = sweep_counts([s.num_sweeps for s in dataset.samples])
    init = read_checkpoint(cfg.init) if cfg.init is not None else None
    if init is not None and cfg.model is None:
        model_cfg = ModelConfig.from_dict(init["config"])
    else:
        model_cfg = cfg.model or ModelConfig(in_channels=dataset.in_channels)
    if model_cfg.in_channels != dataset.in_channels:
        raise ValueError(
            f"model in_channels {model_cfg.in_channels} != data channels {dataset.in_channels}"
        )
    val_samples = []
    if cfg.val is not None:
        val_samples = list(iter_samples(cfg.val))
        val_cache = cache_channels(cfg.val)
        if val_cache != channels:
            val_samples = select_channels(val_samples, channel_indices(val_cache, kind))

    torch.manual_seed(cfg.seed)
    model = build_model(model_cfg)
    criterion = build_criterion(
        num_classes=model_cfg.num_classes,
        dilation_px=cfg.dilation_px,
        weight_semantic=cfg.semantic_weight,
    )
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = math.ceil(len(dataset) / cfg.batch_size)
    total_steps = cfg.epochs * steps_per_epoch
    if cfg.max_steps is not None:
        total_steps = min(total_steps, cfg.max_steps)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer,
        lambda s: lr_factor(
            s, warmup_steps=cfg.warmup_steps, total_steps=total_steps, schedule=cfg.schedule
        ),
    )

    step = 0
    last_path = out / "last.pt"
    if init is not None:
        _check_init(cfg.init, init, model_cfg, channels)
        model.load_state_dict(init["state_dict"])
        log.info("initialised from %s (version %s)", cfg.init, init.get("model_version"))
    ema = WeightEma(model, cfg.ema) if cfg.ema is not None else None
    if resume and last_path.is_file():
        payload = read_checkpoint(last_path)
        if ModelConfig.from_dict(payload["config"]) != model_cfg:
            raise ValueError(f"{last_path} holds a different model config than this run")
        state = payload["train_state"]
        # a run written before these were recorded: the poly schedule, no EMA
        was = {"schedule": state.get("schedule", "poly"), "ema": state.get("ema_decay")}
        now = {"schedule": cfg.schedule, "ema": cfg.ema}
        if was != now:
            raise ValueError(
                f"{last_path} was trained with schedule {was['schedule']!r} and ema "
                f"{was['ema']}, this run asks for schedule {cfg.schedule!r} and ema {cfg.ema}: "
                "resume with the same settings, or start another run directory"
            )
        model.load_state_dict(payload["state_dict"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        if ema is not None:
            ema.model.load_state_dict(state["ema"])
        step = int(state["step"])
        log.info("resumed from %s at step %d", last_path, step)
    (out / "config.json").write_text(
        json.dumps(
            {
                "train": cfg.to_dict(),
                "model": model_cfg.to_dict(),
                "data_mix": data_mix,
                "scene_versions": scene_versions,
            },
            indent=2,
        )
    )

    def checkpoint(path: Path, with_state: bool) -> str:
        """last.pt (with_state): the raw weights and everything a resume needs; the others:
        the weights a user takes (the EMA's, with ema)."""
        state = None
        weights = model
        if with_state:
            state = {
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "step": step,
                "schedule": cfg.schedule,
                "ema_decay": cfg.ema,
            }
            if ema is not None:
                state["ema"] = ema.model.state_dict()
        elif ema is not None:
            weights = ema.model
        meta = {
            "step": step,
            "seed": cfg.seed,
            "data": str(cfg.data),
            "data_mix": data_mix,
            "scene_versions": scene_versions,
            "dilation_px": cfg.dilation_px,
            "dilation_op": "max",  # the matcher's dilate(); checkpoints without it: summing conv
            "divider_width_px": cfg.divider_width_px,
            "boundary_mode": cfg.boundary_mode or "polygon",
            "window_s": lidar_input.window_s,  # the LiDAR window of the training samples
            # the range their windows were drawn from per keyframe (None: window_s for all)
            "window_range_s": None
            if window_range is None
            else [window_range.min_s, window_range.max_s],
            "num_sweeps": sweeps,  # how many sweeps their inputs held (sweep_counts)
            "drop_moving": lidar_input.drop_moving,  # and whether moving objects were left out
            "road_surfaces": surfaces,
            "init": None if cfg.init is None else str(cfg.init),
            "schedule": cfg.schedule,
            "warmup_steps": cfg.warmup_steps,
            "total_steps": total_steps,
            "ema": cfg.ema,
            "weights": "ema" if weights is not model else "raw",  # which weights this file holds
        }
        return save_checkpoint(
            path, weights, model_cfg, meta=meta, train_state=state, channels=channels
        )

    log_file = open(out / "log.jsonl", "a")  # noqa: SIM115 - closed in finally
    last_loss: float | None = None
    val_metrics: dict[str, Any] | None = None
    try:
        set_train_mode(model, freeze_norm_stats=cfg.freeze_norm_stats)
        while step < total_steps:
            epoch, in_epoch = divmod(step, steps_per_epoch)
            dataset.set_epoch(epoch)
            order = np.random.default_rng([cfg.seed, epoch]).permutation(len(dataset))
            batches = [order[i : i + cfg.batch_size] for i in range(0, len(order), cfg.batch_size)]
            for idx in batches[in_epoch:]:
                bev, targets, _ = collate([dataset[int(i)] for i in idx])
                losses = criterion(model(bev), targets)
                optimizer.zero_grad(set_to_none=True)
                losses["loss"].backward()
                if cfg.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optimizer.step()
                scheduler.step()
                if ema is not None:
                    ema.update(model)
                step += 1
                last_loss = float(losses["loss"].detach())
                if not math.isfinite(last_loss):
                    raise FloatingPointError(f"loss is {last_loss} at step {step}")
                if step % cfg.log_every == 0:
                    row = {"step": step, "epoch": epoch, "lr": scheduler.get_last_lr()[0]}
                    row |= {k: float(v.detach()) for k, v in losses.items()}
                    log_file.write(json.dumps(row) + "\n")
                    log_file.flush()
                if step % cfg.checkpoint_every == 0:
                    checkpoint(last_path, True)
                if on_step is not None:  # after the checkpoint: a callback may stop the run
                    on_step(
                        StepInfo(step, total_steps, epoch, last_loss, scheduler.get_last_lr()[0])
                    )
                if step >= total_steps:
                    break
            epoch_done = step % steps_per_epoch == 0 or step >= total_steps
            if epoch_done:
                checkpoint(last_path, True)
                if (epoch + 1) % cfg.epoch_checkpoint_every == 0:
                    checkpoint(out / f"epoch-{epoch:03d}.pt", False)
                if val_samples and ((epoch + 1) % cfg.val_every == 0 or step >= total_steps):
                    val_metrics = evaluate(
                        model if ema is None else ema.model,
                        val_samples,
                        cfg.grid,
                        score_threshold=cfg.val_score_threshold,
                        options=options_for_boundary_mode(cfg.boundary_mode),
                    )
                    set_train_mode(model, freeze_norm_stats=cfg.freeze_norm_stats)
                    log_file.write(
                        json.dumps({"step": step, "epoch": epoch, "val": val_metrics}) + "\n"
                    )
                    log_file.flush()
    finally:
        log_file.close()
    version = checkpoint(out / "model.pt", False)
    return TrainResult(
        model_path=out / "model.pt",
        model_version=version,
        steps=step,
        seconds=time.perf_counter() - t0,
        last_loss=last_loss,
        val=val_metrics,
    )


# ----------------------------------------------------------------------------- validation


def class_union_masks(masks: np.ndarray, class_ids: np.ndarray, num_classes: int) -> np.ndarray:
    """Instance masks bool [K, H, W] + class_ids [K] -> per-class union bool [C, H, W]."""
    out = np.zeros((num_classes, *masks.shape[1:]), dtype=bool)
    for c in range(num_classes):
        sel = class_ids == c
        if sel.any():
            out[c] = masks[sel].any(axis=0)
    return out


def evaluate(
    model: PolyMapModel,
    samples: Sequence[TrainSample],
    grid: BevGrid,
    *,
    score_threshold: float = 0.5,
    batch_size: int = 8,
    vectorize: bool = True,
    options: VectorizeOptions | None = None,
    flip_tta: bool = False,
) -> dict[str, Any]:
    """Per-frame validation: mask IoU per class (autolabel.metrics.class_mask_iou), and, when
    the samples carry GT vectors and `vectorize`, Chamfer AP of the vectorized predictions
    (autolabel.metrics.chamfer_ap) at both threshold sets, in the canonical vertex order that
    the figures of docs/MODEL.md use. JSON-ready dict."""
    from autolabel.metrics import chamfer_ap, class_mask_iou

    if not samples:
        raise ValueError("evaluate needs at least one sample")
    tiles: list[TileInstances] = []
    for start in range(0, len(samples), batch_size):
        chunk = samples[start : start + batch_size]
        bev = np.stack([s.bev for s in chunk])
        tiles += predict_instances(
            model, bev, score_threshold=score_threshold, batch_size=batch_size, flip_tta=flip_tta
        )
    num_classes = len(CLASSES)
    iou = class_mask_iou(
        (
            class_union_masks(t.masks, t.class_ids, num_classes),
            class_union_masks(s.masks, s.class_ids, num_classes),
        )
        for t, s in zip(tiles, samples, strict=True)
    )
    result: dict[str, Any] = {
        "num_samples": len(samples),
        "iou": {
            name: (None if np.isnan(v) else float(v)) for name, v in zip(CLASSES, iou, strict=True)
        },
        "num_pred": int(sum(len(t) for t in tiles)),
    }
    if vectorize and any(s.elements for s in samples):
        pred = {
            s.token: vectorize_instances(
                t.masks,
                t.class_ids,
                t.scores,
                grid,
                score_threshold=score_threshold,
                options=options or VectorizeOptions(),
            )
            for t, s in zip(tiles, samples, strict=True)
        }
        gt = {s.token: list(s.elements) for s in samples}
        result["chamfer_ap"] = chamfer_ap(pred, gt, canonical_order=True).to_dict()
    return result
