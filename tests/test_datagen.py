"""Training data with cameras: fused samples built as labeling builds them, LiDAR-only unchanged."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from autolabel.bev import NUM_BEV_CHANNELS, ROAD_SURFACE
from autolabel.camera_bev import CAMERA_BEV_CHANNELS
from autolabel.datagen import (
    CHANNELS_FILE,
    DatagenConfig,
    build_cache,
    cache_bev_config,
    cache_channels,
    cache_road_surface,
    scene_samples,
)
from autolabel.dataset import TrainSample, load_shard, save_shard
from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.model_input import INPUT_CHANNELS
from autolabel.world import World
from tests.helpers.scenes import straight_road_world

SIZE = (96, 54)  # small images: wiring, not image quality


def _world() -> World:
    """The straight road, driven along +x at 10 m/s; two far GT lines widen the map's extent
    beyond a keyframe patch (+-15 m) so no keyframe is dropped at the map's edge."""
    w = straight_road_world()
    far = [
        MapElement(2, np.array([[-60.0, y], [160.0, y]]), element_id=f"far{y:+.0f}")
        for y in (-16.0, 16.0)
    ]
    gt = VectorMap(w.gt.elements + tuple(far), frame="map", origin=w.gt.origin)
    traj = tuple(
        Pose.from_xy_yaw(k, 0.0, 0.0, timestamp_ns=1_000_000_000 + k * 100_000_000)
        for k in range(40)
    )
    return replace(w, gt=gt, trajectory=traj)


@pytest.fixture(scope="module")
def world() -> World:
    return _world()


@pytest.fixture(scope="module")
def lidar_samples(world: World) -> list:
    return list(scene_samples(world, seed=3, cfg=DatagenConfig(seconds=1.2)))


@pytest.fixture(scope="module")
def fused_samples(world: World) -> list:
    cfg = DatagenConfig(seconds=1.2, cameras=True, camera_size_px=SIZE)
    return list(scene_samples(world, seed=3, cfg=cfg))


def test_lidar_only_samples_are_the_eight_lidar_channels(lidar_samples: list) -> None:
    assert len(lidar_samples) == 3  # keyframes at 0, 0.5, 1.0 s
    assert {s.bev.shape[0] for s in lidar_samples} == {NUM_BEV_CHANNELS}


def test_fused_samples_are_lidar_then_camera_channels(
    lidar_samples: list, fused_samples: list
) -> None:
    assert [s.token for s in fused_samples] == [s.token for s in lidar_samples]
    assert {s.bev.shape[0] for s in fused_samples} == {len(INPUT_CHANNELS["fused"])} == {13}
    for lid, fus in zip(lidar_samples, fused_samples, strict=True):
        # the LiDAR part came through the log (float32 packing, the reader's transform): the
        # same input up to rounding; GT identical
        np.testing.assert_allclose(fus.bev[:NUM_BEV_CHANNELS], lid.bev, atol=1e-4)
        np.testing.assert_array_equal(fus.masks, lid.masks)
        cam = fus.bev[NUM_BEV_CHANNELS:]
        observed = cam[CAMERA_BEV_CHANNELS.index("cam_observed")]
        assert (observed > 0.5).mean() > 0.3  # the rig sees the ground around the ego
        assert np.isfinite(cam).all()


def test_fused_samples_equal_the_input_labeling_builds(
    world: World, fused_samples: list, tmp_path: Path
) -> None:
    """A sample's input is what label_scene's input function makes of the simulated log of
    the same drive (same seed, same camera stream): bit for bit."""
    from autolabel.grid import BevGrid
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.logs.simulated import write_simulated_log
    from autolabel.model_input import build_projector, log_sweeps, stream_keyframe_inputs

    samples = fused_samples
    log = write_simulated_log(
        world, tmp_path / "s.mcap", seconds=1.2, seed=3, cameras=True, camera_size_px=SIZE
    ).path
    with SceneLogReader(log) as r:
        kf = [(t, r.pose_at(t)) for t in r.keyframe_times(hz=2.0)]
        grid = BevGrid()
        inputs = [
            x
            for *_, x in stream_keyframe_inputs(
                "fused",
                kf,
                grid=grid,
                sweeps=log_sweeps(r),
                images=r.iter_images(),
                pose_at=r.pose_at,
                projector=build_projector("fused", grid, r.cameras),
            )
        ]
    assert len(inputs) == len(samples) == 3
    for s, x in zip(samples, inputs, strict=True):
        np.testing.assert_array_equal(s.bev, x)


