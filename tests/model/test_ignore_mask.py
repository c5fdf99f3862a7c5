"""The ignore mask: cells a target marks "ignore" change no gradient (losses and matching leave
them out), it survives the shard format, augmentation and collation, and without it the losses
are those of before."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from autolabel.dataset import (
    Augmentation,
    SampleDataset,
    TrainSample,
    augment_sample,
    collate,
    load_shard,
    save_shard,
)
from autolabel.grid import BevGrid
from autolabel.model.criterion import build_criterion
from autolabel.model.polymap import build_model, tiny_config

torch.set_num_threads(1)
H, W = 40, 20  # GT resolution; predictions at stride 2
GRID = BevGrid(x_min_m=-6.0, x_max_m=6.0, y_min_m=-3.0, y_max_m=3.0, resolution_m=0.3)
# ignored: rows 0-15 (the front of the patch); at stride 2 the cells of rows 0-7, of which
# rows 0-5 reach no GT pixel outside the block through the bilinear upsampling
IGNORE = np.zeros((H, W), bool)
IGNORE[:16] = True


def _targets(rng: np.random.Generator) -> list[dict[str, torch.Tensor]]:
    out = []
    for b in range(2):
        masks = np.zeros((3, H, W), bool)
        masks[0, 4:36, 5 + b : 7 + b] = True  # a divider through both regions
        masks[1, 20:26, :] = True  # a crossing in the observed part
        masks[2, :, 14:] = True  # a boundary region
        out.append(
            {
                "labels": torch.tensor([0, 1, 2]),
                "masks": torch.from_numpy(masks),
                "ignore": torch.from_numpy(IGNORE.copy()),
            }
        )
    return out


def _predictions(rng: np.random.Generator) -> list[dict[str, torch.Tensor]]:
    preds = []
    for _ in range(2):  # an auxiliary layer and the final one
        preds.append(
            {
                "pred_logits": torch.tensor(rng.normal(size=(2, 6, 4)), dtype=torch.float32),
                "pred_masks": torch.tensor(
                    rng.normal(size=(2, 6, H // 2, W // 2)), dtype=torch.float32
                ),
            }
        )
    preds[-1]["sem_logits"] = torch.tensor(
        rng.normal(size=(2, 3, H // 2, W // 2)), dtype=torch.float32
    )
    return preds


def _grads(preds, targets) -> tuple[float, list[torch.Tensor]]:  # type: ignore[no-untyped-def]
    leaves = [{k: v.clone().requires_grad_(True) for k, v in p.items()} for p in preds]
    loss = build_criterion(num_classes=3)(leaves, targets)["loss"]
    loss.backward()
    return float(loss.detach()), [t.grad for p in leaves for t in p.values()]


def _perturb_ignored(preds, targets, rng):  # type: ignore[no-untyped-def]
    """What the prediction and the target hold inside the ignored block, changed at random."""
    new_t = []
    for t in targets:
        m = t["masks"].clone()
        flip = torch.from_numpy(rng.random(m.shape) < 0.5) & t["ignore"]
        new_t.append({**t, "masks": m ^ flip})
    new_p = []
    for p in preds:
        q = dict(p)
        for key in ("pred_masks", "sem_logits"):
            if key in q:
                v = q[key].clone()
                v[..., :6, :] = torch.tensor(
                    rng.normal(scale=20.0, size=v[..., :6, :].shape), dtype=v.dtype
                )
                q[key] = v
        new_p.append(q)
    return new_p, new_t


def test_ignored_pixels_change_no_gradient() -> None:
    rng = np.random.default_rng(0)
    preds, targets = _predictions(rng), _targets(rng)
    loss, grads = _grads(preds, targets)
    p2, t2 = _perturb_ignored(preds, targets, rng)
    assert not torch.equal(p2[-1]["pred_masks"], preds[-1]["pred_masks"])
    assert not all(torch.equal(a["masks"], b["masks"]) for a, b in zip(t2, targets, strict=True))
    loss2, grads2 = _grads(p2, t2)
    assert loss2 == loss
    for g, g2 in zip(grads, grads2, strict=True):
        assert torch.equal(g, g2)
    # and no gradient reaches the perturbed prediction cells at all
    for key, g in zip([k for p in preds for k in p], grads, strict=True):
        if key in ("pred_masks", "sem_logits"):
            assert torch.count_nonzero(g[..., :6, :]) == 0


def test_the_same_perturbation_outside_the_mask_changes_gradients() -> None:
    """The control: without the ignore mask the very same change moves the gradients."""
    rng = np.random.default_rng(0)
    preds, targets = _predictions(rng), _targets(rng)
    plain = [{k: v for k, v in t.items() if k != "ignore"} for t in targets]
    _, grads = _grads(preds, plain)
    p2, t2 = _perturb_ignored(preds, targets, rng)
    _, grads2 = _grads(p2, [{k: v for k, v in t.items() if k != "ignore"} for t in t2])
    assert not all(torch.equal(g, g2) for g, g2 in zip(grads, grads2, strict=True))


def test_an_all_false_ignore_mask_gives_the_losses_of_no_mask() -> None:
    rng = np.random.default_rng(1)
    preds, targets = _predictions(rng), _targets(rng)
    none = [{k: v for k, v in t.items() if k != "ignore"} for t in targets]
    zero = [{**t, "ignore": torch.zeros(H, W, dtype=torch.bool)} for t in targets]
    loss_none, g_none = _grads(preds, none)
    loss_zero, g_zero = _grads(preds, zero)
    assert loss_zero == pytest.approx(loss_none, rel=1e-6)
    for a, b in zip(g_none, g_zero, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


def test_model_parameters_get_the_same_gradient_whatever_ignored_gt_says() -> None:
    torch.manual_seed(0)
    model = build_model(tiny_config(in_channels=8))
    model.train()
    bev = torch.randn(2, 8, H, W)
    rng = np.random.default_rng(2)
    targets = _targets(rng)
    _, t2 = _perturb_ignored([], targets, rng)
    crit = build_criterion(num_classes=3)

    def grads(tg):  # type: ignore[no-untyped-def]
        model.zero_grad(set_to_none=True)
        crit(model(bev), tg)["loss"].backward()
        return [p.grad.clone() for p in model.parameters() if p.grad is not None]

    a, b = grads(targets), grads(t2)
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)


def _sample(ignore: np.ndarray | None) -> TrainSample:
    masks = np.zeros((2, H, W), bool)
    masks[0, 2:38, 4:6] = True
    masks[1, :, 14:] = True
    bev = np.random.default_rng(3).random((8, H, W)).astype(np.float32)
    return TrainSample(token="t", bev=bev, masks=masks, class_ids=[0, 2], ignore=ignore)


def test_shard_round_trip_augmentation_and_collate(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with_mask = _sample(IGNORE)
    without = _sample(None)
    path = save_shard(tmp_path / "cache" / "a", [with_mask, without])
    back = load_shard(path)
    assert np.array_equal(back[0].ignore, IGNORE) and back[1].ignore is None
    # a mirrored sample's ignore mask is mirrored with it
    flip = Augmentation(flip_y_prob=1.0, max_rotation_deg=0.0, channel_dropout_prob=0.0,
                        cell_dropout_prob=0.0)  # fmt: skip
    lopsided = IGNORE.copy()
    lopsided[30:, :3] = True
    out = augment_sample(_sample(lopsided), flip, GRID, np.random.default_rng(0))
    assert np.array_equal(out.ignore, lopsided[:, ::-1])
    # a rotation keeps the ignored block where the masks go and ignores what rotates in
    rot = Augmentation(flip_y_prob=0.0, max_rotation_deg=5.0, channel_dropout_prob=0.0,
                       cell_dropout_prob=0.0)  # fmt: skip
    out = augment_sample(_sample(np.zeros((H, W), bool)), rot, GRID, np.random.default_rng(0))
    assert out.ignore is not None and 0 < out.ignore.sum() < 0.1 * H * W
    assert out.ignore[0].any() or out.ignore[-1].any()  # a corner rotated in
    ds = SampleDataset(tmp_path / "cache", grid=GRID)
    _, targets, _ = collate([ds[0], ds[1]])
    assert (
        torch.equal(targets[0]["ignore"], torch.from_numpy(IGNORE)) and "ignore" not in targets[1]
    )
    with pytest.raises(ValueError, match="ignore must be"):
        _sample(np.zeros((3, 3), bool))
