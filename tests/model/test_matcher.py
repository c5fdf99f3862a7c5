"""The dilation matcher (paper Sec. 3.1.2), tested like DETR's matcher."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from scipy import ndimage

from autolabel.model.matcher import HungarianMatcher, dilate, dilation_kernel

torch.set_num_threads(1)


def _line_logits(h: int, w: int, col: int, rows: slice) -> torch.Tensor:
    m = torch.full((h, w), -8.0)
    m[rows, col] = 8.0
    return m


def test_dilate_equals_binary_dilation():
    rng = np.random.default_rng(0)
    masks = rng.random((4, 30, 20)) > 0.93
    for k in (1, 3, 5):
        got = dilate(torch.as_tensor(masks, dtype=torch.float32), dilation_kernel(k)).numpy()
        want = np.stack(
            [ndimage.binary_dilation(m, structure=np.ones((k, k), bool)) for m in masks]
        )
        np.testing.assert_array_equal(got > 0.5, want)
        assert set(np.unique(got)) <= {0.0, 1.0}


def test_dilation_kernel_rejects_even_size():
    with pytest.raises(ValueError, match="odd"):
        dilation_kernel(2)


def test_fig3_thin_parallel_prediction_matched_only_with_dilation():
    """Two thin GT lines of different classes; each has a thin prediction one empty column beside
    it (IoU 0), whose class head mildly prefers the OTHER line's class. On raw masks the mask
    costs cannot tell the queries apart and the class cost decides (crossed assignment); with
    dilation the near query wins."""
    h, w = 60, 30
    gt = torch.zeros(2, h, w, dtype=torch.bool)
    gt[0, 5:50, 8] = True
    gt[1, 5:50, 20] = True
    labels = torch.tensor([0, 2])
    masks = torch.stack(
        [_line_logits(h, w, 10, slice(5, 50)), _line_logits(h, w, 22, slice(5, 50))]
    )
    # query 0 leans to class 2 (GT 1's class), query 1 to class 0 (GT 0's)
    logits = torch.tensor([[0.0, -5.0, 0.4, -5.0], [0.4, -5.0, 0.0, -5.0]])
    outputs = {"pred_logits": logits[None], "pred_masks": masks[None]}
    targets = [{"labels": labels, "masks": gt}]

    raw = HungarianMatcher(dilation_px=1)(outputs, targets)[0]
    dilated = HungarianMatcher(dilation_px=3)(outputs, targets)[0]
    assert raw[1][raw[0].argsort()].tolist() == [1, 0]  # crossed: class decides
    assert dilated[1][dilated[0].argsort()].tolist() == [0, 1]  # near query wins


def _random_batch(rng: np.random.Generator, b: int, q: int, ks: list[int], h=24, w=16):
    logits = torch.as_tensor(rng.normal(size=(b, q, 4)), dtype=torch.float32)
    masks = torch.as_tensor(rng.normal(size=(b, q, h, w)) * 3, dtype=torch.float32)
    targets = []
    for k in ks:
        tm = torch.as_tensor(rng.random((k, 2 * h, 2 * w)) > 0.8)
        targets.append({"labels": torch.as_tensor(rng.integers(0, 3, k)), "masks": tm})
    return {"pred_logits": logits, "pred_masks": masks}, targets


def test_batched_equals_per_image_and_empty_targets():
    rng = np.random.default_rng(1)
    outputs, targets = _random_batch(rng, 3, 7, [3, 0, 5])
    matcher = HungarianMatcher()
    batched = matcher(outputs, targets)
    for b in range(3):
        single = matcher({k: v[b : b + 1] for k, v in outputs.items()}, [targets[b]])[0]
        assert torch.equal(batched[b][0], single[0]) and torch.equal(batched[b][1], single[1])
    assert [len(i) for i, _ in batched] == [3, 0, 5]
    assert batched[1][0].dtype == torch.int64 and batched[1][1].numel() == 0
    # every GT matched once, each query at most once
    for (i, j), k in zip(batched, [3, 0, 5], strict=True):
        assert sorted(j.tolist()) == list(range(k)) and len(set(i.tolist())) == len(i)


def test_assignment_is_the_minimum_cost_one():
    """Against brute force over all injective assignments of the matcher's own cost matrix,
    and the cost matrix against a direct numpy computation of one entry."""
    rng = np.random.default_rng(2)
    outputs, targets = _random_batch(rng, 1, 5, [3])
    matcher = HungarianMatcher(cost_class=2, cost_mask=5, cost_dice=5, dilation_px=3)
    cost = matcher.cost_matrix(
        outputs["pred_logits"][0],
        outputs["pred_masks"][0],
        targets[0]["labels"],
        targets[0]["masks"],
    ).numpy()
    i, j = matcher(outputs, targets)[0]
    best = min(sum(cost[p[t], t] for t in range(3)) for p in itertools.permutations(range(5), 3))
    assert cost[i.numpy(), j.numpy()].sum() == pytest.approx(best, rel=1e-6)

    # entry (q=1, k=2) by hand: softmax class, sigmoid, max-pool GT 2x2, 3x3 max-filter dilation
    q, k = 1, 2
    lg = outputs["pred_logits"][0, q].numpy().astype(np.float64)
    prob = np.exp(lg) / np.exp(lg).sum()
    p = 1 / (1 + np.exp(-outputs["pred_masks"][0, q].numpy().astype(np.float64)))
    g = targets[0]["masks"][k].numpy()
    g = g.reshape(24, 2, 16, 2).max(axis=(1, 3)).astype(np.float64)
    pd = ndimage.maximum_filter(p, size=3, mode="constant", cval=0.0).ravel()
    gd = ndimage.maximum_filter(g, size=3, mode="constant", cval=0.0).ravel()
    pc = np.clip(pd, 1e-6, 1 - 1e-6)
    bce = np.mean(-(gd * np.log(pc) + (1 - gd) * np.log(1 - pc)))
    dice = 1 - (2 * (pd * gd).sum() + 1) / (pd.sum() + gd.sum() + 1)
    want = -2 * prob[int(targets[0]["labels"][k])] + 5 * bce + 5 * dice
    assert cost[q, k] == pytest.approx(want, rel=1e-4, abs=1e-4)


def test_dilation_keeps_soft_masks_at_their_level():
    """An untrained query's flat p = 0.2 stays 0.2 (a summing kernel made it 1.0 everywhere,
    so every query cost the same); a weighted kernel scales its neighbours."""
    flat = torch.full((1, 8, 8), 0.2)
    np.testing.assert_allclose(dilate(flat, dilation_kernel(3)).numpy(), 0.2, atol=1e-7)
    spot = torch.zeros((1, 5, 5))
    spot[0, 2, 2] = 0.8
    w = torch.tensor([[0.0, 0.5, 0.0], [0.5, 1.0, 0.5], [0.0, 0.5, 0.0]])[None, None]
    out = dilate(spot, w)[0].numpy()
    assert out[2, 2] == pytest.approx(0.8) and out[1, 2] == pytest.approx(0.4)
    assert out[1, 1] == 0.0 and out[0, 2] == 0.0
