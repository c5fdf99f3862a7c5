"""The training-sample cache: shard round trip and class-consistent augmentation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from autolabel.dataset import (
    Augmentation,
    SampleDataset,
    TrainSample,
    augment_sample,
    collate,
    iter_samples,
    load_samples,
    load_shard,
    mix_parts,
    save_shard,
    widen_dividers,
)
from autolabel.elements import MapElement
from autolabel.grid import BevGrid

GRID = BevGrid(x_min_m=-6.0, x_max_m=6.0, y_min_m=-3.0, y_max_m=3.0, resolution_m=0.3)  # 40 x 20


def _sample(rng: np.random.Generator, token: str, k: int, c: int = 3) -> TrainSample:
    h, w = GRID.shape
    masks = rng.random((k, h, w)) > 0.7
    els = tuple(
        MapElement(
            class_id=int(rng.integers(0, 3)),
            points=rng.normal(size=(int(rng.integers(3, 6)), 2)),
            score=0.5,
        )
        for _ in range(int(rng.integers(0, 3)))
    )
    return TrainSample(
        token=token,
        bev=rng.normal(size=(c, h, w)).astype(np.float32),
        masks=masks,
        class_ids=rng.integers(0, 3, k),
        elements=els,
    )


def test_shard_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    samples = [_sample(rng, f"tok{i}", k) for i, k in enumerate([3, 0, 5])]
    path = save_shard(tmp_path / "cache" / "shard-000", samples)
    assert path.name == "shard-000.npz" and not list(path.parent.glob("*.tmp"))
    back = load_shard(path)
    assert [s.token for s in back] == ["tok0", "tok1", "tok2"]
    for a, b in zip(samples, back, strict=True):
        np.testing.assert_array_equal(a.bev, b.bev)
        np.testing.assert_array_equal(a.masks, b.masks)
        np.testing.assert_array_equal(a.class_ids, b.class_ids)
        assert b.masks.dtype == bool and b.class_ids.dtype == np.int64 and b.bev.dtype == np.float32
        assert len(a.elements) == len(b.elements)
        for ea, eb in zip(a.elements, b.elements, strict=True):
            assert ea.class_id == eb.class_id
            np.testing.assert_array_equal(ea.points, eb.points)
    # masks are stored packed: the file is far smaller than the raw bool masks
    raw = sum(s.masks.size for s in samples)
    assert path.stat().st_size < raw / 2 + sum(s.bev.nbytes for s in samples)


def test_cache_dir_order_and_errors(tmp_path):
    rng = np.random.default_rng(1)
    save_shard(tmp_path / "b", [_sample(rng, "b0", 1)])
    save_shard(tmp_path / "a", [_sample(rng, "a0", 2), _sample(rng, "a1", 1)])
    assert [s.token for s in iter_samples(tmp_path)] == ["a0", "a1", "b0"]
    (tmp_path / "junk.npz").write_bytes(b"nope")
    with pytest.raises(ValueError, match="junk.npz"):
        list(iter_samples(tmp_path))
    with pytest.raises(ValueError, match="share"):
        save_shard(tmp_path / "mixed", [_sample(rng, "x", 1, c=3), _sample(rng, "y", 1, c=4)])
    with pytest.raises(FileNotFoundError):
        list(iter_samples(tmp_path / "absent"))
    with pytest.raises(ValueError, match="class_ids"):
        TrainSample(token="t", bev=np.zeros((1, 4, 4)), masks=np.zeros((1, 4, 4)), class_ids=[3])


def _write_mix(path, entries) -> None:
    path.write_text(json.dumps({"caches": entries}))


def test_mix_file_lists_caches_with_repeats(tmp_path):
    rng = np.random.default_rng(2)
    save_shard(tmp_path / "a" / "s0", [_sample(rng, "a0", 1), _sample(rng, "a1", 2)])
    save_shard(tmp_path / "b" / "s0", [_sample(rng, "b0", 1)])
    (tmp_path / "mixes").mkdir()
    mix = tmp_path / "mixes" / "m.json"
    _write_mix(mix, [{"path": "../a"}, {"path": "../b", "repeat": 3}])  # relative to the file
    assert mix_parts(mix) == [(tmp_path / "a", 1), (tmp_path / "b", 3)]
    assert mix_parts(tmp_path / "a") == [(tmp_path / "a", 1)]
    tokens = ["a0", "a1", "b0", "b0", "b0"]
    assert [s.token for s in iter_samples(mix)] == tokens
    samples = load_samples(mix)
    assert [s.token for s in samples] == tokens
    assert samples[2] is samples[3] is samples[4]  # a repeated part is held once
    ds = SampleDataset(mix, grid=GRID, augmentation=Augmentation(), seed=0)
    assert len(ds) == 5
    # each repeat of a sample is augmented with its own draw
    items = [ds[i]["bev"] for i in (2, 3)]
    assert not torch.equal(items[0], items[1])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("not json", "not readable JSON"),
        ('{"cache": []}', 'one key, "caches"'),
        ('{"caches": []}', "non-empty list"),
        ('{"caches": [{"path": "a", "repeats": 2}]}', r"caches\[0\]: expected"),
        ('{"caches": [{"path": "a", "repeat": 0}]}', "repeat must be an integer >= 1"),
        ('{"caches": [{"path": "a", "repeat": 1.5}]}', "repeat must be an integer >= 1"),
        ('{"caches": [{"path": ""}]}', "non-empty string"),
        ('{"caches": [{"path": "a"}, {"path": "other.json"}]}', r"caches\[1\].*a mix lists caches"),
    ],
)
def test_bad_mix_file_is_named(tmp_path, text, match):
    rng = np.random.default_rng(3)
    save_shard(tmp_path / "a" / "s0", [_sample(rng, "a0", 1)])
    mix = tmp_path / "m.json"
    mix.write_text(text)
    with pytest.raises(ValueError, match=match):
        mix_parts(mix)
    assert mix.read_text() == text  # the file is left as it was


def test_mix_with_a_missing_cache_or_file(tmp_path):
    mix = tmp_path / "m.json"
    _write_mix(mix, [{"path": "absent"}])
    with pytest.raises(FileNotFoundError, match=r"caches\[0\]: no sample cache at .*absent"):
        list(iter_samples(mix))
    with pytest.raises(FileNotFoundError, match="no mix file"):
        mix_parts(tmp_path / "nope.json")


def _coded_sample() -> TrainSample:
    """Channel 0 of the input paints the union of the masks, so input and GT must move together."""
    h, w = GRID.shape
    masks = np.zeros((3, h, w), bool)
    masks[0, 2:38, 4] = True  # divider left of centre
    masks[1, 5:12, 8:18] = True  # crossing
    masks[2, :, 16:] = True  # boundary region on the right
    bev = np.zeros((3, h, w), np.float32)
    bev[0] = masks.any(0)
    bev[2] = 1.0  # "observed"
    return TrainSample(token="c", bev=bev, masks=masks, class_ids=np.array([0, 1, 2]))


def test_flip_mirrors_input_and_masks_together():
    s = _coded_sample()
    aug = Augmentation(
        flip_y_prob=1.0,
        max_rotation_deg=0,
        intensity_channels=(),
        observed_channels=(2,),
        channel_dropout_prob=0,
        cell_dropout_prob=0,
    )
    out = augment_sample(s, aug, GRID, np.random.default_rng(0))
    np.testing.assert_array_equal(out.masks, s.masks[:, :, ::-1])
    np.testing.assert_array_equal(out.bev, s.bev[:, :, ::-1])
    np.testing.assert_array_equal(out.class_ids, s.class_ids)
    # an asymmetric patch would move the ego: no flip there
    skew = BevGrid(x_min_m=-6.0, x_max_m=6.0, y_min_m=-2.4, y_max_m=3.6, resolution_m=0.3)
    same = augment_sample(s, aug, skew, np.random.default_rng(0))
    np.testing.assert_array_equal(same.masks, s.masks)


def test_rotation_keeps_input_and_masks_aligned():
    s = _coded_sample()
    aug = Augmentation(
        flip_y_prob=0,
        max_rotation_deg=8,
        intensity_channels=(),
        observed_channels=(2,),
        channel_dropout_prob=0,
        cell_dropout_prob=0,
    )
    for seed in range(3):
        out = augment_sample(s, aug, GRID, np.random.default_rng(seed))
        assert out.class_ids.tolist() == [0, 1, 2]
        assert not np.array_equal(out.masks, s.masks)  # it did rotate
        painted = out.bev[0] > 0.5
        union = out.masks.any(0)
        inner = np.zeros_like(union)
        inner[3:-3, 3:-3] = True  # corners: masks replicate, the input is unobserved there
        iou = (painted & union & inner).sum() / ((painted | union) & inner).sum()
        assert iou > 0.8, iou
        # the ego cell is a pivot: the raster at the ego stays where it was
        r, c = GRID.ego_px()
        assert out.masks[2, r, c] == s.masks[2, r, c]


def test_intensity_scale_and_dropout_and_determinism(tmp_path):
    rng = np.random.default_rng(3)
    save_shard(tmp_path / "s", [_sample(rng, f"t{i}", 2) for i in range(4)])
    aug = Augmentation(
        flip_y_prob=0.5,
        max_rotation_deg=0,
        intensity_scale=(2.0, 2.0),
        intensity_channels=(0,),
        observed_channels=(2,),
        channel_dropout_prob=0,
        cell_dropout_prob=0,
    )
    ds = SampleDataset(tmp_path, grid=GRID, augmentation=aug, seed=7)
    plain = SampleDataset(tmp_path, grid=GRID)
    item, base = ds[1], plain[1]
    flipped = not torch.equal(item["masks"], base["masks"])
    ref = base["bev"].flip(-1) if flipped else base["bev"]
    torch.testing.assert_close(item["bev"][0], 2.0 * ref[0])
    torch.testing.assert_close(item["bev"][1:], ref[1:])
    assert torch.equal(ds[1]["bev"], item["bev"])  # same (seed, epoch, index): same sample
    # over a few epochs, the flip draws differ (p = 0.5)
    draws = set()
    for e in range(8):
        ds.set_epoch(e)
        draws.add(torch.equal(ds[1]["masks"], base["masks"]))
    assert draws == {True, False}

    drop = Augmentation(
        flip_y_prob=0,
        max_rotation_deg=0,
        intensity_channels=(),
        observed_channels=(2,),
        channel_dropout_prob=1.0,
        cell_dropout_prob=1.0,
        max_cell_dropout=0.5,
    )
    out = augment_sample(plain.samples[0], drop, GRID, np.random.default_rng(0))
    zero_channels = [c for c in range(3) if not out.bev[c].any()]
    assert len(zero_channels) == 1 and zero_channels[0] != 2
    assert 0 < (out.bev[2] == 0).mean() < 0.6  # some cells dropped, observed flag with them

    bev, targets, tokens = collate([ds[0], ds[2]])
    assert bev.shape == (2, 3, *GRID.shape) and tokens == ["t0", "t2"]
    assert targets[0]["masks"].dtype == torch.bool and targets[0]["labels"].dtype == torch.int64


def test_default_channels_match_bev_features():
    from autolabel.bev import BEV_CHANNELS

    aug = Augmentation()
    assert [BEV_CHANNELS[c] for c in aug.intensity_channels] == ["intensity_mean", "intensity_max"]
    assert [BEV_CHANNELS[c] for c in aug.observed_channels] == ["observed"]


def test_widen_dividers_only_touches_dividers(tmp_path):
    h, w = GRID.shape
    masks = np.zeros((2, h, w), bool)
    masks[0, :, 10] = True  # a 1-px divider
    masks[1, 5:8, 12] = True  # a thin crossing (not widened)
    out = widen_dividers(masks, np.array([0, 1]), 3)
    assert out[0, :, 9:12].all() and out[0].sum() == 3 * h
    assert (out[1] == masks[1]).all() and masks[0].sum() == h  # the input is not modified
    assert widen_dividers(masks, np.array([0, 1]), 1) is masks
    with pytest.raises(ValueError, match="odd"):
        widen_dividers(masks, np.array([0, 1]), 2)
    save_shard(
        tmp_path / "a.npz",
        [TrainSample("t", np.zeros((3, h, w), np.float32), masks, np.array([0, 1]))],
    )
    item = SampleDataset(tmp_path, grid=GRID, divider_width_px=3)[0]
    assert int(item["masks"][0].sum()) == 3 * h
    with pytest.raises(ValueError, match="divider_width_px"):
        SampleDataset(tmp_path, grid=GRID, divider_width_px=0)


def test_augmentation_for_each_input_setting_finds_its_channels():
    from autolabel.model_input import INPUT_CHANNELS

    assert Augmentation.for_channels(INPUT_CHANNELS["lidar"]) == Augmentation()
    cam = Augmentation.for_channels(INPUT_CHANNELS["camera"])
    assert (cam.intensity_channels, cam.brightness_channels, cam.observed_channels) == (
        (),
        (0, 1),
        (4,),
    )
    fused = Augmentation.for_channels(INPUT_CHANNELS["fused"], channel_dropout_prob=0.0)
    assert fused.intensity_channels == (0, 1) and fused.brightness_channels == (8, 9)
    assert fused.observed_channels == (7, 12) and fused.channel_dropout_prob == 0.0


def test_camera_brightness_gain_is_its_own_draw_and_stays_in_range():
    from autolabel.model_input import INPUT_CHANNELS

    h, w = GRID.shape
    bev = np.full((13, h, w), 0.7, np.float32)
    s = TrainSample(token="f", bev=bev, masks=np.zeros((0, h, w), bool), class_ids=[])
    aug = Augmentation.for_channels(
        INPUT_CHANNELS["fused"],
        flip_y_prob=0,
        max_rotation_deg=0,
        intensity_scale=(1.5, 2.0),
        channel_dropout_prob=0,
        cell_dropout_prob=0,
    )
    out = augment_sample(s, aug, GRID, np.random.default_rng(0))
    lidar_gain, cam = out.bev[0, 0, 0] / 0.7, out.bev[8:10]
    assert 1.5 - 1e-6 <= lidar_gain <= 2.0 + 1e-6
    assert np.all(cam == 1.0)  # 0.7 x >= 1.5, clipped to the luminance range
    np.testing.assert_array_equal(out.bev[[2, 3, 4, 5, 6, 7, 10, 11, 12]], np.float32(0.7))