def test_cache_records_its_channels_and_refuses_to_mix(world: World, tmp_path: Path) -> None:
    cfg = DatagenConfig(seconds=0.6)
    paths = build_cache([("road", world)], tmp_path, scenes_per_world=1, cfg=cfg, progress=False)
    assert len(paths) == 1
    assert json.loads((tmp_path / CHANNELS_FILE).read_text())["channels"] == list(
        INPUT_CHANNELS["lidar"]
    )
    assert cache_channels(tmp_path) == cache_channels(paths[0]) == INPUT_CHANNELS["lidar"]
    cam = replace(cfg, cameras=True, camera_size_px=SIZE)
    with pytest.raises(ValueError, match=r"holds samples of 8 channels \(lidar\).*13 \(fused\)"):
        build_cache([("road", world)], tmp_path, scenes_per_world=2, cfg=cam, progress=False)
    # a cache from before channels.json: its 8-channel shards say LiDAR
    (tmp_path / CHANNELS_FILE).unlink()
    assert cache_channels(tmp_path) == INPUT_CHANNELS["lidar"]
    (tmp_path / CHANNELS_FILE).write_text('{"channels": ["intensity_mean"]}')
    with pytest.raises(ValueError, match="none of the input settings"):
        cache_channels(tmp_path)
    assert load_shard(paths[0])[0].bev.shape[0] == 8


def test_cache_records_its_lidar_window_and_refuses_another(world: World, tmp_path: Path) -> None:
    """The manifest names the +-window the samples were accumulated over; resuming a cache at
    another window would mix two inputs in one cache, so it is refused before anything runs."""
    from autolabel.bev import BevConfig

    cfg = DatagenConfig(seconds=0.6, bev=BevConfig(window_s=0.3, drop_moving=False))
    paths = build_cache([("road", world)], tmp_path, scenes_per_world=1, cfg=cfg, progress=False)
    manifest = json.loads((tmp_path / CHANNELS_FILE).read_text())
    assert manifest["window_s"] == 0.3 and manifest["drop_moving"] is False
    assert cache_bev_config(tmp_path) == cache_bev_config(paths[0]) == cfg.bev
    wider = replace(cfg, bev=BevConfig(window_s=2.0, drop_moving=False))
    with pytest.raises(ValueError, match=r"\+-0.3 s LiDAR window, .* this run makes a \+-2 s"):
        build_cache([("road", world)], tmp_path, scenes_per_world=2, cfg=wider, progress=False)
    dropping = replace(cfg, bev=BevConfig(window_s=0.3, drop_moving=True))
    with pytest.raises(
        ValueError, match=r"moving objects kept, this run .* moving objects dropped"
    ):
        build_cache([("road", world)], tmp_path, scenes_per_world=2, cfg=dropping, progress=False)
    assert manifest["road_surface"] == ROAD_SURFACE == cache_road_surface(tmp_path)
    assert cache_road_surface(paths[0]) == ROAD_SURFACE  # a shard file: its directory's
    # a cache whose heights are above the road surface of before (no road_surface recorded)
    # is not resumed by code that fits another
    (tmp_path / CHANNELS_FILE).write_text(
        json.dumps({k: v for k, v in manifest.items() if k != "road_surface"})
    )
    assert cache_road_surface(tmp_path) == "quadratic"
    (tmp_path / CHANNELS_FILE).write_text(json.dumps({**manifest, "road_surface": 3}))
    with pytest.raises(ValueError, match="road_surface is 3"):
        cache_road_surface(tmp_path)
    (tmp_path / CHANNELS_FILE).write_text(
        json.dumps({k: v for k, v in manifest.items() if k != "road_surface"})
    )
    with pytest.raises(
        ValueError, match="above the 'quadratic' road surface, this code .* 'spline'"
    ):
        build_cache([("road", world)], tmp_path, scenes_per_world=2, cfg=cfg, progress=False)
    assert len(list(tmp_path.glob("*.npz"))) == 1  # nothing written by the refused runs
    # a manifest from before the window was recorded: those caches were all +-1 s, moving
    # objects kept
    (tmp_path / CHANNELS_FILE).write_text(json.dumps({"channels": list(INPUT_CHANNELS["lidar"])}))
    assert cache_bev_config(tmp_path) == BevConfig(window_s=1.0, drop_moving=False)
    (tmp_path / CHANNELS_FILE).unlink()
    assert cache_bev_config(tmp_path) == BevConfig(window_s=1.0, drop_moving=False)
    bad = {"channels": list(INPUT_CHANNELS["lidar"]), "drop_moving": "yes"}
    (tmp_path / CHANNELS_FILE).write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="drop_moving is 'yes'"):
        cache_bev_config(tmp_path)


