"""Reviewed scenes -> training samples: labeling's own model input, GT from the reviewed map
(rejected elements out, added ones in), the ignore mask of what no keyframe observed, the
datagen cache format, and `autolabel train --from-reviews` mixing them with simulated data."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from autolabel.bev import BevConfig
from autolabel.cli import main
from autolabel.datagen import cache_channels, claim_channels
from autolabel.dataset import TrainSample, cache_scene_versions, load_shard, save_shard
from autolabel.elements import MapElement, VectorMap, clip_to_patch
from autolabel.geojson_export import element_geometry
from autolabel.grid import CLASSES, BevGrid
from autolabel.io.mcap_reader import SceneLogReader
from autolabel.model.checkpoint import LoadedModel, read_checkpoint
from autolabel.model.polymap import build_model, tiny_config
from autolabel.model_input import INPUT_CHANNELS
from autolabel.pipeline import LabelConfig, label_scene
from autolabel.raster import rasterize_instances
from autolabel.review_samples import (
    SNAP_M,
    close_boundary_ends,
    load_export,
    observed_cells,
    reviewed_samples,
    reviewed_scene,
)
from schemas.review_export import CompletionPublic, ExportElement, ExportLog, ReviewExport

fx = sys.modules["autolabel_service_fixtures"]
torch.set_num_threads(1)
ADDED = MapElement(0, np.array([[-10.0, 0.0], [30.0, 0.0]]), element_id="added/0001")


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:  # type: ignore[no-untyped-def]
    return fx.write_scene(tmp_path_factory.mktemp("logs") / "drive.mcap", seconds=3.0, points=800)


def _export(
    log: Path, *, sha256: str | None = None, gt: list[MapElement] | None = None
) -> ReviewExport:
    """The straight road's GT (or `gt`) reviewed: the left curb rejected, a centre line added."""

    def el(i: int, e: MapElement, status: str) -> ExportElement:
        return ExportElement(
            id=i, element_key=e.element_id, class_id=e.class_id, class_name=CLASSES[e.class_id],  # type: ignore[arg-type]
            status=status, score=1.0,  # type: ignore[arg-type]
            geometry=element_geometry(e.points, class_id=e.class_id, origin=None, crs="local"),
        )  # fmt: skip

    gt = gt if gt is not None else list(fx.straight_road_gt())
    kept = [e for e in gt if e.element_id != "curb-left"]
    rejected = [e for e in gt if e.element_id == "curb-left"]
    return ReviewExport(
        scene_id=7,
        version=1,
        model_version="oracle",
        log=ExportLog(
            name=log.stem,
            path=str(log),
            sha256=sha256 or hashlib.sha256(log.read_bytes()).hexdigest(),
            size_bytes=log.stat().st_size,
        ),
        origin=None,
        extent_m=None,
        completion=CompletionPublic(
            id=3,
            scene_id=7,
            version=1,
            review_watermark=9,
            reviewer="token-x",
            comment=None,
            created_at=dt.datetime(2026, 12, 24, tzinfo=dt.UTC),
            counts={"accepted": 4},
        ),  # fmt: skip
        elements=[el(i, e, "accepted") for i, e in enumerate(kept)] + [el(99, ADDED, "added")],
        rejected=[el(50, e, "rejected") for e in rejected],
    )


def test_samples_take_the_labeling_input_and_the_reviewed_gt(log) -> None:  # type: ignore[no-untyped-def]
    scene = reviewed_scene(_export(log))
    assert scene.scene_version == "scene-7:v1:c3" and scene.rejected == 1
    samples = reviewed_samples(scene)

    # the inputs are exactly what labeling feeds the model on this log
    torch.manual_seed(0)
    net = build_model(tiny_config(in_channels=8)).eval()
    seen: list[torch.Tensor] = []
    net.register_forward_pre_hook(lambda _m, args: seen.append(args[0].detach().clone()))
    model = LoadedModel(net, net_cfg := tiny_config(in_channels=8), "tiny",
                        meta={"channels": list(INPUT_CHANNELS["lidar"])})  # fmt: skip
    assert net_cfg.in_channels == 8
    label_scene(log, model=model, config=LabelConfig(write_recording=False), out_dir=None)
    fed = torch.cat(seen).numpy()
    assert len(samples) == len(fed) > 2
    assert np.array_equal(np.stack([s.bev for s in samples]), fed)

    # GT: Algorithm 1 on the reviewed map in each keyframe's ego frame
    reviewed = VectorMap(
        tuple(e for e in fx.straight_road_gt() if e.element_id != "curb-left") + (ADDED,),
        frame="map",
    )
    grid = BevGrid()
    with SceneLogReader(log) as reader:
        poses = [reader.pose_at(t) for t in reader.keyframe_times(hz=LabelConfig().keyframe_hz)]
    for s, pose in zip(samples, poses, strict=True):
        want = rasterize_instances(clip_to_patch(reviewed, pose, grid), grid)
        assert np.array_equal(s.masks, want.masks) and np.array_equal(s.class_ids, want.class_ids)
        ys = [e.points[:, 1].mean() for e in s.elements if e.class_id == CLASSES.index("boundary")]
        assert ys and max(ys) < 0  # the rejected left curb is no GT
        assert any(e.class_id == 0 and abs(e.points[:, 1]).max() < 0.5 for e in s.elements)  # added

    # ignore: what no keyframe observed; a cell this keyframe missed but another saw counts
    own = [observed_cells(s.bev, "lidar") for s in samples]
    assert all(
        s.ignore is not None and not (s.ignore & o).any() for s, o in zip(samples, own, strict=True)
    )
    assert all(s.ignore.any() for s in samples)  # type: ignore[union-attr]
    assert any((~o & ~s.ignore).any() for s, o in zip(samples, own, strict=True))  # type: ignore[operator]


