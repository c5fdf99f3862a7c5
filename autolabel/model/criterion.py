"""Training losses (Mask2Former's SetCriterion, paper Sec. 3.1.2).

For every prediction of the decoder (the initial one and one per layer), each with its own
Hungarian matching: class cross-entropy with the no-object class down-weighted to 0.1, and for
matched queries mask BCE + dice on the RAW masks (the dilation of the matcher never enters the
losses). Mask losses are dense at the GT's resolution: a 200 x 100 tile is small enough, and
Mask2Former's random point sampling would rarely land on a 1-px divider.

When the model has a semantic head, its per-class logits get a dense BCE + dice loss against the
union of each class's GT masks (`loss_semantic`): a training aid, not part of the paper, that
gives every pixel of the mask features a target from the first step.

A target may hold "ignore" (bool [H, W]): cells whose GT is unknown (a reviewed scene's cells
that no keyframe observed). Every loss and the matching leave them out, so what a prediction
or a target holds there changes no gradient (tests/model/test_ignore_mask.py).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from autolabel.model.matcher import HungarianMatcher


def dice_loss(
    pred_logits: torch.Tensor,
    tgt: torch.Tensor,
    num_masks: float,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """pred_logits [N, P], tgt [N, P] in {0, 1} -> scalar sum over masks / num_masks; with
    `valid` [N, P] in {0, 1} only the valid pixels count."""
    p = pred_logits.sigmoid()
    if valid is not None:
        p, tgt = p * valid, tgt * valid
    numerator = 2 * (p * tgt).sum(-1)
    denominator = p.sum(-1) + tgt.sum(-1)
    return (1 - (numerator + 1) / (denominator + 1)).sum() / num_masks


def bce_loss(
    pred_logits: torch.Tensor,
    tgt: torch.Tensor,
    num_masks: float,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """pred_logits [N, P], tgt [N, P] -> scalar: per-mask mean BCE, summed / num_masks; with
    `valid` [N, P] in {0, 1} the mean is over each mask's valid pixels."""
    loss = F.binary_cross_entropy_with_logits(pred_logits, tgt, reduction="none")
    if valid is None:
        return loss.mean(1).sum() / num_masks
    per_mask = (loss * valid).sum(1) / valid.sum(1).clamp(min=1.0)
    return per_mask.sum() / num_masks


def valid_masks(targets, shape: tuple[int, int], like: torch.Tensor) -> torch.Tensor | None:
    """[B, H, W] of 1 where a target's pixel counts, 0 where it holds "ignore"; None when no
    target of the batch ignores anything (the losses then run as without the mask)."""
    if not any("ignore" in t for t in targets):
        return None
    out = like.new_ones((len(targets), *shape))
    for b, t in enumerate(targets):
        if "ignore" in t:
            out[b] = (~t["ignore"].to(device=like.device, dtype=torch.bool)).to(like.dtype)
    return out


