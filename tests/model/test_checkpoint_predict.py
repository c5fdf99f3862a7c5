"""Checkpoint round trip, model versions, and Mask2Former-style scoring in predict."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from autolabel.model.checkpoint import load_checkpoint, model_version, save_checkpoint
from autolabel.model.polymap import build_model, tiny_config
from autolabel.predict import postprocess, predict_instances
from autolabel.tracing.vectorize import CLASS_PROB, MASK_AREA, MASK_PROB

torch.set_num_threads(1)


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    cfg = tiny_config(in_channels=3)
    model = build_model(cfg)
    # Move BN running stats off their init so buffers are checked too.
    model.train()
    model(torch.randn(2, 3, 32, 16))
    model.eval()
    path = tmp_path / "m.pt"
    version = save_checkpoint(path, model, cfg, meta={"data": "unit"})
    loaded = load_checkpoint(path)
    assert loaded.config == cfg and loaded.version == version and loaded.meta == {"data": "unit"}
    assert not loaded.model.training
    x = torch.randn(2, 3, 32, 16)
    with torch.no_grad():
        a, b = model(x)[-1], loaded.model(x)[-1]
    assert torch.equal(a["pred_masks"], b["pred_masks"])
    assert torch.equal(a["pred_logits"], b["pred_logits"])
    assert not path.with_name("m.pt.tmp").exists()


def test_version_depends_on_weights_and_config():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = build_model(cfg)
    sd = model.state_dict()
    v0 = model_version(cfg, sd)
    assert model_version(cfg, {k: v.clone() for k, v in sd.items()}) == v0
    changed = {k: v.clone() for k, v in sd.items()}
    changed["decoder.class_embed.bias"][0] += 1e-3
    assert model_version(cfg, changed) != v0
    other = type(cfg).from_dict({**cfg.to_dict(), "in_channels": 9})
    assert model_version(other, sd) != v0


def test_bad_checkpoint_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.pt"):
        load_checkpoint(junk)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(1)}, foreign)
    with pytest.raises(ValueError, match="not an autolabel checkpoint"):
        load_checkpoint(foreign)


def test_postprocess_scores_and_order():
    """score = class prob x mean mask prob over the binarised mask; argmax real class."""
    q, h, w = 3, 4, 6
    logits = torch.tensor([[4.0, 0.0, 0.0, 0.0], [0.0, 0.0, 3.0, 0.0], [0.0, 0.0, 0.0, 5.0]])
    masks = torch.full((q, 2, 3), -4.0)
    masks[0, 0, :] = 2.0  # top row on
    masks[1, :, 0] = 1.0  # left column on
    masks[2] = 3.0  # no-object query: must be dropped whatever its mask
    out = postprocess(
        {"pred_logits": logits[None], "pred_masks": masks[None]}, (h, w), score_threshold=0.1
    )[0]
    prob = logits.softmax(-1)
    up = torch.nn.functional.interpolate(
        masks[None], size=(h, w), mode="bilinear", align_corners=False
    )[0]
    want = []
    for i, c in ((0, 0), (1, 2)):
        on = up[i] > 0
        want.append((float(prob[i, c] * up[i].sigmoid()[on].mean()), c, on.numpy()))
    want.sort(key=lambda t: -t[0])
    assert out.class_ids.tolist() == [c for _, c, _ in want]
    np.testing.assert_allclose(out.scores, [s for s, _, _ in want], rtol=1e-5)
    for m, (_, _, on) in zip(out.masks, want, strict=True):
        np.testing.assert_array_equal(m, on)
    assert out.masks.dtype == bool and out.masks.shape == (2, h, w)
    # the score's two factors are kept apart, with the mask's area (query_attrs)
    for k, (_, c, on) in enumerate(want):
        i = [0, 1][[0, 2].index(c)]
        assert out.class_probs[k] == pytest.approx(float(prob[i, c]), rel=1e-5)
        assert out.mask_probs[k] == pytest.approx(float(up[i].sigmoid()[on].mean()), rel=1e-5)
    np.testing.assert_allclose(out.class_probs * out.mask_probs, out.scores, rtol=1e-5)
    attrs = out.query_attrs()
    assert [int(a[MASK_AREA]) for a in attrs] == [int(on.sum()) for _, _, on in want]
    assert [float(a[CLASS_PROB]) for a in attrs] == pytest.approx(out.class_probs, abs=1e-4)
    assert [float(a[MASK_PROB]) for a in attrs] == pytest.approx(out.mask_probs, abs=1e-4)
    sub = out.subset(np.array([1]))
    assert sub.class_ids.tolist() == [want[1][1]] and sub.mask_probs[0] == out.mask_probs[1]
    # a threshold above both scores leaves nothing, with consistent empty shapes
    none = postprocess(
        {"pred_logits": logits[None], "pred_masks": masks[None]}, (h, w), score_threshold=0.99
    )[0]
    assert len(none) == 0 and none.masks.shape == (0, h, w) and none.query_attrs() == []


def test_mask_threshold_moves_the_cut():
    """A mask probability of 0.4 everywhere is no instance at the default cut (0.5) and a whole
    tile at 0.3, scored over that mask."""
    from autolabel.predict import _Queries, _scored

    q = _Queries(torch.full((1, 4, 5), 0.4), torch.tensor([2]), torch.tensor([0.9]))
    assert len(_scored(q, score_threshold=0.1, min_mask_px=1)) == 0
    out = _scored(q, score_threshold=0.1, min_mask_px=1, mask_threshold=0.3)
    assert out.masks.shape == (1, 4, 5) and out.masks.all()
    np.testing.assert_allclose(out.scores, [0.9 * 0.4], rtol=1e-5)


def test_predict_instances_batches_like_single_tiles():
    torch.manual_seed(0)
    model = build_model(tiny_config(in_channels=2))
    model.train()
    x = torch.randn(3, 2, 40, 20)
    batched = predict_instances(model, x, score_threshold=0.0, batch_size=2)
    assert model.training  # mode restored
    single = predict_instances(model, x[1], score_threshold=0.0)
    assert len(batched) == 3 and batched[1].masks.shape[1:] == (40, 20)
    np.testing.assert_array_equal(batched[1].class_ids, single[0].class_ids)
    np.testing.assert_allclose(batched[1].scores, single[0].scores, rtol=1e-4, atol=1e-6)


class _MaskOracle(torch.nn.Module):
    """Stands in for a trained model: fixed class logits and mask logits (what predict's
    post-processing and the vectorizer consume), to test the wiring into elements."""

    def __init__(self, logits: torch.Tensor, masks: torch.Tensor):
        super().__init__()
        self.p = torch.nn.Parameter(torch.zeros(1))
        self.logits, self.masks = logits, masks

    def forward(self, bev):
        b = bev.shape[0]
        return [
            {
                "pred_logits": self.logits.expand(b, -1, -1),
                "pred_masks": self.masks.expand(b, -1, -1, -1),
            }
        ]


def test_predict_elements_vectorizes_the_instances():
    from autolabel.grid import BevGrid
    from autolabel.predict import predict_elements

    grid = BevGrid()
    h, w = grid.shape
    masks = torch.full((1, 3, h, w), -10.0)
    masks[0, 0, 20:180, 30:32] = 10.0  # a divider along x
    masks[0, 1, 60:80, 50:90] = 10.0  # a crossing rectangle
    logits = torch.full((1, 3, 4), -10.0)
    logits[0, 0, 0] = 10.0
    logits[0, 1, 1] = 10.0
    logits[0, 2, 3] = 10.0  # no-object
    model = _MaskOracle(logits, masks)
    (els,) = predict_elements(model, torch.zeros(1, 8, h, w), grid)
    assert sorted(e.class_id for e in els) == [0, 1]
    crossing = next(e for e in els if e.class_id == 1)
    x_lo, y_lo = grid.to_m(np.array([[90.0, 80.0]]))[0]  # (u=col, v=row) corners
    x_hi, y_hi = grid.to_m(np.array([[50.0, 60.0]]))[0]
    xs, ys = crossing.points[:, 0], crossing.points[:, 1]
    assert abs(xs.min() - x_lo) < 0.5 and abs(xs.max() - x_hi) < 0.5
    assert abs(ys.min() - y_lo) < 0.5 and abs(ys.max() - y_hi) < 0.5
    assert all(e.score > 0.9 for e in els)
    with pytest.raises(ValueError, match="does not match grid"):
        predict_elements(model, torch.zeros(1, 8, 100, 50), grid)


def test_flip_merge_pairs_same_class_overlaps_and_halves_the_rest():
    """Two passes' queries: an overlapping same-class pair is averaged (mask probabilities and
    class probability), a query of another class or without a partner keeps its mask at half
    its class probability."""
    from autolabel.predict import _merge_flipped, _Queries, _scored

    h, w = 10, 8
    pa, pb = torch.zeros(2, h, w), torch.zeros(2, h, w)
    pa[0, 2:8, 1:3] = 0.9  # a divider
    pb[0, 2:8, 1:3] = 0.7  # the same divider in the mirrored pass
    pa[1, 0:3, 5:8] = 0.8  # a crossing only pass a found
    pb[1, 0:3, 5:8] = 0.8  # the same place, but a boundary: no pair across classes
    a = _Queries(pa, torch.tensor([0, 1]), torch.tensor([0.9, 0.8]))
    b = _Queries(pb, torch.tensor([0, 2]), torch.tensor([0.7, 0.6]))
    merged = _merge_flipped(a, b, min_iou=0.5, unmatched=0.5)
    assert merged.class_ids.tolist() == [0, 1, 2]
    np.testing.assert_allclose(merged.class_prob.numpy(), [0.8, 0.4, 0.3], rtol=1e-6)
    np.testing.assert_allclose(merged.prob[0].numpy(), ((pa[0] + pb[0]) / 2).numpy())
    out = _scored(merged, score_threshold=0.5, min_mask_px=1)
    assert out.class_ids.tolist() == [0]  # the unpaired ones fall under the threshold
    np.testing.assert_allclose(out.scores, [0.8 * 0.8], rtol=1e-5)
    # the pairing IoU: a shifted copy overlapping by 1/3 pairs at 0.3, not at 0.5
    pc = torch.zeros(1, h, w)
    pc[0, 2:8, 2:4] = 0.7
    c = _Queries(pc, torch.tensor([0]), torch.tensor([0.7]))
    one = _Queries(pa[:1], torch.tensor([0]), torch.tensor([0.9]))
    assert len(_merge_flipped(one, c, min_iou=0.5, unmatched=0.5).class_ids) == 2
    assert len(_merge_flipped(one, c, min_iou=0.3, unmatched=0.5).class_ids) == 1
    # empty passes merge to nothing, with consistent shapes
    empty = _Queries(torch.zeros(0, h, w), torch.zeros(0, dtype=torch.long), torch.zeros(0))
    none = _merge_flipped(empty, empty, min_iou=0.5, unmatched=0.5)
    assert (
        none.prob.shape == (0, h, w) and len(_scored(none, score_threshold=0.5, min_mask_px=1)) == 0
    )


def test_flip_tta_sees_the_mirrored_tile():
    """predict_instances(flip_tta=True) runs the model on the tile and on its y-mirror and
    mirrors the second pass's masks back: what both passes find scores as one, what only the
    mirrored pass finds comes at TTA_UNMATCHED times its class probability, at its place in
    the tile."""
    from autolabel.predict import TTA_UNMATCHED

    h, w = 20, 10

    class Lines(torch.nn.Module):  # a line where channel 0 is bright (left half only)
        def __init__(self, left_only: bool):
            super().__init__()
            self.p = torch.nn.Parameter(torch.zeros(1))
            self.left_only = left_only

        def forward(self, bev):
            on = bev[:, :1] > 0.5
            if self.left_only:
                on[..., w // 2 :] = False
            logits = torch.tensor([[[10.0, -10.0, -10.0, -10.0]]]).expand(len(bev), -1, -1)
            return [{"pred_logits": logits, "pred_masks": torch.where(on, 10.0, -10.0)}]

    x = torch.zeros(1, 1, h, w)
    x[0, 0, :, w - 2] = 1.0
    (both,) = predict_instances(Lines(left_only=False), x, flip_tta=True)
    assert len(both) == 1 and both.scores[0] > 0.99
    np.testing.assert_array_equal(both.masks[0], x[0, 0].numpy() > 0.5)
    assert len(predict_instances(Lines(left_only=True), x)[0]) == 0  # on the right: unseen
    (mirror,) = predict_instances(Lines(left_only=True), x, flip_tta=True, score_threshold=0.3)
    assert len(mirror) == 1 and abs(float(mirror.scores[0]) - TTA_UNMATCHED) < 1e-3
    np.testing.assert_array_equal(mirror.masks[0], x[0, 0].numpy() > 0.5)