def test_a_mix_of_caches_of_two_lidar_inputs_is_refused(tmp_path: Path) -> None:
    from autolabel.bev import BevConfig

    for name, window, drop in (
        ("a", 1.0, False),
        ("b", 1.0, False),
        ("c", 2.0, False),
        ("d", 1.0, True),
    ):
        sample = TrainSample("t", np.zeros((8, 4, 4)), np.zeros((0, 4, 4)), [])
        save_shard(tmp_path / name / "s0", [sample])
        manifest = {
            "channels": list(INPUT_CHANNELS["lidar"]),
            "window_s": window,
            "drop_moving": drop,
        }
        (tmp_path / name / CHANNELS_FILE).write_text(json.dumps(manifest))
    mix = tmp_path / "mix.json"
    mix.write_text(json.dumps({"caches": [{"path": "a"}, {"path": "b", "repeat": 2}]}))
    assert cache_bev_config(mix) == BevConfig(window_s=1.0, drop_moving=False)
    mix.write_text(json.dumps({"caches": [{"path": "a"}, {"path": "c"}]}))
    with pytest.raises(ValueError, match=r"different LiDAR inputs.*c: a \+-2 s"):
        cache_bev_config(mix)
    mix.write_text(json.dumps({"caches": [{"path": "a"}, {"path": "d"}]}))
    with pytest.raises(ValueError, match=r"different LiDAR inputs.*d: .*moving objects dropped"):
        cache_bev_config(mix)


def test_datagen_cli_window(tmp_path: Path, capsys) -> None:
    from autolabel.cli import main

    out = tmp_path / "cache"
    for bad in ("-1", "nan", "31"):
        assert main(["datagen", "--map", "procedural:0", "--window", bad, "-o", str(out)]) == 2
        assert "--window must be 0-30 seconds" in capsys.readouterr().err
        assert not out.exists()


def test_parallel_scenes_write_the_same_shards(world: World, tmp_path: Path) -> None:
    """--jobs 2 simulates scenes in forked processes; each scene has its own seed, so the
    shards hold the same samples as one process writes, in the same order; a rerun resumes."""
    cfg = DatagenConfig(seconds=1.2)
    worlds = [("road", world), ("road2", world)]
    one = build_cache(worlds, tmp_path / "one", scenes_per_world=2, cfg=cfg, progress=False)
    two = build_cache(worlds, tmp_path / "two", scenes_per_world=2, cfg=cfg, progress=False, jobs=2)
    assert [p.name for p in one] == [p.name for p in two] and len(one) == 4
    for a, b in zip(one, two, strict=True):
        sa, sb = load_shard(a), load_shard(b)
        assert [s.token for s in sa] == [s.token for s in sb]
        for x, y in zip(sa, sb, strict=True):
            np.testing.assert_array_equal(x.bev, y.bev)
            np.testing.assert_array_equal(x.masks, y.masks)
    mtime = two[0].stat().st_mtime_ns
    again = build_cache(
        worlds, tmp_path / "two", scenes_per_world=2, cfg=cfg, progress=False, jobs=2
    )
    assert again == two and two[0].stat().st_mtime_ns == mtime
    with pytest.raises(ValueError, match="jobs"):
        build_cache(worlds, tmp_path / "bad", scenes_per_world=1, cfg=cfg, jobs=0)


