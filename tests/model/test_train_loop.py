"""The training loop on a tiny cache: runs, checkpoints, resumes exactly, validates."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from autolabel.dataset import TrainSample, save_shard
from autolabel.elements import MapElement
from autolabel.grid import BevGrid
from autolabel.model.checkpoint import load_checkpoint
from autolabel.model.polymap import tiny_config
from autolabel.train import TrainConfig, evaluate, lr_factor, train

torch.set_num_threads(1)
GRID = BevGrid(x_min_m=-6.0, x_max_m=6.0, y_min_m=-3.0, y_max_m=3.0, resolution_m=0.3)  # 40 x 20


def _samples(n: int, seed: int) -> list[TrainSample]:
    rng = np.random.default_rng(seed)
    h, w = GRID.shape
    out = []
    for i in range(n):
        masks = np.zeros((2, h, w), bool)
        col = int(rng.integers(3, 8))
        masks[0, 2:38, col : col + 2] = True  # divider
        masks[1, :, 14:] = True  # boundary region
        bev = np.zeros((8, h, w), np.float32)
        bev[0] = masks.any(0) + 0.1 * rng.normal(size=(h, w))
        bev[7] = 1.0
        x0, y0 = GRID.to_m(np.array([[col + 1.0, 2.0], [col + 1.0, 38.0]]))  # divider centre line
        els = (MapElement(class_id=0, points=np.stack([x0, y0])),)
        out.append(
            TrainSample(token=f"s{seed}-{i}", bev=bev, masks=masks, class_ids=[0, 2], elements=els)
        )
    return out


@pytest.fixture()
def cache(tmp_path):
    save_shard(tmp_path / "train" / "a", _samples(5, 0))
    save_shard(tmp_path / "val" / "a", _samples(2, 1))
    return tmp_path


def _cfg(cache, out, **kw) -> TrainConfig:
    base = dict(
        data=cache / "train",
        out=out,
        epochs=2,
        batch_size=2,
        lr=2e-3,
        warmup_steps=2,
        checkpoint_every=1,
        log_every=1,
        model=tiny_config(in_channels=8),
        grid=GRID,
        seed=3,
    )
    return TrainConfig(**(base | kw))


@pytest.mark.parametrize("schedule", ["poly", "cosine"])
def test_lr_schedule(schedule):
    f = [lr_factor(s, warmup_steps=2, total_steps=10, schedule=schedule) for s in range(11)]
    assert f[0] == 0.5 and f[1] == 1.0 and f[10] == pytest.approx(0.0)
    assert all(a >= b for a, b in zip(f[1:], f[2:], strict=False))
    # halfway through the decay (step 6 of 2..10): half a cosine is at 1/2, poly at 0.5 ** 0.9
    assert f[6] == pytest.approx(0.5 if schedule == "cosine" else 0.5**0.9)
    # the cosine stays flat near both ends, poly drops fastest at its end
    if schedule == "cosine":
        assert 1.0 - f[3] < f[3] - f[4] and f[9] < f[8] - f[9]
    with pytest.raises(ValueError, match="schedule must be one of"):
        lr_factor(5, warmup_steps=2, total_steps=10, schedule="step")


@pytest.mark.parametrize(("schedule", "ema"), [("poly", None), ("cosine", 0.8)])
def test_train_resume_is_exact(cache, schedule, ema):
    full = train(_cfg(cache, cache / "full", schedule=schedule, ema=ema))
    assert full.steps == 6  # 2 epochs x ceil(5 / 2)

    class Stop(Exception):
        pass

    def stop_at_4(info):
        if info.step == 4:
            raise Stop

    with pytest.raises(Stop):
        train(_cfg(cache, cache / "cut", schedule=schedule, ema=ema), on_step=stop_at_4)
    resumed = train(_cfg(cache, cache / "cut", schedule=schedule, ema=ema), resume=True)
    assert resumed.steps == 6
    a = load_checkpoint(full.model_path)
    b = load_checkpoint(resumed.model_path)
    for k, v in a.model.state_dict().items():
        torch.testing.assert_close(b.model.state_dict()[k], v, rtol=1e-5, atol=1e-6)
    # the raw weights of last.pt, resumed too
    raw_a = torch.load(cache / "full" / "last.pt", weights_only=True)
    raw_b = torch.load(cache / "cut" / "last.pt", weights_only=True)
    for k, v in raw_a["state_dict"].items():
        torch.testing.assert_close(raw_b["state_dict"][k], v, rtol=1e-5, atol=1e-6)
    assert a.meta["schedule"] == schedule and a.meta["ema"] == ema
    assert a.meta["weights"] == ("raw" if ema is None else "ema")
    # the learning rate logged each step is the schedule's
    rows = (cache / "full" / "log.jsonl").read_text().splitlines()
    lrs = [json.loads(line)["lr"] for line in rows]
    f = [lr_factor(s, warmup_steps=2, total_steps=6, schedule=schedule) for s in range(1, 7)]
    assert lrs == pytest.approx([2e-3 * x for x in f])
    assert (cache / "full" / "epoch-000.pt").is_file() and (
        cache / "full" / "epoch-001.pt"
    ).is_file()
    rows = [json.loads(line) for line in (cache / "full" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [1, 2, 3, 4, 5, 6]
    # the resumed run continued at step 5 (mid-epoch 1), it did not start over
    cut_rows = [json.loads(line) for line in (cache / "cut" / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in cut_rows] == [1, 2, 3, 4, 5, 6]
    assert all(np.isfinite(r["loss"]) for r in rows)


def test_ema_weights_are_what_model_pt_holds_and_validation_scores(cache):
    """One step at decay 0.5 from a known start: model.pt holds the mean of the start and
    the raw weights after the step (last.pt's), and the validation figures are the EMA's."""
    from autolabel.dataset import iter_samples

    # a start that already predicts something (15 steps), so the figures can tell weights apart
    start = train(_cfg(cache, cache / "start", max_steps=15, epochs=100, augment=False))
    res = train(
        _cfg(
            cache,
            cache / "ema",
            max_steps=1,
            init=start.model_path,
            ema=0.5,
            val=cache / "val",
            val_score_threshold=0.0,  # every query: the figures see any change of the weights
        )
    )
    init = torch.load(start.model_path, weights_only=True)["state_dict"]
    last = torch.load(cache / "ema" / "last.pt", weights_only=True)
    saved = torch.load(res.model_path, weights_only=True)
    assert saved["meta"]["weights"] == "ema" and last["meta"]["weights"] == "raw"
    changed = 0
    for k, v in saved["state_dict"].items():
        if v.is_floating_point():
            want = 0.5 * init[k] + 0.5 * last["state_dict"][k]
            torch.testing.assert_close(v, want, rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(last["train_state"]["ema"][k], v)
            changed += not torch.equal(v, last["state_dict"][k])
    assert changed > 0  # the average is not the raw weights
    val = list(iter_samples(cache / "val"))
    ema_model = load_checkpoint(res.model_path).model
    assert res.val == evaluate(ema_model, val, GRID, score_threshold=0.0)
    raw = load_checkpoint(res.model_path).model
    raw.load_state_dict(last["state_dict"])
    assert res.val != evaluate(raw, val, GRID, score_threshold=0.0)


def test_resume_refuses_other_schedule_or_ema(cache):
    train(_cfg(cache, cache / "run", max_steps=2))
    with pytest.raises(ValueError, match="schedule 'poly' and ema None.*schedule 'cosine'"):
        train(_cfg(cache, cache / "run", max_steps=4, schedule="cosine"), resume=True)
    with pytest.raises(ValueError, match="ema 0.999"):
        train(_cfg(cache, cache / "run", max_steps=4, ema=0.999), resume=True)
    with pytest.raises(ValueError, match="ema must be a decay in"):
        _cfg(cache, cache / "run", ema=1.0)
    with pytest.raises(ValueError, match="schedule must be one of"):
        _cfg(cache, cache / "run", schedule="linear")


def test_max_steps_and_validation(cache):
    res = train(
        _cfg(
            cache,
            cache / "run",
            val=cache / "val",
            max_steps=7,
            epochs=5,
            epoch_checkpoint_every=2,
            val_every=2,
        )
    )
    assert res.steps == 7  # stops mid-epoch 2 (3 steps per epoch)
    rows = [json.loads(line) for line in (cache / "run" / "log.jsonl").read_text().splitlines()]
    # validated after epoch 1 (every 2nd epoch) and after the last step, not after epoch 0
    assert [r["step"] for r in rows if "val" in r] == [6, 7]
    assert sorted(p.name for p in (cache / "run").glob("epoch-*.pt")) == ["epoch-001.pt"]
    assert res.val is not None and res.val["num_samples"] == 2
    assert set(res.val["iou"]) == {"divider", "ped_crossing", "boundary"}
    assert "chamfer_ap" in res.val and "mAP" in res.val["chamfer_ap"]
    from autolabel.bev import BEV_CHANNELS
    from autolabel.predict import load_checkpoint

    assert tuple(load_checkpoint(res.model_path).channels) == BEV_CHANNELS  # what label builds
    cfgjson = json.loads((cache / "run" / "config.json").read_text())
    assert cfgjson["model"]["num_queries"] == tiny_config().num_queries


def test_evaluate_iou_is_one_for_a_perfect_model(cache):
    """Validation arithmetic on a model that cannot be wrong: IoU from predict == 1 when
    every query predicts the GT. A stand-in module returning the GT as logits."""
    samples = _samples(2, 5)

    class Oracle(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.p = torch.nn.Parameter(torch.zeros(1))

        def forward(self, bev):
            b = bev.shape[0]
            masks = torch.stack([torch.as_tensor(s.masks) for s in samples[:b]]).float() * 20 - 10
            logits = torch.full((b, 2, 4), -10.0)
            logits[:, 0, 0] = 10.0
            logits[:, 1, 2] = 10.0
            return [{"pred_logits": logits, "pred_masks": masks}]

    res = evaluate(Oracle(), samples, GRID, vectorize=False)
    assert res["iou"]["divider"] == pytest.approx(1.0) and res["iou"]["boundary"] == pytest.approx(
        1.0
    )
    assert res["iou"]["ped_crossing"] is None  # no GT and no prediction: undefined


def test_cli_train(cache, capsys):
    from autolabel.cli import main

    cfg_path = cache / "tiny.json"
    cfg_path.write_text(json.dumps(tiny_config(in_channels=8).to_dict()))
    out = cache / "cli-run"
    # the default grid is 200 x 100: train without augmentation on these 40 x 20 tiles
    rc = main(
        [
            "train",
            "--data",
            str(cache / "train"),
            "--out",
            str(out),
            "--model-config",
            str(cfg_path),
            "--max-steps",
            "2",
            "--batch",
            "2",
            "--no-augment",
            "--no-progress",
            "--threads",
            "1",
        ]
    )
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 2 and len(summary["model_version"]) == 12
    assert load_checkpoint(out / "model.pt").version == summary["model_version"]
    rc = main(["train", "--data", str(cache / "absent"), "--out", str(out), "--no-progress"])
    assert rc == 2
    # a mix file: its caches as it lists them, recorded in the run
    mix = cache / "mix.json"
    mix.write_text(json.dumps({"caches": [{"path": "train", "repeat": 2}]}))
    args = ["--out", str(cache / "mix-run"), "--model-config", str(cfg_path), "--max-steps", "1"]
    args += ["--no-augment", "--no-progress", "--threads", "1"]
    assert main(["train", "--data", str(mix), *args]) == 0
    capsys.readouterr()
    recorded = json.loads((cache / "mix-run" / "config.json").read_text())
    assert recorded["data_mix"] == [[str(cache / "train"), 2]]
    assert load_checkpoint(cache / "mix-run" / "model.pt").meta["data_mix"] == [
        [str(cache / "train"), 2]
    ]
    mix.write_text(json.dumps({"caches": [{"path": "train", "repeat": -1}]}))
    assert main(["train", "--data", str(mix), *args]) == 2
    assert "repeat must be an integer >= 1" in capsys.readouterr().err


def _fused_cache(root, n: int, seed: int):
    """A 13-channel (LiDAR + camera) cache whose channel c holds the value c everywhere, so a
    sliced sample shows which channels it got."""
    import json as _json

    from autolabel.model_input import INPUT_CHANNELS

    out = []
    for s in _samples(n, seed):
        bev = np.broadcast_to(np.arange(13, dtype=np.float32)[:, None, None], (13, *GRID.shape))
        out.append(
            TrainSample(
                token=s.token,
                bev=bev.copy(),
                masks=s.masks,
                class_ids=s.class_ids,
                elements=s.elements,
            )
        )
    save_shard(root / "a", out)
    (root / "channels.json").write_text(_json.dumps({"channels": list(INPUT_CHANNELS["fused"])}))
    return root


@pytest.mark.parametrize(
    ("kind", "first", "n"), [("lidar", 0, 8), ("camera", 8, 5), ("fused", 0, 13), (None, 0, 13)]
)
def test_train_takes_one_input_setting_of_a_fused_cache(tmp_path, kind, first, n):
    from autolabel.dataset import SampleDataset, select_channels
    from autolabel.model_input import INPUT_CHANNELS, channel_indices

    data = _fused_cache(tmp_path / "train", 3, 0)
    val = _fused_cache(tmp_path / "val", 2, 1)
    cfg = _cfg(
        tmp_path,
        tmp_path / "run",
        data=data,
        val=val,
        input=kind,
        epochs=1,
        model=tiny_config(in_channels=n),
    )
    res = train(cfg)
    loaded = load_checkpoint(res.model_path)
    assert loaded.channels == INPUT_CHANNELS[kind or "fused"]
    assert res.val is not None and res.val["num_samples"] == 2
    take = channel_indices(INPUT_CHANNELS["fused"], kind or "fused")
    assert take == list(range(first, first + n))
    ds = SampleDataset(data, grid=GRID, channels=take)
    assert ds.in_channels == n and float(ds[0]["bev"][0, 0, 0]) == first
    assert select_channels(ds.samples, [n - 1])[0].bev.shape == (1, *GRID.shape)


def test_train_refuses_a_setting_the_cache_lacks(cache, tmp_path):
    with pytest.raises(ValueError, match="camera input needs channels .'cam_grey_mean'"):
        train(_cfg(cache, tmp_path / "run", input="camera", model=tiny_config(in_channels=5)))
    with pytest.raises(ValueError, match="input must be one of"):
        _cfg(cache, tmp_path / "run", input="radar")


def test_init_starts_from_the_given_weights(cache):
    first = train(_cfg(cache, cache / "a", max_steps=3))
    # zero steps from --init: the saved model is the init model, weight for weight
    zero = train(_cfg(cache, cache / "b", max_steps=0, init=first.model_path))
    assert zero.model_version == first.model_version
    # a fine-tuning run starts where the init model is: its first loss is far below a fresh run's
    tuned = train(_cfg(cache, cache / "c", max_steps=1, init=first.model_path, augment=False))
    fresh = train(_cfg(cache, cache / "d", max_steps=1, augment=False))
    assert tuned.last_loss < fresh.last_loss


def test_frozen_norm_statistics_stay_those_of_the_init_model(cache):
    from autolabel.model.checkpoint import read_checkpoint
    from autolabel.train import finetune_config

    first = train(_cfg(cache, cache / "a", max_steps=3))

    def stats(path):
        sd = read_checkpoint(path)["state_dict"]
        return {k: v for k, v in sd.items() if k.endswith(("running_mean", "running_var"))}

    before = stats(first.model_path)
    assert before
    frozen = train(
        _cfg(cache, cache / "b", max_steps=2, init=first.model_path, freeze_norm_stats=True)
    )
    moved = train(_cfg(cache, cache / "c", max_steps=2, init=first.model_path))
    assert all(torch.equal(v, before[k]) for k, v in stats(frozen.model_path).items())
    assert not all(torch.equal(v, before[k]) for k, v in stats(moved.model_path).items())
    assert frozen.model_version != first.model_version  # the weights still trained
    # the service's fine-tune recipe freezes them
    recipe = finetune_config(first.model_path, data=cache / "train", out=cache / "d", max_steps=4, batch_size=2, lr=3e-5)  # fmt: skip
    assert recipe.freeze_norm_stats and recipe.init == first.model_path


def test_init_must_match_model_and_channels(cache):
    from dataclasses import replace

    first = train(_cfg(cache, cache / "a", max_steps=1))
    other_model = replace(tiny_config(in_channels=8), num_queries=7)
    with pytest.raises(ValueError, match="--init .* different model config"):
        train(_cfg(cache, cache / "b", max_steps=1, init=first.model_path, model=other_model))
    # same weights shape, other channels: a camera cache is no fine-tuning set for a LiDAR model
    payload = torch.load(first.model_path, weights_only=True)
    payload["meta"]["channels"] = [f"c{i}" for i in range(8)]
    torch.save(payload, cache / "renamed.pt")
    with pytest.raises(ValueError, match="--init .* reads the channels"):
        train(_cfg(cache, cache / "c", max_steps=1, init=cache / "renamed.pt"))


def test_boundary_mode_is_recorded_and_checked(cache):
    res = train(_cfg(cache, cache / "run", max_steps=1))
    meta = load_checkpoint(res.model_path).meta
    assert meta["boundary_mode"] == "polygon"
    # the LiDAR input of these samples (no manifest: +-1 s, moving objects kept, heights
    # above the quadratic road surface, docs/experiments/2026-12-21-road-surface.md)
    assert meta["window_s"] == 1.0 and meta["drop_moving"] is False
    assert meta["road_surfaces"] == ["quadratic"]
    with pytest.raises(ValueError, match="boundary_mode"):
        _cfg(cache, cache / "bad", boundary_mode="lines")
    # these samples carry no boundary vectors to draw lines from: named, nothing trained
    with pytest.raises(ValueError, match="boundary masks but no GT vectors"):
        train(_cfg(cache, cache / "poly", boundary_mode="polyline", max_steps=1))
    assert not (cache / "poly" / "model.pt").exists()


def test_the_window_range_and_sweep_counts_of_the_samples_are_recorded(tmp_path):
    """A cache whose windows were drawn per keyframe: the checkpoint names the range and how
    many sweeps its samples held; the counts survive the shard and the channel selection."""
    from dataclasses import replace

    from autolabel.dataset import load_shard, select_channels
    from autolabel.model_input import INPUT_CHANNELS

    counts = [1, 3, 41, 5, 121]
    samples = [replace(s, num_sweeps=n) for s, n in zip(_samples(5, 0), counts, strict=True)]
    save_shard(tmp_path / "train" / "a", samples)
    manifest = {
        "channels": list(INPUT_CHANNELS["lidar"]),
        "window_s": 6.0,
        "drop_moving": True,
        "window_range_s": [0.0, 6.0],
    }
    (tmp_path / "train" / "channels.json").write_text(json.dumps(manifest))
    loaded = load_shard(tmp_path / "train" / "a.npz")
    assert [s.num_sweeps for s in loaded] == counts
    assert [s.num_sweeps for s in select_channels(loaded, [0, 7])] == counts
    res = train(_cfg(tmp_path, tmp_path / "run", max_steps=1))
    meta = load_checkpoint(res.model_path).meta
    assert meta["window_s"] == 6.0 and meta["window_range_s"] == [0.0, 6.0]
    assert meta["num_sweeps"] == {
        "samples": 5,
        "min": 1,
        "median": 5.0,
        "max": 121,
        "share_1_to_5": 0.6,
    }
    # samples that record no count (written before it was): none recorded, no range
    save_shard(tmp_path / "plain" / "a", _samples(5, 0))
    old = train(_cfg(tmp_path, tmp_path / "old", data=tmp_path / "plain", max_steps=1))
    old_meta = load_checkpoint(old.model_path).meta
    assert old_meta["num_sweeps"] is None and old_meta["window_range_s"] is None
