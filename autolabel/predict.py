"""Inference: BEV batches -> per-tile instance masks, classes and scores -> map elements.

Score as in Mask2Former's instance inference: class probability x the mean mask probability
over the predicted (binarised) mask, so a confident query with a vague mask ranks low. Each
query keeps only its best real class (Mask2Former's top-k over query x class can emit one mask
twice under two classes, which the AP counts as a false positive).
The paper vectorizes instances with confidence > 0.5 (Sec. 3.2): the default threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from autolabel.elements import MapElement
from autolabel.grid import BevGrid
from autolabel.model.checkpoint import LoadedModel, load_checkpoint, save_checkpoint
from autolabel.model.polymap import PolyMapModel

__all__ = [
    "TileInstances",
    "load_checkpoint",
    "postprocess",
    "predict_elements",
    "predict_instances",
    "save_checkpoint",
    "LoadedModel",
]


@dataclass(frozen=True)
class TileInstances:
    """The instances found in one tile, sorted by descending score (class_probs x mask_probs)."""

    masks: np.ndarray  # bool [K, H, W]
    class_ids: np.ndarray  # int64 [K]
    scores: np.ndarray  # float32 [K]
    class_probs: np.ndarray  # float32 [K], the query's class probability
    mask_probs: np.ndarray  # float32 [K], its mean mask probability over the binarised mask

    def __post_init__(self) -> None:
        k = len(self.class_ids)
        sizes = {len(self.masks), len(self.scores), len(self.class_probs), len(self.mask_probs)}
        if self.masks.ndim != 3 or sizes != {k}:
            raise ValueError(
                f"masks {self.masks.shape}, class_ids {self.class_ids.shape}, scores "
                f"{self.scores.shape}, class_probs {self.class_probs.shape} and mask_probs "
                f"{self.mask_probs.shape} disagree"
            )

    def __len__(self) -> int:
        return len(self.class_ids)

    def subset(self, keep: np.ndarray) -> TileInstances:
        """The instances at the indices `keep`, in that order."""
        k = np.asarray(keep, np.int64)
        return TileInstances(
            self.masks[k],
            self.class_ids[k],
            self.scores[k],
            self.class_probs[k],
            self.mask_probs[k],
        )

    def query_attrs(self) -> list[dict[str, str]]:
        """Per instance, what its query knows besides the score, as element attrs
        (vectorize_instances(instance_attrs=)): CLASS_PROB, MASK_PROB, MASK_AREA."""
        from autolabel.tracing.vectorize import CLASS_PROB, MASK_AREA, MASK_PROB

        area = self.masks.reshape(len(self), -1).sum(axis=1) if len(self) else np.zeros(0)
        return [
            {CLASS_PROB: f"{c:.4f}", MASK_PROB: f"{m:.4f}", MASK_AREA: str(int(a))}
            for c, m, a in zip(self.class_probs, self.mask_probs, area, strict=True)
        ]


def postprocess(
    pred: dict[str, torch.Tensor],
    out_size: tuple[int, int],
    *,
    score_threshold: float = 0.5,
    min_mask_px: int = 1,
) -> list[TileInstances]:
    """The final prediction dict ("pred_logits" [B, Q, C+1], "pred_masks" [B, Q, h, w]) ->
    B TileInstances with masks at out_size (H, W) = the input raster's size."""
    return [
        _scored(q, score_threshold=score_threshold, min_mask_px=min_mask_px)
        for q in _queries(pred, out_size, class_floor=score_threshold)
    ]


# With the flip, a query pairs with the other pass's: keep candidates below the threshold, whose
# mean with a confident partner can pass it.
_TTA_CLASS_FLOOR = 0.1
# The merge of the two passes (`_merge_flipped`), chosen with experiments/flip_tta.py
# (docs/experiments/2026-12-21-flip-tta-pittsburgh-dividers.md)
TTA_MIN_IOU = 0.5
TTA_UNMATCHED = 0.75