def test_a_mix_has_its_caches_channels_and_they_must_agree(tmp_path: Path) -> None:
    for name, kind in (("lidar_a", "lidar"), ("lidar_b", "lidar"), ("cam", "camera")):
        channels = INPUT_CHANNELS[kind]
        sample = TrainSample("t", np.zeros((len(channels), 4, 4)), np.zeros((0, 4, 4)), [])
        save_shard(tmp_path / name / "s0", [sample])
        (tmp_path / name / CHANNELS_FILE).write_text(json.dumps({"channels": list(channels)}))
    mix = tmp_path / "mix.json"
    mix.write_text(json.dumps({"caches": [{"path": "lidar_a"}, {"path": "lidar_b", "repeat": 2}]}))
    assert cache_channels(mix) == INPUT_CHANNELS["lidar"]
    mix.write_text(json.dumps({"caches": [{"path": "lidar_a"}, {"path": "cam"}]}))
    with pytest.raises(ValueError, match=r"mix .*mix.json hold different input channels.*cam: 5"):
        cache_channels(mix)


@pytest.mark.parametrize(
    "text, readers",
    [
        ("{not json", (cache_channels, cache_bev_config, cache_road_surface)),
        ('["lidar"]', (cache_channels, cache_bev_config, cache_road_surface)),
        ('{"window_s": 2}', (cache_channels,)),  # no channels
        ('{"channels": ["bev_max_intensity"], "window_s": "wide"}', (cache_bev_config,)),
        ('{"channels": ["bev_max_intensity"], "drop_moving": 1}', (cache_bev_config,)),
        ('{"road_surface": 3}', (cache_road_surface,)),
    ],
)
def test_a_broken_channel_manifest_is_named(tmp_path: Path, text: str, readers: tuple) -> None:
    (tmp_path / CHANNELS_FILE).write_text(text)
    save_shard(tmp_path / "s0", [TrainSample("t", np.zeros((8, 4, 4)), np.zeros((0, 4, 4)), [])])
    for read in readers:
        for where in (tmp_path, tmp_path / "s0.npz"):  # the cache, or one of its shards
            with pytest.raises(ValueError, match=r"channels\.json is not a channel manifest"):
                read(where)
    assert (tmp_path / CHANNELS_FILE).read_text() == text  # read, never rewritten


def test_datagen_cli_rejects_a_bad_camera_size() -> None:
    from autolabel.commands.datagen import _size

    assert _size("96x54") == (96, 54)
    with pytest.raises(ValueError, match="WIDTHxHEIGHT"):
        _size("96")


def test_datagen_drive_options_reach_the_simulator(tmp_path: Path, capsys) -> None:
    from autolabel.cli import main

    sim = DatagenConfig(speed_mps=(2.0, 10.0), stop_prob=0.5).sim_config()
    assert (sim.speed_mps, sim.stop_prob) == ((2.0, 10.0), 0.5)
    out = tmp_path / "cache"
    for flags, named in (
        (["--speed", "0:5"], "--speed"),
        (["--speed", "fast"], "--speed"),
        (["--stop-prob", "2"], "--stop-prob"),
    ):
        argv = ["datagen", "--map", "procedural:0", *flags, "-o", str(out)]
        assert main(argv) == 2
        assert named in capsys.readouterr().err
        assert not out.exists()  # refused before anything is simulated or written


def test_masks_drawn_again_from_the_gt_vectors(lidar_samples: list) -> None:
    """One cache serves both arms of the ablation: its GT vectors give back its own polygon
    masks exactly, and boundaries as thin lines in polyline mode."""
    from autolabel.dataset import rasterize_boundaries_as
    from autolabel.tracing.vectorize import is_line_mask

    grid = DatagenConfig().grid
    again = rasterize_boundaries_as(lidar_samples, "polygon", grid)
    for a, b in zip(lidar_samples, again, strict=True):
        np.testing.assert_array_equal(a.class_ids, b.class_ids)
        np.testing.assert_array_equal(a.masks, b.masks)
        assert b.bev is a.bev and b.elements == a.elements
    lines = rasterize_boundaries_as(lidar_samples, "polyline", grid)
    for a, b in zip(lidar_samples, lines, strict=True):
        bnd = b.masks[b.class_ids == 2]
        assert len(bnd) and all(is_line_mask(m, 1.5) for m in bnd)
        assert not any(is_line_mask(m, 1.5) for m in a.masks[a.class_ids == 2])
        np.testing.assert_array_equal(b.masks[b.class_ids == 0], a.masks[a.class_ids == 0])
    bare = replace(lidar_samples[0], elements=())
    with pytest.raises(ValueError, match="no GT vectors"):
        rasterize_boundaries_as([bare], "polyline", grid)
    with pytest.raises(ValueError, match="lines"):
        rasterize_boundaries_as(lidar_samples, "lines", grid)


