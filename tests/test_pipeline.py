import json
import subprocess
import sys

import geojson
import numpy as np
import pytest
import shapely
from pyproj import Geod
from shapely.geometry import shape

from autolabel.pipeline import LabelConfig, label_scene
from tests.helpers.scenes import ORIGIN, write_straight_road_log


@pytest.fixture(scope="module")
def oracle_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("oracle")
    log = write_straight_road_log(d / "road.mcap")
    return label_scene(log, model=None, config=LabelConfig(oracle=True), out_dir=d / "out"), d


def test_oracle_scores_near_one(oracle_run):
    result, _ = oracle_run
    s = result.summary
    assert s["keyframes"] == 8
    assert s["per_frame"]["mAP"]["0.5,1.0,1.5"] > 0.9
    assert s["scene"]["mAP"]["0.5,1.0,1.5"] > 0.9
    assert s["scene"]["duplicate_rate"] <= 0.02
    counts = result.scene_map.counts()
    assert counts == {"divider": 2, "ped_crossing": 1, "boundary": 2}


def test_fused_elements_cover_the_drive(oracle_run):
    result, _ = oracle_run
    # the drive covers x in [0, 35] plus 30 m either side; fused dividers span most of it
    div = result.scene_map.of_class(0)
    for el in div:
        assert el.points[:, 0].max() - el.points[:, 0].min() > 70
        assert np.abs(np.abs(el.points[:, 1]) - 1.75).max() < 0.3
        assert int(el.attrs["frames_seen"]) >= 4


def test_geojson_is_valid_rfc7946_and_lands_on_the_origin(oracle_run):
    result, _ = oracle_run
    text = result.files["geojson"].read_text()
    fc = geojson.loads(text)
    assert fc.is_valid, fc.errors()
    obj = json.loads(text)
    assert "crs" not in obj
    assert obj["autolabel"]["origin"]["lat_deg"] == ORIGIN.lat_deg
    for feat in obj["features"]:
        g = shape(feat["geometry"])
        assert shapely.is_valid(g), shapely.is_valid_reason(g)
        if feat["geometry"]["type"] == "Polygon":
            assert g.exterior.is_ccw
        assert {"class", "score", "element_id", "scene_id", "model_version", "frames_seen"} <= set(
            feat["properties"]
        )
    # Independent check of the projection: geodesics from the origin (pyproj.Geod) put the
    # left divider's vertices 1.75 m north of the origin's parallel (x east, y north), within
    # the raster's quantisation, along the whole drive.
    geod = Geod(ellps="WGS84")
    div = [f for f in obj["features"] if f["properties"]["class"] == "divider"]
    north = []
    for f in div:
        lon, lat = np.array(f["geometry"]["coordinates"]).T
        az, _, dist = geod.inv(
            np.full(len(lon), ORIGIN.lon_deg), np.full(len(lat), ORIGIN.lat_deg), lon, lat
        )
        east_m, north_m = dist * np.sin(np.radians(az)), dist * np.cos(np.radians(az))
        assert east_m.min() < -25 and east_m.max() > 60
        north.append(np.median(north_m))
    assert sorted(np.round(np.abs(north), 1)) == pytest.approx([1.7, 1.7], abs=0.11)
    assert min(north) < 0 < max(north)


def test_ogrinfo_reads_the_geojson(oracle_run):
    import shutil

    if shutil.which("ogrinfo") is None:
        pytest.skip("GDAL's ogrinfo is not installed (.ci/run installs gdal-bin)")
    result, _ = oracle_run
    out = subprocess.run(
        ["ogrinfo", "-ro", "-al", "-so", str(result.files["geojson"])],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "Feature Count: 5" in out.stdout


def test_frames_json_evaluates_with_the_cli(oracle_run):
    result, _ = oracle_run
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "autolabel.cli",
            "eval",
            "--pred",
            str(result.files["frames"]),
            "--gt",
            str(result.files["gt_frames"]),
            "--json",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(out.stdout)["mAP"]["0.5,1.0,1.5"] > 0.9


def test_log_without_gt_and_with_empty_sweeps_still_labels(tmp_path):
    log = write_straight_road_log(
        tmp_path / "nogt.mcap", with_gt=False, empty_sweeps=(3, 4, 5, 6), seconds=2
    )
    with pytest.raises(ValueError, match="ground-truth"):
        label_scene(log, model=None, config=LabelConfig(oracle=True), out_dir=None)
    from autolabel.model.checkpoint import LoadedModel
    from autolabel.model.polymap import build_model, tiny_config

    cfg = tiny_config()
    model = LoadedModel(model=build_model(cfg).eval(), config=cfg, version="untrained")
    result = label_scene(
        log, model=model, config=LabelConfig(write_recording=False), out_dir=tmp_path / "o"
    )
    assert result.summary["keyframes"] == 4
    assert "per_frame" not in result.summary
    assert (tmp_path / "o" / "map.geojson").is_file()
    assert not (tmp_path / "o" / "gt_frames.json").exists()
    # the test-time flip runs through the same path
    flipped = label_scene(
        log, model=model, config=LabelConfig(write_recording=False, flip_tta=True), out_dir=None
    )
    assert flipped.summary["keyframes"] == 4


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="backend"):
        LabelConfig(backend="inkscape")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="crs"):
        LabelConfig(crs="epsg:4326")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="batch_size"):
        LabelConfig(batch_size=0)