@dataclass(frozen=True)
class _Queries:
    """One tile's candidate queries before scoring: mask probabilities at the input size."""

    prob: torch.Tensor  # float [K, H, W], sigmoid of the mask logits
    class_ids: torch.Tensor  # int64 [K], each query's best real class
    class_prob: torch.Tensor  # float [K]


def _queries(
    pred: dict[str, torch.Tensor], out_size: tuple[int, int], *, class_floor: float
) -> list[_Queries]:
    """Per tile, the queries whose best real class has probability > class_floor, their masks
    upsampled bilinearly (as logits) to out_size."""
    prob = pred["pred_logits"].float().softmax(-1)[..., :-1]  # drop no-object
    cls_score, cls_id = prob.max(-1)  # [B, Q]
    out = []
    for b in range(prob.shape[0]):
        # mask score <= 1, so queries whose class prob alone is under the threshold cannot pass:
        # skip upsampling them.
        keep = torch.nonzero(cls_score[b] > class_floor).flatten()
        logits = pred["pred_masks"][b, keep].float()
        if len(keep):
            logits = F.interpolate(
                logits[None], size=out_size, mode="bilinear", align_corners=False
            )[0]
        else:
            logits = logits.new_zeros((0, *out_size))
        out.append(_Queries(logits.sigmoid(), cls_id[b, keep], cls_score[b, keep]))
    return out


def _scored(
    q: _Queries, *, score_threshold: float, min_mask_px: int, mask_threshold: float = 0.5
) -> TileInstances:
    """Mask2Former's score (class prob x mean mask prob over the mask binarised at
    mask_threshold), the score threshold, and the order."""
    binary = q.prob > mask_threshold
    area = binary.flatten(1).sum(-1)
    mask_score = (q.prob * binary).flatten(1).sum(-1) / (area + 1e-6)
    score = q.class_prob * mask_score
    ok = (score > score_threshold) & (area >= min_mask_px)
    order = torch.argsort(score[ok], descending=True)
    return TileInstances(
        masks=binary[ok][order].numpy(),
        class_ids=q.class_ids[ok][order].numpy().astype(np.int64),
        scores=score[ok][order].numpy().astype(np.float32),
        class_probs=q.class_prob[ok][order].numpy().astype(np.float32),
        mask_probs=mask_score[ok][order].numpy().astype(np.float32),
    )


def _flip_passes(
    model: PolyMapModel,
    xb: torch.Tensor,
    pred: dict[str, torch.Tensor],
    out_size: tuple[int, int],
    *,
    class_floor: float,
) -> tuple[list[_Queries], list[_Queries]]:
    """The two passes of the test-time flip, per tile: the queries of `pred` (the model's final
    prediction on the batch `xb`, on the CPU) and those of the model on `xb` mirrored in y,
    their masks mirrored back."""
    mirrored = {k: v.cpu() for k, v in model(xb.flip(-1))[-1].items()}
    mirrored["pred_masks"] = mirrored["pred_masks"].flip(-1)
    return (
        _queries(pred, out_size, class_floor=class_floor),
        _queries(mirrored, out_size, class_floor=class_floor),
    )