class SetCriterion(nn.Module):
    """Losses of a list of predictions against per-image targets."""

    def __init__(
        self,
        *,
        num_classes: int,
        matcher: HungarianMatcher,
        weight_class: float = 2.0,
        weight_mask: float = 5.0,
        weight_dice: float = 5.0,
        no_object_weight: float = 0.1,
        weight_semantic: float = 5.0,
    ) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.weight_semantic = weight_semantic
        self.matcher = matcher
        self.weight_class = weight_class
        self.weight_mask = weight_mask
        self.weight_dice = weight_dice
        class_weight = torch.ones(num_classes + 1)
        class_weight[-1] = no_object_weight
        self.register_buffer("class_weight", class_weight, persistent=False)

    def forward(
        self, predictions: list[dict[str, torch.Tensor]], targets: list[dict[str, torch.Tensor]]
    ) -> dict[str, torch.Tensor]:
        """predictions: the model's list of dicts ("pred_logits" [B, Q, C+1], "pred_masks"
        [B, Q, h, w]); targets: B dicts of "labels" int64 [K], "masks" bool [K, H, W].
        Returns {"loss": weighted total, "loss_class", "loss_mask", "loss_dice": of the final
        prediction, unweighted, detached; "loss_semantic" too when a prediction holds
        "sem_logits"}."""
        # Normalise by the number of GT masks in the batch, like DETR (no distributed sum here).
        num_masks = max(float(sum(len(t["labels"]) for t in targets)), 1.0)
        total = predictions[0]["pred_logits"].new_zeros(())
        parts: dict[str, torch.Tensor] = {}
        for pred in predictions:
            indices = self.matcher(pred, targets)
            l_cls = self.loss_class(pred, targets, indices)
            l_mask, l_dice = self.loss_masks(pred, targets, indices, num_masks)
            total = (
                total
                + self.weight_class * l_cls
                + self.weight_mask * l_mask
                + self.weight_dice * l_dice
            )
            parts = {"loss_class": l_cls, "loss_mask": l_mask, "loss_dice": l_dice}
        for pred in predictions:
            if "sem_logits" in pred:
                l_sem = self.loss_semantic(pred["sem_logits"], targets)
                total = total + self.weight_semantic * l_sem
                parts["loss_semantic"] = l_sem
        return {"loss": total} | {k: v.detach() for k, v in parts.items()}

    def loss_semantic(self, sem_logits: torch.Tensor, targets) -> torch.Tensor:
        """sem_logits [B, C, h, w] against each class's union of GT masks [B, C, H, W]:
        BCE (mean over pixels) + dice per class and image, averaged."""
        h, w = targets[0]["masks"].shape[-2:]
        union = sem_logits.new_zeros((len(targets), self.num_classes, h, w))
        for b, t in enumerate(targets):
            for k, c in enumerate(t["labels"].tolist()):
                union[b, c] = torch.maximum(union[b, c], t["masks"][k].to(union.dtype))
        logits = F.interpolate(sem_logits, size=(h, w), mode="bilinear", align_corners=False)
        src, tgt = logits.flatten(2).flatten(0, 1), union.flatten(2).flatten(0, 1)
        n = float(len(src))
        valid = valid_masks(targets, (h, w), sem_logits)
        if valid is not None:
            valid = valid[:, None].expand(-1, self.num_classes, -1, -1).flatten(2).flatten(0, 1)
        return bce_loss(src, tgt, n, valid) + dice_loss(src, tgt, n, valid)

    def loss_class(self, pred, targets, indices) -> torch.Tensor:
        logits = pred["pred_logits"]  # [B, Q, C + 1]
        target_classes = torch.full(
            logits.shape[:2], self.num_classes, dtype=torch.int64, device=logits.device
        )
        for b, (i, j) in enumerate(indices):
            target_classes[b, i] = targets[b]["labels"][j].to(logits.device)
        return F.cross_entropy(logits.transpose(1, 2), target_classes, self.class_weight)

    def loss_masks(self, pred, targets, indices, num_masks) -> tuple[torch.Tensor, torch.Tensor]:
        masks = pred["pred_masks"]  # [B, Q, h, w]
        src, tgt, img = [], [], []
        for b, (i, j) in enumerate(indices):
            if len(i) == 0:
                continue
            src.append(masks[b, i])
            tgt.append(targets[b]["masks"][j])
            img += [b] * len(i)
        if not src:
            zero = masks.sum() * 0.0  # keeps the graph connected when no image has a GT
            return zero, zero
        tgt_masks = torch.cat(tgt).to(device=masks.device, dtype=masks.dtype)
        # Upsample logits (not probabilities) to the GT size, as Mask2Former's inference does.
        src_masks = F.interpolate(
            torch.cat(src)[:, None], size=tgt_masks.shape[-2:], mode="bilinear", align_corners=False
        )[:, 0]
        src_flat, tgt_flat = src_masks.flatten(1), tgt_masks.flatten(1)
        valid = valid_masks(targets, tuple(tgt_masks.shape[-2:]), masks)
        if valid is not None:
            valid = valid[torch.as_tensor(img, device=masks.device)].flatten(1)
        return (
            bce_loss(src_flat, tgt_flat, num_masks, valid),
            dice_loss(src_flat, tgt_flat, num_masks, valid),
        )


def build_criterion(
    *,
    num_classes: int,
    cost_class: float = 2.0,
    cost_mask: float = 5.0,
    cost_dice: float = 5.0,
    dilation_px: int = 3,
    no_object_weight: float = 0.1,
    weight_semantic: float = 5.0,
) -> SetCriterion:
    """Mask2Former's defaults: matching costs = loss weights = 2 / 5 / 5."""
    matcher = HungarianMatcher(
        cost_class=cost_class, cost_mask=cost_mask, cost_dice=cost_dice, dilation_px=dilation_px
    )
    return SetCriterion(
        num_classes=num_classes,
        matcher=matcher,
        weight_class=cost_class,
        weight_mask=cost_mask,
        weight_dice=cost_dice,
        no_object_weight=no_object_weight,
        weight_semantic=weight_semantic,
    )
