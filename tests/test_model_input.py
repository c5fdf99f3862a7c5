"""Labeling picks its input: LiDAR (8), camera (5) or fused (13) channels, from the model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from autolabel.camera_bev import CAMERA_BEV_CHANNELS
from autolabel.elements import Pose
from autolabel.io.errors import NoPointCloudError
from autolabel.io.mcap_reader import SceneLogReader
from autolabel.io.mcap_writer import SceneLogWriter
from autolabel.model_input import (
    INPUT_CHANNELS,
    choose_input,
    input_kind_of_channels,
    model_input_kind,
)
from autolabel.pipeline import LabelConfig, label_scene
from autolabel.scene import SceneInfo
from autolabel.sim.camera import CameraSimulator, nuscenes_rig
from tests.helpers.scenes import (
    ORIGIN,
    straight_road_gt,
    straight_road_world,
    write_straight_road_log,
)

RIG = nuscenes_rig(96, 54)  # small images: wiring, not image quality


def _write_camera_only_log(path: Path, *, seconds: float = 2.0) -> Path:
    """The straight road with the 6-camera rig at 2 Hz and ego poses at 10 Hz, no LiDAR."""
    sim = CameraSimulator(straight_road_world(), RIG)
    rng = np.random.default_rng(0)
    info = SceneInfo(name=path.stem, origin=ORIGIN, location="test-straight")
    calibs = [c.calibration() for c in RIG]
    lidar_mount = Pose.from_xy_yaw(0.0, 0.0, 0.0, z=1.8)
    with SceneLogWriter(path, info=info, sensor_to_ego=lidar_mount, cameras=calibs) as w:
        w.write_gt_map(straight_road_gt(), timestamp_ns=0)
        for k in range(int(seconds * 10)):
            pose = Pose.from_xy_yaw(k * 1.0, 0.0, 0.0, timestamp_ns=k * 100_000_000)
            w.write_pose(pose)
            if k % 5 == 0:
                w.write_images(sim.capture(pose, rng=rng))
    return path


def _tiny(in_channels: int, meta: dict | None = None):
    from autolabel.model.checkpoint import LoadedModel
    from autolabel.model.polymap import build_model, tiny_config

    cfg = tiny_config(in_channels)
    return LoadedModel(
        model=build_model(cfg).eval(), config=cfg, version="untrained", meta=meta or {}
    )


@pytest.fixture(scope="module")
def camera_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write_camera_only_log(tmp_path_factory.mktemp("cam") / "cam_only.mcap")


@pytest.fixture(scope="module")
def both_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("both") / "both.mcap"
    return write_straight_road_log(path, seconds=1.5, points_per_sweep=1500, cameras=RIG)


@pytest.fixture(scope="module")
def lidar_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("lidar") / "lidar.mcap"
    return write_straight_road_log(path, seconds=1.5, points_per_sweep=1500)


# -- which input ------------------------------------------------------------------------------


def test_a_model_takes_the_setting_of_its_channel_count_or_its_recorded_channels() -> None:
    assert model_input_kind(8) == "lidar"
    assert model_input_kind(5) == "camera"
    assert model_input_kind(13) == "fused"
    assert model_input_kind(5, {"channels": list(CAMERA_BEV_CHANNELS)}) == "camera"
    with pytest.raises(ValueError, match="7 input channels fits no input setting"):
        model_input_kind(7)
    with pytest.raises(ValueError, match="names 8 channels .lidar. but the model takes 13"):
        model_input_kind(13, {"channels": list(INPUT_CHANNELS["lidar"])})
    with pytest.raises(ValueError, match="none of the input settings"):
        input_kind_of_channels(["cam_grey_mean"])


def test_choose_input_names_what_the_log_lacks_or_the_model_does_not_take() -> None:
    assert choose_input("auto", model_kind=None, has_lidar=True, has_cameras=True) == "lidar"
    assert choose_input("auto", model_kind=None, has_lidar=False, has_cameras=True) == "camera"
    assert choose_input("auto", model_kind="fused", has_lidar=True, has_cameras=True) == "fused"
    assert choose_input("camera", model_kind=None, has_lidar=True, has_cameras=True) == "camera"
    with pytest.raises(ValueError, match="x.mcap has no camera images, which camera input needs"):
        choose_input("auto", model_kind="camera", has_lidar=True, has_cameras=False, where="x.mcap")
    with pytest.raises(ValueError, match="no LiDAR sweeps, which fused input needs"):
        choose_input("auto", model_kind="fused", has_lidar=False, has_cameras=True)
    with pytest.raises(ValueError, match="input 'lidar' .8 channels. does not fit the model"):
        choose_input("lidar", model_kind="fused", has_lidar=True, has_cameras=True)
    with pytest.raises(ValueError, match="neither LiDAR sweeps nor camera images"):
        choose_input("auto", model_kind=None, has_lidar=False, has_cameras=False)
    with pytest.raises(ValueError, match="input must be auto or one of"):
        choose_input("radar", model_kind=None, has_lidar=True, has_cameras=True)
    with pytest.raises(ValueError, match="input must be auto or one of"):
        LabelConfig(input="radar")  # type: ignore[arg-type]


def test_checkpoint_records_the_channels(tmp_path: Path) -> None:
    from autolabel.model.checkpoint import load_checkpoint, save_checkpoint

    tiny = _tiny(13)
    path = tmp_path / "m.pt"
    save_checkpoint(path, tiny.model, tiny.config, channels=INPUT_CHANNELS["fused"])
    loaded = load_checkpoint(path)
    assert loaded.channels == INPUT_CHANNELS["fused"]
    assert model_input_kind(loaded.config.in_channels, loaded.meta) == "fused"
    with pytest.raises(ValueError, match="8 channel names for a model with 13 input channels"):
        save_checkpoint(path, tiny.model, tiny.config, channels=INPUT_CHANNELS["lidar"])


# -- a log without LiDAR ----------------------------------------------------------------------


def test_reader_opens_a_camera_only_log_only_when_asked(camera_log: Path) -> None:
    with pytest.raises(NoPointCloudError, match="no point cloud topic"):
        SceneLogReader(camera_log)
    with SceneLogReader(camera_log, require_lidar=False) as r:
        assert not r.has_lidar and r.lidar_topic is None
        assert len(r.image_topics) == 6
        assert r.keyframe_times(hz=2.0) == [0, 500_000_000, 1_000_000_000, 1_500_000_000]
        assert r.duration_ns == 1_500_000_000
        assert len(r.sweep_times_ns()) == 0
        with pytest.raises(NoPointCloudError):
            next(r.iter_sweeps())


def test_oracle_labels_a_camera_only_log(camera_log: Path, tmp_path: Path) -> None:
    res = label_scene(
        camera_log, model=None, config=LabelConfig(oracle=True), out_dir=tmp_path / "o"
    )
    assert res.summary["input"] == "camera"
    assert res.summary["keyframes"] == 4
    assert res.summary["per_frame"]["mAP"]["0.5,1.0,1.5"] > 0.9  # oracle: the GT itself
    assert (tmp_path / "o" / "recording.rrd").stat().st_size > 0


def test_oracle_cli_labels_a_camera_only_log(camera_log: Path, tmp_path: Path, capsys) -> None:
    from autolabel.cli import main

    rc = main(["label", str(camera_log), "-o", str(tmp_path / "c"), "--oracle", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert "4 keyframes (camera input)" in capsys.readouterr().out


def test_camera_only_model_labels_a_camera_only_log(camera_log: Path, tmp_path: Path) -> None:
    cfg = LabelConfig(score_threshold=0.0, write_recording=True)
    res = label_scene(camera_log, model=_tiny(5), config=cfg, out_dir=tmp_path / "o")
    assert res.summary["input"] == "camera"
    assert len(res.frames) == 4
    assert "bev" in res.summary["timings_s"]


# -- the model's input on logs with both ----------------------------------------------------


def test_a_fused_model_gets_lidar_and_camera_channels(both_log: Path) -> None:
    seen: list[tuple[int, ...]] = []
    model = _tiny(13)
    forward = model.model.forward

    def spy(x, *a, **k):
        seen.append(tuple(x.shape))
        return forward(x, *a, **k)

    model.model.forward = spy  # records the input the real forward gets
    res = label_scene(
        both_log, model=model, config=LabelConfig(write_recording=False), out_dir=None
    )
    assert res.summary["input"] == "fused"
    assert seen and all(s[1:] == (13, 200, 100) for s in seen)


def test_lidar_model_on_a_camera_log_reads_only_lidar(both_log: Path) -> None:
    res = label_scene(
        both_log, model=_tiny(8), config=LabelConfig(write_recording=False), out_dir=None
    )
    assert res.summary["input"] == "lidar"


def test_camera_model_on_a_lidar_only_log_is_refused(lidar_log: Path) -> None:
    with pytest.raises(ValueError, match="lidar.mcap has no camera images, which camera input"):
        label_scene(lidar_log, model=_tiny(5), config=LabelConfig(), out_dir=None)


def test_label_cli_input_flag_is_checked_against_the_model(
    both_log: Path, tmp_path: Path, capsys
) -> None:
    from autolabel.cli import main
    from autolabel.model.checkpoint import save_checkpoint

    tiny = _tiny(8)
    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, tiny.model, tiny.config, channels=INPUT_CHANNELS["lidar"])
    args = ["label", str(both_log), "-o", str(tmp_path / "o"), "--model", str(ckpt), "--quiet"]
    assert main([*args, "--input", "fused", "--no-recording"]) == 2
    assert "does not fit the model" in capsys.readouterr().err
    assert main([*args, "--input", "lidar", "--no-recording"]) == 0
    assert "(lidar input)" in capsys.readouterr().out


# -- which shipped model labels a log (autolabel/model/shipped.py) -------------------------


def test_every_setting_has_a_shipped_model_of_that_setting() -> None:
    from autolabel.model.checkpoint import read_checkpoint
    from autolabel.model.shipped import SHIPPED

    for kind, path in SHIPPED.items():
        assert path.stat().st_size <= 25 * 2**20, path
        payload = read_checkpoint(path)
        assert input_kind_of_channels(payload["meta"]["channels"]) == kind


def test_label_cli_takes_the_shipped_camera_model_for_a_camera_only_log(
    camera_log: Path, tmp_path: Path, capsys
) -> None:
    from autolabel.cli import main
    from autolabel.model.checkpoint import read_checkpoint
    from autolabel.model.shipped import SHIPPED

    out = tmp_path / "c"
    rc = main(["label", str(camera_log), "-o", str(out), "--no-recording", "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert "4 keyframes (camera input)" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["model_version"] == read_checkpoint(SHIPPED["camera"])["model_version"]


def test_label_cli_names_a_missing_shipped_model(
    both_log: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    from autolabel.cli import main
    from autolabel.model import shipped

    monkeypatch.setitem(shipped.SHIPPED, "fused", tmp_path / "gone.pt")
    rc = main(["label", str(both_log), "-o", str(tmp_path / "f"), "--input", "fused", "--quiet"])
    assert rc != 0
    assert "no shipped fused model" in capsys.readouterr().err
    assert not (tmp_path / "f").exists()  # nothing written for a refused run


def test_label_cli_without_model_refuses_a_setting_the_log_cannot_feed(
    lidar_log: Path, tmp_path: Path, capsys
) -> None:
    from autolabel.cli import main

    rc = main(["label", str(lidar_log), "-o", str(tmp_path / "x"), "--input", "camera", "--quiet"])
    assert rc != 0
    assert "has no camera images, which camera input needs" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