def _merge_flipped(a: _Queries, b: _Queries, *, min_iou: float, unmatched: float) -> _Queries:
    """Test-time flip: `a` from the tile, `b` from its y-mirror (masks mirrored back). Queries
    of one class whose binarised masks overlap by IoU >= min_iou are paired (Hungarian on
    1 - IoU) and averaged, masks and class probabilities alike; a query the other pass did not
    find keeps its mask, its class probability times `unmatched` (0.5 would be the mean with a
    pass that gave it 0; 1 keeps it as found)."""
    from scipy.optimize import linear_sum_assignment

    ba, bb = (a.prob > 0.5).flatten(1).float(), (b.prob > 0.5).flatten(1).float()
    inter = ba @ bb.T
    union = ba.sum(1)[:, None] + bb.sum(1)[None, :] - inter
    iou = torch.where(
        a.class_ids[:, None] == b.class_ids[None, :], inter / union.clamp(min=1), 0.0
    ).numpy()
    rows, cols = linear_sum_assignment(-iou) if iou.size else ([], [])
    pairs = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if iou[r, c] >= min_iou]
    pa, pb = {r for r, _ in pairs}, {c for _, c in pairs}
    only_a = [i for i in range(len(a.class_ids)) if i not in pa]
    only_b = [j for j in range(len(b.class_ids)) if j not in pb]
    ia = torch.tensor([r for r, _ in pairs], dtype=torch.long)
    ib = torch.tensor([c for _, c in pairs], dtype=torch.long)
    oa, ob = torch.tensor(only_a, dtype=torch.long), torch.tensor(only_b, dtype=torch.long)
    return _Queries(
        prob=torch.cat([(a.prob[ia] + b.prob[ib]) / 2, a.prob[oa], b.prob[ob]]),
        class_ids=torch.cat([a.class_ids[ia], a.class_ids[oa], b.class_ids[ob]]),
        class_prob=torch.cat(
            [
                (a.class_prob[ia] + b.class_prob[ib]) / 2,
                a.class_prob[oa] * unmatched,
                b.class_prob[ob] * unmatched,
            ]
        ),
    )


@torch.no_grad()
def predict_instances(
    model: PolyMapModel,
    bev: np.ndarray | torch.Tensor,
    *,
    score_threshold: float = 0.5,
    batch_size: int = 8,
    flip_tta: bool = False,
) -> list[TileInstances]:
    """bev float [B, C, H, W] (or one tile [C, H, W]) -> B TileInstances at (H, W).
    Runs in eval mode, in batches of batch_size, on the model's device.

    flip_tta: also run the tile mirrored in y (the training augmentation's flip: the patch is
    y-symmetric about the ego) and merge the two passes' queries (`_merge_flipped`): twice the
    forward passes."""
    x = torch.as_tensor(bev, dtype=torch.float32)
    if x.ndim == 3:
        x = x[None]
    if x.ndim != 4:
        raise ValueError(f"bev must be [B, C, H, W] or [C, H, W], got shape {tuple(x.shape)}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    out: list[TileInstances] = []
    size = (int(x.shape[-2]), int(x.shape[-1]))
    try:
        for start in range(0, len(x), batch_size):
            xb = x[start : start + batch_size].to(device)
            pred = {k: v.cpu() for k, v in model(xb)[-1].items()}
            if not flip_tta:
                out += postprocess(pred, size, score_threshold=score_threshold)
                continue
            floor = min(score_threshold, _TTA_CLASS_FLOOR)
            plain, mirrored = _flip_passes(model, xb, pred, size, class_floor=floor)
            for a, b in zip(plain, mirrored, strict=True):
                merged = _merge_flipped(a, b, min_iou=TTA_MIN_IOU, unmatched=TTA_UNMATCHED)
                out.append(_scored(merged, score_threshold=score_threshold, min_mask_px=1))
    finally:
        model.train(was_training)
    return out


def predict_elements(
    model: PolyMapModel,
    bev: np.ndarray | torch.Tensor,
    grid: BevGrid,
    *,
    score_threshold: float = 0.5,
    batch_size: int = 8,
) -> list[list[MapElement]]:
    """bev [B, C, H, W] on `grid` -> per tile, the vectorized elements in the ego frame."""
    # Imported here: the tracing package is heavier and not needed for mask-only inference.
    from autolabel.tracing.vectorize import vectorize_instances

    if tuple(np.shape(bev)[-2:]) != grid.shape:
        raise ValueError(f"bev size {tuple(np.shape(bev)[-2:])} does not match grid {grid.shape}")
    tiles = predict_instances(model, bev, score_threshold=score_threshold, batch_size=batch_size)
    return [
        vectorize_instances(t.masks, t.class_ids, t.scores, grid, score_threshold=score_threshold)
        for t in tiles
    ]