def test_label_cli_lidar_input_reaches_the_run_and_its_summary(oracle_run, tmp_path, capsys):
    from autolabel.bev import BevConfig
    from autolabel.cli import main

    result, d = oracle_run
    assert result.summary["lidar_window_s"] == BevConfig().window_s == 2.0
    assert result.summary["lidar_drop_moving"] is BevConfig().drop_moving
    out = tmp_path / "w"
    argv = ["label", str(d / "road.mcap"), "-o", str(out), "--oracle", "--no-recording", "--quiet"]
    for moving in ("drop", "keep"):
        assert main([*argv, "--window", "0.5", "--moving", moving]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["lidar_window_s"] == 0.5
        assert summary["lidar_drop_moving"] is (moving == "drop")
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main([*argv, "--moving", "sometimes"])
    assert "invalid choice: 'sometimes'" in capsys.readouterr().err
    bad = tmp_path / "bad"
    assert main([*argv[:3], str(bad), *argv[4:], "--window", "-2"]) == 2
    assert "--window must be 0-30 seconds" in capsys.readouterr().err
    assert not bad.exists()


def test_an_observer_sees_each_keyframe_once_in_order_and_changes_nothing(oracle_run, tmp_path):
    from autolabel.label_observers import LabelObserver

    class Watcher(LabelObserver):
        def __init__(self) -> None:
            self.events: list[tuple] = []
            self.sweeps_seen = 0

        def started(self, scene):
            self.events.append(("started", len(scene.keyframes)))

        def sweeps(self, sweeps):
            for sweep in sweeps:
                self.sweeps_seen += 1
                yield sweep

        def keyframe(self, frame):
            self.events.append(("keyframe", frame.index, frame.token))

        def fused(self, scene_map):
            self.events.append(("fused", len(scene_map)))

        def finished(self):
            self.events.append(("finished",))

    first, d = oracle_run
    watcher = Watcher()
    # 8 keyframes in batches of 3: two full batches and a last one of 2
    result = label_scene(
        d / "road.mcap",
        model=None,
        config=LabelConfig(oracle=True, batch_size=3),
        out_dir=tmp_path / "out",
        observers=[watcher],
    )
    keyframes = [e for e in watcher.events if e[0] == "keyframe"]
    assert watcher.events[0] == ("started", 8)
    assert [e[1] for e in keyframes] == list(range(8))
    assert [e[2] for e in keyframes] == sorted(result.frames, key=int)
    assert watcher.events[-2:] == [("fused", len(result.scene_map)), ("finished",)]
    assert watcher.sweeps_seen > 8
    # the tapped sweep stream and the batches change no label
    for key in ("frames", "geojson"):
        assert result.files[key].read_bytes() == first.files[key].read_bytes()
    timings = result.summary["timings_s"]
    stages = {
        "decode",
        "bev",
        "rasterize_gt",
        "vectorize",
        "fusion",
        "confidence",
        "recording",
        "evaluate",
    }
    assert stages | {"write"} == set(timings)
    assert sum(timings.values()) <= result.summary["total_s"]


def test_stage_timings_count_a_nested_stage_once():
    """The sweeps a BEV stream pulls are decoded inside "bev": their seconds count as decode
    only, through `Observers.timed` as through nested stages."""
    from autolabel.label_observers import Observers, StageTimings

    now = [0.0]

    def tick(dt: float) -> None:
        now[0] += dt

    timings = StageTimings(clock=lambda: now[0])
    watch = Observers([timings])

    def decoded():
        for k in range(3):
            tick(1.0)
            yield k

    def built(items):
        for k in items:
            tick(0.5)
            yield k

    assert list(watch.timed("bev", built(watch.timed("decode", decoded())))) == [0, 1, 2]
    with watch.stage("fusion"):
        tick(2.0)
        with watch.stage("recording"):
            tick(0.25)
    assert timings.seconds == {"decode": 3.0, "bev": 1.5, "fusion": 2.0, "recording": 0.25}