def _boundary(masks: np.ndarray, class_ids: np.ndarray) -> np.ndarray:
    sel = masks[class_ids == CLASSES.index("boundary")]
    return sel.any(axis=0) if len(sel) else np.zeros(masks.shape[1:], bool)


def test_curb_pieces_of_a_review_still_split_road_from_off_road(log) -> None:  # type: ignore[no-untyped-def]
    # the kept right curb (y = -5.25) as a reviewer may leave it: two pieces 1 m apart. Drawn
    # as they are, the gap joins the off-road region to the road and Algorithm 1 drops both
    gt = list(fx.straight_road_gt())
    curb = next(e for e in gt if e.element_id == "curb-right")
    pieces = [
        MapElement(2, np.array([[-40.0, -5.25], [2.0, -5.25]]), element_id="curb-right/a"),
        MapElement(2, np.array([[3.0, -5.25], [120.0, -5.25]]), element_id="curb-right/b"),
    ]
    samples = reviewed_samples(
        reviewed_scene(_export(log, gt=[e for e in gt if e is not curb] + pieces))
    )
    grid = BevGrid()
    intact = VectorMap(tuple(e for e in gt if e.element_id != "curb-left") + (ADDED,), frame="map")
    broken = VectorMap(tuple(e for e in gt if e.element_id not in ("curb-left", "curb-right")) + (ADDED, *pieces), frame="map")  # fmt: skip
    with SceneLogReader(log) as reader:
        poses = [reader.pose_at(t) for t in reader.keyframe_times(hz=LabelConfig().keyframe_hz)]
    for s, pose in zip(samples, poses, strict=True):
        want = rasterize_instances(clip_to_patch(intact, pose, grid), grid)
        raw = rasterize_instances(clip_to_patch(broken, pose, grid), grid)
        off_road = _boundary(want.masks, want.class_ids)
        assert off_road.sum() > 1000  # the region beyond the right curb
        assert _boundary(raw.masks, raw.class_ids).sum() < 0.1 * off_road.sum()  # lost as drawn
        assert np.array_equal(_boundary(s.masks, s.class_ids), off_road)
        assert sorted(s.class_ids.tolist()) == sorted(want.class_ids.tolist())
        # the GT vectors are the reviewed pieces, unjoined (what scoring compares against)
        assert sum(e.class_id == 2 for e in s.elements) == 2


def test_close_boundary_ends_joins_only_near_ends() -> None:
    grid = BevGrid()  # x -30..30, y -15..15
    short = MapElement(2, np.array([[-10.0, 8.0], [29.5, 8.0]]), element_id="short")  # 0.5 m
    far = MapElement(2, np.array([[-10.0, -8.0], [25.0, -8.0]]), element_id="far")  # 5 m
    a = MapElement(2, np.array([[-30.0, 3.0], [-5.0, 3.0]]), element_id="a")
    b = MapElement(2, np.array([[-4.0, 3.5], [10.0, 3.5]]), element_id="b")  # 1.1 m off a
    div = MapElement(0, np.array([[-10.0, 0.0], [29.5, 0.0]]), element_id="div")
    out = {e.element_id: e.points for e in close_boundary_ends(VectorMap((short, far, a, b, div), frame="ego"), grid)}  # fmt: skip
    assert np.allclose(out["short"][-1], [30.0, 8.0]) and len(out["short"]) == 3  # to the border
    assert np.array_equal(out["far"], far.points)  # 5 m from everything: a real curb end
    assert np.allclose(out["a"][-1], [-4.0, 3.5])  # to b's start
    assert np.allclose(out["b"][0], [-5.0, 3.0]) and len(out["b"]) == 3  # and b's to a's end
    assert np.array_equal(out["div"], div.points)  # dividers are not joined
    assert SNAP_M < 3.0  # below a lane's width: no road is closed off