def test_road_relief_needs_terrain(tmp_path: Path, capsys) -> None:
    from autolabel.cli import main

    with pytest.raises(ValueError, match="road_relief_m"):
        DatagenConfig(road_relief_m=0.3)
    assert DatagenConfig(road_relief_m=0.3, terrain=True).road_relief_m == 0.3
    out = tmp_path / "cache"
    assert main(["datagen", "--map", "procedural:0", "--road-relief", "0.3", "-o", str(out)]) == 2
    assert "--road-relief" in capsys.readouterr().err and not out.exists()
    assert main(["datagen", "--map", "procedural:0", "--jobs", "0", "-o", str(out)]) == 2
    assert "--jobs must be >= 1" in capsys.readouterr().err and not out.exists()


def test_seed_ranges_expand_for_both_procedural_styles() -> None:
    from autolabel.commands.datagen import _expand

    assert _expand("procedural:3-5") == ["procedural:3", "procedural:4", "procedural:5"]
    assert _expand("urban:7-8") == ["urban:7", "urban:8"]
    assert _expand("urban:7") == ["urban:7"]
    assert _expand("skewed:3-4") == ["skewed:3", "skewed:4"]
    assert _expand("bikelane:5-6") == ["bikelane:5", "bikelane:6"]
    assert _expand("sheared:5-6") == ["sheared:5", "sheared:6"]
    assert _expand("unmarked:7-7") == ["unmarked:7"]
    assert _expand("wide:8-9") == ["wide:8", "wide:9"]
    with pytest.raises(ValueError, match="urban:A-B"):
        _expand("urban:9-2")


def test_window_range_draws_sparse_widest_and_between() -> None:
    from autolabel.datagen import SPARSE_WINDOW_S, WindowRange

    rng = np.random.default_rng(0)
    w = np.array([WindowRange(0.0, 6.0).draw(rng) for _ in range(4000)])
    assert w.min() >= 0.0 and w.max() == 6.0
    assert abs((w < SPARSE_WINDOW_S).mean() - 0.25) < 0.03  # 1-5 sweeps at 10 Hz
    assert abs((w == 6.0).mean() - 0.25) < 0.03  # the widest, labeling's window
    between = w[(w >= SPARSE_WINDOW_S) & (w < 6.0)]
    # log-uniform in [0.25, 6]: its median is their geometric mean, 1.22 s
    assert abs(np.median(between) - np.sqrt(SPARSE_WINDOW_S * 6.0)) < 0.15
    # a range below the sparse limit is drawn from uniformly, a point range is that window
    low = [WindowRange(0.0, 0.2).draw(rng) for _ in range(200)]
    assert min(low) >= 0.0 and max(low) <= 0.2 and len(set(low)) == 200
    assert {WindowRange(1.5, 1.5).draw(rng) for _ in range(5)} == {1.5}
    # the same drive, world and keyframe: the same window; another of any: another
    f = WindowRange(0.0, 6.0).window_of(seed=3, world_name="road")
    assert [f(i) for i in range(8)] == [f(i) for i in range(8)]
    g = WindowRange(0.0, 6.0).window_of(seed=4, world_name="road")
    h = WindowRange(0.0, 6.0).window_of(seed=3, world_name="road2")
    assert [f(i) for i in range(8)] != [g(i) for i in range(8)] != [h(i) for i in range(8)]
    for lo, hi in ((-0.1, 1.0), (2.0, 1.0), (0.0, 31.0), (float("nan"), 1.0)):
        with pytest.raises(ValueError, match="a window range must be 0 <= MIN <= MAX <= 30"):
            WindowRange(lo, hi)


