"""`autolabel simulate` and `autolabel import av2` write logs the reader reads back."""

from __future__ import annotations

import numpy as np
import pytest

from autolabel.cli import main
from autolabel.commands.simulate import scene_file_name
from autolabel.elements import MapElement, VectorMap
from autolabel.io import SceneLogReader
from autolabel.logs.simulated import gt_near_drive

AV2_LOG = "av2/7fab2350-7eaf-3b7e-a39d-6937a4c1bede"


def test_scene_file_names():
    assert scene_file_name("procedural:7", 3) == "procedural-7_s0003"
    assert scene_file_name("procedural", 0) == "procedural_s0000"
    assert (
        scene_file_name("lanelet2:/data/maps/mapping_example.osm", 12)
        == "lanelet2-mapping-example_s0012"
    )


def test_gt_near_drive_keeps_whole_elements_near_the_path():
    near = MapElement(0, np.array([[0.0, 5.0], [500.0, 5.0]]))  # long, passes the drive: kept whole
    far = MapElement(2, np.array([[0.0, 300.0], [10.0, 300.0]]))
    gt = VectorMap((near, far))
    out = gt_near_drive(gt, np.array([[0.0, 0.0], [20.0, 0.0]]), margin_m=50.0)
    assert len(out) == 1 and out.elements[0] is near


@pytest.mark.slow
def test_simulate_command_writes_readable_scenes(tmp_path):
    rc = main(
        [
            "simulate",
            "--map",
            "procedural:2",
            "--scenes",
            "2",
            "--seconds",
            "0.2",
            "--quiet",
            "-o",
            str(tmp_path),
        ]
    )
    assert rc == 0
    logs = sorted(tmp_path.glob("*.mcap"))
    assert [p.name for p in logs] == ["procedural-2_s0000.mcap", "procedural-2_s0001.mcap"]
    first_points = []
    for path in logs:
        with SceneLogReader(path) as r:
            assert r.info.name == path.stem and r.info.extra["source"] == "simulated"
            poses = r.poses()
            assert len(poses) >= 2
            gt = r.gt_map()
            assert gt is not None and len(gt) > 0
            sweeps = list(r.iter_sweeps())
            assert len(sweeps) == len(poses)
            pts = sweeps[0].points
            assert len(pts) > 1000
            # In base_link the ground is at z ~ 0 (in the sensor frame it would be at -1.84 m):
            # the lowest tenth of the nearby returns is road.
            assert abs(float(np.percentile(pts["z"][np.hypot(pts["x"], pts["y"]) < 15], 10))) < 0.3
            first_points.append(pts)
    assert len(first_points[0]) != len(first_points[1])  # different seeds, different scenes


def test_simulate_rejects_bad_arguments(tmp_path, capsys):
    assert main(["simulate", "--map", "procedural:1", "--lidar", "nope", "-o", str(tmp_path)]) == 2
    assert "unknown --lidar" in capsys.readouterr().err
    assert main(["simulate", "--map", "bogus:1", "-o", str(tmp_path)]) == 2
    base = ["simulate", "--map", "procedural:1", "-o", str(tmp_path / "out")]
    for flags, named in (
        (["--road-relief", "0.3"], "--road-relief"),  # without --terrain
        (["--terrain", "--road-relief", "-1"], "--road-relief"),
        (["--speed", "9:3"], "--speed"),
        (["--stop-prob", "-0.5"], "--stop-prob"),
    ):
        assert main([*base, *flags]) == 2
        assert named in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before a scene is written


def test_import_av2_real_log(shared_data, tmp_path):
    import pyarrow.feather as feather

    log_dir = shared_data / AV2_LOG
    out = tmp_path / "av2.mcap"
    assert main(["import", "av2", str(log_dir), "-o", str(out), "--quiet"]) == 0
    with SceneLogReader(out) as r:
        assert r.info.location == "PIT" and r.info.origin is not None
        poses = r.poses()
        n_rows = feather.read_table(log_dir / "city_SE3_egovehicle.feather").num_rows
        assert len(poses) == n_rows
        gt = r.gt_map()
        assert gt is not None and gt.counts()["ped_crossing"] == 11
        sweeps = list(r.iter_sweeps())
        files = sorted((log_dir / "sensors" / "lidar").glob("*.feather"))
        assert [s.timestamp_ns for s in sweeps] == [int(p.stem) for p in files]
        # Real points come back in the ego frame as AV2 stores them (float16 in the file).
        table = feather.read_table(files[0])
        want = np.stack([table.column(c).to_numpy().astype(np.float64) for c in "xyz"], axis=1)
        got = np.stack([sweeps[0].points[c] for c in "xyz"], axis=1)
        assert len(got) == len(want)
        np.testing.assert_allclose(got, want, atol=1e-3)
        np.testing.assert_array_equal(
            sweeps[0].points["ring"], table.column("laser_number").to_numpy()
        )


def test_import_av2_without_sweeps_is_an_error(shared_data, tmp_path, capsys):
    log_dir = shared_data / "av2/3b3570b4-7b0b-3268-a571-b0889dbf40b6"
    assert main(["import", "av2", str(log_dir), "-o", str(tmp_path / "x.mcap"), "--quiet"]) == 2
    assert "no LiDAR sweeps" in capsys.readouterr().err


@pytest.mark.slow
def test_simulate_with_cameras_keeps_the_lidar_unchanged(tmp_path):
    args = ["simulate", "--map", "procedural:2", "--seconds", "0.5", "--quiet"]
    assert main([*args, "-o", str(tmp_path / "plain")]) == 0
    cams = [*args, "--cameras", "--camera-size", "96x54", "-o", str(tmp_path / "cams")]
    assert main(cams) == 0
    [plain] = sorted((tmp_path / "plain").glob("*.mcap"))
    [with_cams] = sorted((tmp_path / "cams").glob("*.mcap"))
    with SceneLogReader(plain) as a, SceneLogReader(with_cams) as b:
        assert a.image_topics == () and len(b.image_topics) == 6
        assert b.info.extra["cameras"].split(",")[0] == "CAM_FRONT"
        for sa, sb in zip(a.iter_sweeps(), b.iter_sweeps(), strict=True):
            np.testing.assert_array_equal(sa.points, sb.points)
        images = list(b.iter_images())
        # 6 sweeps at 10 Hz, cameras at 2 Hz: sweeps 0 and 5
        assert len(images) == 12 and images[0].pixels.shape == (54, 96, 3)
        assert {i.timestamp_ns for i in images} == set(b.sweep_times_ns()[[0, 5]].tolist())


def test_simulate_rejects_bad_camera_arguments(tmp_path, capsys):
    base = ["simulate", "--map", "procedural:1", "--cameras", "-o", str(tmp_path)]
    assert main([*base, "--camera-size", "big"]) == 2
    assert "--camera-size must be WxH" in capsys.readouterr().err
    assert main([*base, "--camera-hz", "3"]) == 2
    assert "--camera-hz must divide" in capsys.readouterr().err