def test_a_wrong_or_missing_log_and_a_bad_export_are_refused(log, tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="not the reviewed log"):
        reviewed_scene(_export(log, sha256="0" * 64))
    with pytest.raises(FileNotFoundError, match="not found"):
        reviewed_scene(_export(log), log_path=tmp_path / "gone.mcap")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"scene_id": 1}))
    with pytest.raises(ValueError, match="is not one: version"):
        load_export(bad)


def _sim_cache(path: Path, n: int) -> Path:
    """A simulated-style cache at the default grid (8 LiDAR channels)."""
    rng = np.random.default_rng(0)
    h, w = BevGrid().shape
    samples = []
    for i in range(n):
        masks = np.zeros((1, h, w), bool)
        masks[0, 20:180, 48:51] = True
        bev = rng.random((8, h, w)).astype(np.float32)
        samples.append(TrainSample(token=f"sim/{i}", bev=bev, masks=masks, class_ids=[0]))
    path.mkdir(parents=True)
    claim_channels(path, INPUT_CHANNELS["lidar"], BevConfig())
    save_shard(path / "sim-00000", samples)
    return path


def test_cache_format_and_train_from_reviews_mixed_with_simulated_data(log, tmp_path) -> None:  # type: ignore[no-untyped-def]
    export = tmp_path / "export.json"
    export.write_text(_export(log).model_dump_json())
    sim = _sim_cache(tmp_path / "sim", 3)
    model_cfg = tmp_path / "tiny.json"
    model_cfg.write_text(json.dumps(tiny_config(in_channels=8).to_dict()))
    run = tmp_path / "run"
    argv = ["train", "--data", str(sim), "--from-reviews", str(export), "--reviews-repeat", "2",
            "--out", str(run), "--model-config", str(model_cfg), "--batch", "2", "--warmup", "1",
            "--no-progress", "--threads", "1"]  # fmt: skip
    assert main([*argv, "--max-steps", "2"]) == 0

    cache = run / "reviews-cache"
    assert cache_channels(cache) == INPUT_CHANNELS["lidar"]
    [shard] = sorted(cache.glob("*.npz"))
    assert shard.name == "scene-7-v1-c3.npz"
    back = load_shard(shard)
    assert all(s.ignore is not None for s in back) and back[0].token.startswith("scene-7:v1:c3/")
    assert [s["scene_version"] for s in cache_scene_versions(cache)] == ["scene-7:v1:c3"]
    mix = json.loads((run / "MIX.json").read_text())
    assert mix == {"caches": [{"path": str(sim)}, {"path": "reviews-cache", "repeat": 2}]}
    config = json.loads((run / "config.json").read_text())
    assert config["scene_versions"] == ["scene-7:v1:c3"]
    assert config["data_mix"] == [[str(sim), 1], [str(cache), 2]]
    meta = read_checkpoint(run / "model.pt")["meta"]
    assert meta["scene_versions"] == ["scene-7:v1:c3"] and meta["step"] == 2

    # resumable: the cache is kept, training continues from last.pt
    mtime = shard.stat().st_mtime_ns
    assert main([*argv, "--max-steps", "3", "--resume"]) == 0
    assert shard.stat().st_mtime_ns == mtime
    assert read_checkpoint(run / "model.pt")["meta"]["step"] == 3


def test_train_from_reviews_refuses_bad_input(log, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    export = tmp_path / "export.json"
    export.write_text(_export(log, sha256="f" * 64).model_dump_json())
    run = tmp_path / "run"
    assert main(["train", "--from-reviews", str(export), "--out", str(run), "--no-progress"]) == 2
    assert "not the reviewed log" in capsys.readouterr().err
    assert not (run / "reviews-cache").exists() and not (run / "model.pt").exists()
    assert main(["train", "--out", str(run)]) == 2
    assert "--data CACHE, --from-reviews EXPORT" in capsys.readouterr().err
    # a cache directory holding other scenes' samples is not taken over
    good = tmp_path / "good.json"
    good.write_text(_export(log).model_dump_json())
    other = run / "reviews-cache"
    _sim_cache(other, 1)
    assert main(["train", "--from-reviews", str(good), "--out", str(run), "--no-progress"]) == 2
    assert "other scene versions" in capsys.readouterr().err