def test_a_cache_with_a_window_range_holds_keyframes_of_different_sweep_counts(
    world: World, tmp_path: Path
) -> None:
    """Each keyframe gets its own window, recorded as its sweep count; the input is exactly
    the one a fixed window of that length builds; the same seed builds the same cache; the
    manifest names the range and a resume with another is refused."""
    from autolabel.bev import BevConfig
    from autolabel.datagen import WindowRange, cache_window_range, describe_bev

    rng_cfg = DatagenConfig(
        seconds=3.0,
        bev=BevConfig(window_s=1.0, drop_moving=False),
        window_range=WindowRange(0.0, 1.0),
    )
    paths = build_cache(
        [("road", world)], tmp_path / "a", scenes_per_world=1, cfg=rng_cfg, progress=False
    )
    samples = load_shard(paths[0])
    counts = [s.num_sweeps for s in samples]
    assert len(samples) >= 6 and len(set(counts)) >= 3, counts
    assert min(counts) <= 5  # a sparse keyframe
    again = load_shard(
        build_cache(
            [("road", world)], tmp_path / "b", scenes_per_world=1, cfg=rng_cfg, progress=False
        )[0]
    )
    assert [s.num_sweeps for s in again] == counts
    for x, y in zip(samples, again, strict=True):
        np.testing.assert_array_equal(x.bev, y.bev)
    # each keyframe's input is the fixed-window input of its drawn window
    draw = WindowRange(0.0, 1.0).window_of(seed=0, world_name=world.name)
    windows = [draw(i) for i in range(len(samples))]
    for k in (int(np.argmin(counts)), int(np.argmax(counts))):
        fixed = DatagenConfig(seconds=3.0, bev=BevConfig(window_s=windows[k], drop_moving=False))
        ref = list(scene_samples(world, seed=0, cfg=fixed))[k]
        assert ref.token == samples[k].token and ref.num_sweeps == counts[k]
        np.testing.assert_array_equal(ref.bev, samples[k].bev)
    # a fixed window records its sweep counts too: +-1 s holds 21 sweeps 1 s from either end
    # of the 3 s drive (31 sweeps), fewer at its ends
    fixed = DatagenConfig(seconds=3.0, bev=BevConfig(window_s=1.0, drop_moving=False))
    want = [11, 16, 21, 21, 21, 16, 11]
    assert [s.num_sweeps for s in scene_samples(world, seed=0, cfg=fixed)] == want
    manifest = json.loads((tmp_path / "a" / CHANNELS_FILE).read_text())
    assert manifest["window_range_s"] == [0.0, 1.0] and manifest["window_s"] == 1.0
    assert cache_window_range(tmp_path / "a") == WindowRange(0.0, 1.0)
    assert cache_window_range(paths[0]) == WindowRange(0.0, 1.0)
    assert describe_bev(rng_cfg.bev, WindowRange(0.0, 1.0)).startswith(
        "a LiDAR window drawn per keyframe from 0-1 s"
    )
    other = replace(rng_cfg, window_range=WindowRange(0.5, 1.0))
    with pytest.raises(ValueError, match=r"from 0-1 s, .* this run makes .* from 0.5-1 s"):
        build_cache(
            [("road", world)], tmp_path / "a", scenes_per_world=2, cfg=other, progress=False
        )
    fixed = replace(rng_cfg, window_range=None)  # +-1 s for every keyframe
    with pytest.raises(ValueError, match=r"from 0-1 s, .* this run makes a \+-1 s LiDAR window"):
        build_cache(
            [("road", world)], tmp_path / "a", scenes_per_world=2, cfg=fixed, progress=False
        )
    assert len(list((tmp_path / "a").glob("*.npz"))) == 1
    with pytest.raises(ValueError, match="must be the window range's max"):
        replace(rng_cfg, window_range=WindowRange(0.0, 2.0))
    with pytest.raises(ValueError, match="for LiDAR caches"):
        replace(rng_cfg, cameras=True)


def test_datagen_cli_window_range(tmp_path: Path, capsys) -> None:
    from autolabel.cli import main

    out = tmp_path / "cache"
    base = ["datagen", "--map", "procedural:0", "-o", str(out)]
    for bad in (["3", "1"], ["-1", "2"], ["0", "31"], ["nan", "1"]):
        assert main([*base, "--window-range", *bad]) == 2
        assert "--window-range: a window range must be 0 <= MIN <= MAX <= 30" in (
            capsys.readouterr().err
        )
    assert main([*base, "--window-range", "0", "6", "--window", "2"]) == 2
    assert "--window S or --window-range MIN MAX, not both" in capsys.readouterr().err
    assert main([*base, "--window-range", "0", "6", "--cameras"]) == 2
    assert "not with --cameras" in capsys.readouterr().err
    assert not out.exists()
