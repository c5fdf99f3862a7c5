"""Hungarian matching of predicted queries to GT instances on DILATED masks (paper Sec. 3.1.2).

cost = W_cls * C_cls + W_ce * C_ce + W_dice * C_dice, with C_ce and C_dice computed on masks
dilated with fixed weights (a max filter), for predictions and GT alike. A thin divider predicted
one pixel beside its GT has IoU 0 with it, so on raw masks its cost equals that of a query on
the far side of the patch and the assignment is arbitrary (the paper's Fig. 3); after dilation
the two overlap and the nearby query wins. Dilation is for the matching costs only: the losses
(criterion.py) use the raw masks.

Costs are computed at the prediction's resolution (stride 2): GT masks are max-pooled down to
it so that a 1-px line survives, instead of upsampling every query's mask to full resolution
(4x the work, REFERENCE.md section 8 measured ~22 ms per dense full-size matching).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment
from torch import nn

_EPS = 1e-6


def dilation_kernel(size_px: int) -> torch.Tensor:
    """The fixed dilation weights [1, 1, k, k]: ones over a k x k square (k odd, 1 = no dilation)."""
    if size_px < 1 or size_px % 2 == 0:
        raise ValueError(f"dilation kernel size must be a positive odd int, got {size_px}")
    return torch.ones(1, 1, size_px, size_px)


def dilate(masks: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """Dilation with fixed weights: masks [N, H, W] in [0, 1] -> [N, H, W] in [0, 1], each
    pixel the largest weight x value over the kernel's window (for a ones kernel, max_pool2d).

    For a binary mask and a ones kernel this is exactly morphological dilation by the kernel's
    support. On probabilities it keeps each value's level: a summing convolution (the first
    version, clamp(conv(masks, kernel), 0, 1)) saturates any pixel whose 3 x 3 neighbourhood sums
    to 1, i.e. every pixel of an untrained query at p >= 0.11, so early in training all queries
    cost the same against every GT and the assignment was arbitrary. docs/experiments/2026-12-17-paper-ablation.md
    measures both.
    """
    if kernel.shape[-1] == 1 and kernel.shape[-2] == 1 and float(kernel.flatten()[0]) == 1.0:
        return masks
    k = kernel.to(device=masks.device, dtype=masks.dtype).reshape(kernel.shape[-2:])
    kh, kw = k.shape
    if bool((k == 1).all()):
        return F.max_pool2d(masks[:, None], (kh, kw), stride=1, padding=(kh // 2, kw // 2))[:, 0]
    n, h, w = masks.shape
    cols = F.unfold(masks[:, None], (kh, kw), padding=(kh // 2, kw // 2))  # [N, kh*kw, H*W]
    out = (cols * k.flatten()[None, :, None]).amax(1)
    return out.reshape(n, h, w).clamp(0.0, 1.0)


def batch_dice_cost(pred: torch.Tensor, tgt: torch.Tensor) -> torch.Tensor:
    """pred [Q, P] probabilities, tgt [K, P] in [0, 1] -> [Q, K] of 1 - dice (the +1 smooths
    empty masks, as in Mask2Former)."""
    numerator = 2 * pred @ tgt.T
    denominator = pred.sum(-1)[:, None] + tgt.sum(-1)[None, :]
    return 1 - (numerator + 1) / (denominator + 1)


def batch_bce_cost(pred: torch.Tensor, tgt: torch.Tensor) -> torch.Tensor:
    """pred [Q, P] probabilities, tgt [K, P] in [0, 1] -> [Q, K] of the mean binary cross-entropy.

    On probabilities rather than logits because dilation acts on probabilities.
    """
    p = pred.clamp(_EPS, 1 - _EPS)
    pos = -torch.log(p)
    neg = -torch.log1p(-p)
    return (pos @ tgt.T + neg @ (1 - tgt).T) / pred.shape[-1]


class HungarianMatcher(nn.Module):
    """Assigns GT instances to queries, one image at a time (masks differ in count per image)."""

    def __init__(
        self,
        *,
        cost_class: float = 2.0,
        cost_mask: float = 5.0,
        cost_dice: float = 5.0,
        dilation_px: int = 3,
        dilation_weights: torch.Tensor | None = None,
    ) -> None:
        """dilation_px: kernel size at the prediction's resolution (stride 2, 0.6 m/px at the
        default grid: 3 px reaches one cell, 0.6 m, to either side); 1 disables dilation.
        dilation_weights [k, k] overrides the ones kernel."""
        super().__init__()
        if min(cost_class, cost_mask, cost_dice) < 0 or cost_class + cost_mask + cost_dice == 0:
            raise ValueError(
                f"costs must be >= 0 and not all 0, got {cost_class}, {cost_mask}, {cost_dice}"
            )
        self.cost_class = cost_class
        self.cost_mask = cost_mask
        self.cost_dice = cost_dice
        if dilation_weights is None:
            kernel = dilation_kernel(dilation_px)
        else:
            w = torch.as_tensor(dilation_weights, dtype=torch.float32)
            if w.ndim != 2 or w.shape[0] % 2 == 0 or w.shape[1] % 2 == 0:
                raise ValueError(
                    f"dilation_weights must be [k, k] with k odd, got {tuple(w.shape)}"
                )
            kernel = w[None, None]
        self.register_buffer("kernel", kernel, persistent=False)

    @torch.no_grad()
    def forward(
        self, outputs: dict[str, torch.Tensor], targets: list[dict[str, torch.Tensor]]
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """outputs: "pred_logits" [B, Q, C + 1], "pred_masks" [B, Q, h, w] (logits).
        targets: B dicts with "labels" int64 [K] and "masks" [K, H, W] (bool or float).
        Returns B pairs (index_i of queries, index_j of targets), int64, each of length
        min(Q, K), sorted by query index as in DETR."""
        pred_logits, pred_masks = outputs["pred_logits"], outputs["pred_masks"]
        if len(targets) != pred_logits.shape[0]:
            raise ValueError(f"{len(targets)} targets for a batch of {pred_logits.shape[0]}")
        indices = []
        for b, tgt in enumerate(targets):
            cost = self.cost_matrix(
                pred_logits[b], pred_masks[b], tgt["labels"], tgt["masks"], tgt.get("ignore")
            )
            i, j = linear_sum_assignment(cost.cpu().numpy())
            indices.append(
                (torch.as_tensor(i, dtype=torch.int64), torch.as_tensor(j, dtype=torch.int64))
            )
        return indices

    def cost_matrix(
        self,
        pred_logits: torch.Tensor,
        pred_masks: torch.Tensor,
        tgt_labels: torch.Tensor,
        tgt_masks: torch.Tensor,
        ignore: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """One image: pred_logits [Q, C + 1], pred_masks [Q, h, w], tgt_labels [K],
        tgt_masks [K, H, W] -> cost [Q, K] (float32). `ignore` bool [H, W]: cells left out
        (zero in prediction and GT before and after the dilation); a cell at the prediction's
        resolution counts when any of its GT pixels does."""
        q = pred_logits.shape[0]
        if tgt_labels.numel() == 0:
            return torch.zeros(q, 0)
        prob = pred_logits.float().softmax(-1)
        # The 1 of 1 - prob is a constant that does not change the matching (DETR).
        cost_class = -prob[:, tgt_labels]
        h, w = pred_masks.shape[-2:]
        tgt = tgt_masks.float()
        if tgt.shape[-2:] != (h, w):
            tgt = F.adaptive_max_pool2d(tgt[:, None], (h, w))[:, 0]
        mask_prob = pred_masks.float().sigmoid()
        if ignore is not None:
            valid = (~ignore.to(device=tgt.device, dtype=torch.bool)).float()[None]
            if valid.shape[-2:] != (h, w):
                valid = F.adaptive_max_pool2d(valid[:, None], (h, w))[:, 0]
            valid = valid.to(prob.device)
            pred = (dilate(mask_prob * valid, self.kernel) * valid).flatten(1)
            tgt = (dilate(tgt * valid, self.kernel) * valid).flatten(1)
        else:
            pred = dilate(mask_prob, self.kernel).flatten(1)
            tgt = dilate(tgt, self.kernel).flatten(1)
        cost = (
            self.cost_class * cost_class
            + self.cost_mask * batch_bce_cost(pred, tgt)
            + self.cost_dice * batch_dice_cost(pred, tgt)
        )
        return cost.cpu()
