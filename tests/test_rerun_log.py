"""Rerun review recordings (issue 8): what a recording holds, read back with RrdReader."""

import socket
import subprocess
import time

import numpy as np
import pytest
from rerun.chunk import RrdReader

from autolabel.bev import NUM_BEV_CHANNELS, SweepWindow
from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.grid import BevGrid
from autolabel.keyframe_lidar import KeyframeLidarTap
from autolabel.pipeline import LabelConfig, label_scene
from autolabel.rerun_hub import rerun_binary, start_hub
from autolabel.rerun_log import (
    close_recording,
    log_gt_map,
    log_keyframe,
    log_scene_map,
    log_trajectory,
    open_recording,
    relog_review,
    segmentation,
)
from tests.helpers.scenes import write_straight_road_log


def _entities(path):
    reader = RrdReader(str(path))
    chunks = list(reader.stream().to_chunks())
    return reader, chunks, {str(c.entity_path) for c in chunks}


def test_recording_has_the_review_entities(tmp_path):
    grid = BevGrid()
    path = tmp_path / "rec.rrd"
    rec = open_recording("scene-1", 3, path=path)
    poses = [Pose.from_xy_yaw(5.0 * k, 0.0, 0.0, timestamp_ns=k * 500_000_000) for k in range(3)]
    masks = np.zeros((2, *grid.shape), bool)
    masks[0, 50:60, 10:12] = True
    masks[1, 100:120, 60:80] = True
    els = [
        MapElement(0, [[10.0, 10.0], [15.0, 10.0]], score=0.8),
        MapElement(1, [[0, -3], [3, -3], [3, 0]], score=0.6),
    ]
    for k, p in enumerate(poses):
        log_keyframe(
            rec,
            k,
            p.timestamp_ns,
            p,
            grid,
            bev=np.random.default_rng(k).random((NUM_BEV_CHANNELS, *grid.shape), dtype=np.float32),
            masks=masks,
            class_ids=np.array([0, 1]),
            scores=np.array([0.8, 0.6]),
            elements=els,
            points_ego=np.random.default_rng(k).random((1000, 4), dtype=np.float32),
        )
    log_trajectory(rec, poses)
    scene = VectorMap(
        (
            MapElement(0, [[0, 2], [40, 2]], element_id="e1"),
            MapElement(2, [[0, -6], [40, -6]], element_id="e2"),
        )
    )
    log_scene_map(rec, scene, {"e1": "accepted"})
    log_gt_map(rec, scene)
    rec.flush()
    del rec
    reader, chunks, ents = _entities(path)
    assert {
        "/bev/input",
        "/bev/masks",
        "/bev/vectors",
        "/world/lidar",
        "/world/ego",
        "/world/trajectory",
    } <= ents
    assert {"/world/map/divider", "/world/map/boundary", "/world/gt/divider"} <= ents
    assert [r.recording_id for r in reader.recordings()] == ["scene-1:v3"]
    frames = sum(
        c.num_rows for c in chunks if str(c.entity_path) == "/bev/input" and not c.is_static
    )
    assert frames == 3  # one BEV image per keyframe
    assert "frame" in next(c for c in chunks if str(c.entity_path) == "/bev/masks").timeline_names


def test_segmentation_puts_best_instance_on_top():
    masks = np.zeros((2, 4, 4), bool)
    masks[:, 1:3, 1:3] = True
    seg = segmentation(masks, np.array([0, 2]), np.array([0.9, 0.4]), (4, 4))
    assert seg[1, 1] == 1 and seg[0, 0] == 0


# --- recordings written by label_scene, read back (issue 8) ----------------------------------


def _rows(chunks, entity):
    """Concatenated record-batch columns of one entity's chunks (static and temporal)."""
    out: dict[str, list] = {}
    for c in chunks:
        if str(c.entity_path) == entity:
            rb = c.to_record_batch()
            for name in rb.schema.names:
                if name not in ("log_time", "sensor_time"):  # ns timestamps need pandas
                    out.setdefault(name, []).extend(rb.column(name).to_pylist())
    return out


@pytest.fixture(scope="module")
def oracle_recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    log = write_straight_road_log(d / "road.mcap", seconds=3.0, points_per_sweep=1500)
    result = label_scene(
        log,
        model=None,
        config=LabelConfig(oracle=True),
        out_dir=d / "out",
        scene_id="scene-9",
        version=2,
    )
    return result, d / "out" / "recording.rrd"


def test_label_scene_recording_reads_back(oracle_recording):
    result, path = oracle_recording
    reader, chunks, ents = _entities(path)
    assert [r.recording_id for r in reader.recordings()] == ["scene-9:v2"]
    assert {
        "/bev/input", "/bev/masks", "/bev/vectors", "/world/lidar", "/world/ego",
        "/world/trajectory", "/world/map/divider", "/world/map/boundary",
        "/world/map/ped_crossing", "/world/gt/divider", "/world/gt/boundary",
    } <= ents  # fmt: skip
    n = result.summary["keyframes"]
    assert n == 6
    for entity in ("/bev/input", "/bev/masks", "/world/lidar"):
        assert sorted(_rows(chunks, entity)["frame"]) == list(range(n)), entity
    # class ids in the segmentation: 0 background, 1 divider, 2 crossing, 3 boundary
    seg = _rows(chunks, "/bev/masks")
    ids = set()
    for buf in seg["SegmentationImage:buffer"]:
        ids |= set(np.unique(np.frombuffer(bytes(buf[0]), np.uint8)).tolist())
    assert {0, 1, 3} <= ids <= {0, 1, 2, 3}
    labels = [lab for row in _rows(chunks, "/bev/vectors")["LineStrips2D:labels"] for lab in row]
    assert any(lab.startswith("divider 1.00") for lab in labels)
    assert any(lab.startswith("boundary ") for lab in labels)
    # the LiDAR is the accumulated window, thinned: more than one sweep's share, in the map frame
    lidar = _rows(chunks, "/world/lidar")["Points3D:positions"]
    assert all(1500 < len(p) <= 20_000 for p in lidar)
    xs = np.array([q[0] for q in lidar[-1]])
    assert 20.0 - 40 < xs.mean() < 20.0 + 40  # around the last keyframe's ego (x = 25 m)


def test_recording_of_a_log_without_gt_has_no_gt_entity(tmp_path):
    import torch

    from autolabel.model.checkpoint import LoadedModel
    from autolabel.model.polymap import build_model, tiny_config

    torch.set_num_threads(1)
    log = write_straight_road_log(
        tmp_path / "nogt.mcap", with_gt=False, seconds=1.0, points_per_sweep=500
    )
    cfg = tiny_config()
    model = LoadedModel(model=build_model(cfg).eval(), config=cfg, version="untrained")
    label_scene(log, model=model, config=LabelConfig(), out_dir=tmp_path / "o", version=1)
    reader, _, ents = _entities(tmp_path / "o" / "recording.rrd")
    assert [r.recording_id for r in reader.recordings()] == ["nogt:v1"]
    assert "/bev/input" in ents and "/world/lidar" in ents
    assert not any(e.startswith("/world/gt") for e in ents)


def test_relog_review_keeps_the_recording_and_shows_the_states(oracle_recording, tmp_path):
    result, path = oracle_recording
    els = list(result.scene_map)
    divider = next(e for e in els if e.class_id == 0)
    boundary = next(e for e in els if e.class_id == 2)
    states = {divider.element_id: "accepted", boundary.element_id: "rejected"}
    out = relog_review(path, tmp_path / "reviewed.rrd", result.scene_map, states)
    reader, chunks, ents = _entities(out)
    assert [r.recording_id for r in reader.recordings()] == ["scene-9:v2"]
    assert {"/bev/input", "/world/lidar", "/world/gt/divider"} <= ents  # everything copied
    assert sum(c.num_rows for c in chunks if str(c.entity_path) == "/bev/input") == 6
    # the newest static row is the re-logged one (what a viewer shows)
    div = _rows(chunks, "/world/map/divider")
    last = div["LineStrips3D:labels"][-1]
    assert f"{divider.element_id} accepted 1.00" in last
    assert sum("pending" in lab for lab in last) == len(last) - 1
    accepted = (40 << 24) | (220 << 16) | (90 << 8) | 255
    assert accepted in div["LineStrips3D:colors"][-1]
    assert accepted not in div["LineStrips3D:colors"][0]  # as labeled: all pending
    bnd = _rows(chunks, "/world/map/boundary")["LineStrips3D:labels"][-1]
    assert f"{boundary.element_id} rejected 1.00" in bnd


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_unreachable_hub_does_not_fail_the_recording(tmp_path):
    path = tmp_path / "r.rrd"
    t0 = time.monotonic()
    rec = open_recording("s", 1, path=path, grpc_url=f"rerun+http://127.0.0.1:{_free_port()}/proxy")
    log_trajectory(rec, [Pose.from_xy_yaw(k, 0, 0) for k in range(3)])
    close_recording(rec)
    del rec
    assert time.monotonic() - t0 < 5.0
    assert "/world/trajectory" in _entities(path)[2]


def test_keyframe_lidar_tap_matches_the_bev_window():
    """The tap hands each keyframe the points the BEV window holds for it."""
    rng = np.random.default_rng(0)
    sweeps = []
    for k in range(20):
        pts = rng.uniform(-10, 10, (300, 4)).astype(np.float32)
        sweeps.append((k * 100_000_000, Pose.from_xy_yaw(0.5 * k, 0.0, 0.1 * k), pts))
    keyframes = [(t, p) for t, p, _ in sweeps[::5]]
    tap = KeyframeLidarTap(keyframes, window_s=0.3, max_points_per_sweep=100)
    passed = list(tap.wrap(iter(sweeps)))
    assert len(passed) == 20
    ref = SweepWindow(window_s=0.3, max_points_per_sweep=100)
    for t, p, pts in sweeps:
        ref.push(t, p, pts)
    for i, (t, p) in enumerate(keyframes):
        got = tap.take(i)
        want = ref.points_at(t, p)
        assert got is not None and got.shape == want.shape
        np.testing.assert_allclose(got, want, atol=1e-4)
        assert tap.take(i) is None  # handed out once


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a saved live stream has none
def test_live_hub_receives_the_recording(tmp_path):
    """A recording streamed to the hub `autolabel serve` starts reaches a subscriber."""
    hub = start_hub(port=_free_port(), web_port=None)
    saver = None
    try:
        rec = open_recording("live", 4, path=tmp_path / "file.rrd", grpc_url=hub.grpc_url)
        log_trajectory(rec, [Pose.from_xy_yaw(k, 0, 0) for k in range(3)])
        close_recording(rec)
        del rec
        out = tmp_path / "from-hub.rrd"
        saver = subprocess.Popen(
            [str(rerun_binary()), hub.grpc_url, "--save", str(out), "--bind", "127.0.0.1",
             "--port", str(_free_port())],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 20
        while not (out.is_file() and out.stat().st_size > 1000) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)
        saver.terminate()
        saver.wait(10)
        reader, _, ents = _entities(out)
        assert "live:v4" in [r.recording_id for r in reader.recordings()]
        assert "/world/trajectory" in ents
    finally:
        if saver is not None and saver.poll() is None:
            saver.kill()
        hub.stop()
    assert hub.process.poll() is not None


# --- review colours and the top-down view (issue 39) -----------------------------------------


def test_every_review_colour_stands_out_from_the_lidar_and_the_gt():
    from autolabel.rerun_log import CLASS_COLORS, GT_COLOR, REVIEW_COLORS

    colours = {f"pending {c}": (*rgb, 255) for c, rgb in enumerate(CLASS_COLORS)}
    colours.update(REVIEW_COLORS)
    rgb = {k: np.array(v[:3], float) for k, v in colours.items()}
    for name, c in rgb.items():
        # the LiDAR is grey (r = g = b): a colour with chroma >= 80 never reads as it
        assert c.max() - c.min() >= 80, name
        assert np.linalg.norm(c - np.array(GT_COLOR[:3])) >= 100, f"{name} looks like the GT"
    names = sorted(rgb)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert np.linalg.norm(rgb[a] - rgb[b]) >= 60, f"{a} and {b} look alike"


def test_top_down_view_holds_the_map_over_the_lidar(oracle_recording):
    result, path = oracle_recording
    _, chunks, ents = _entities(path)
    assert {
        "/top/lidar",
        "/top/trajectory",
        "/top/map/divider",
        "/top/map/boundary",
        "/top/gt/divider",
    } <= ents
    top = _rows(chunks, "/top/map/divider")
    strips = top["LineStrips2D:strips"][-1]
    want = [e.closed_points() for e in result.scene_map.of_class(0)]
    assert len(strips) == len(want)
    for got, w in zip(strips, want, strict=True):
        # map frame (x, y) drawn at (x, -y): north up on screen
        np.testing.assert_allclose(
            np.asarray(got, float), np.column_stack([w[:, 0], -w[:, 1]]), atol=1e-4
        )
    assert top["LineStrips2D:show_labels"][-1] in (False, [False])  # labels off by default
    order = {
        e: _rows(chunks, e)[f"{kind}:draw_order"][-1]
        for e, kind in (
            ("/top/lidar", "Points2D"),
            ("/top/gt/divider", "LineStrips2D"),
            ("/top/map/divider", "LineStrips2D"),
        )
    }
    flat = {k: (v[0] if isinstance(v, list) else v) for k, v in order.items()}
    assert flat["/top/lidar"] < flat["/top/gt/divider"] < flat["/top/map/divider"]
    assert (
        sum(c.num_rows for c in chunks if str(c.entity_path) == "/top/lidar")
        == result.summary["keyframes"]
    )
    # rerun's own reader loads it, blueprint included
    done = subprocess.run(
        [rerun_binary(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_pipeline_review_states_colour_the_map(tmp_path):
    from autolabel.rerun_log import REVIEW_COLORS

    path = tmp_path / "r.rrd"
    rec = open_recording("s", 1, path=path, bounds_m=(0.0, -10.0, 40.0, 10.0))
    scene = VectorMap(
        (
            MapElement(
                0,
                [[0, 2], [40, 2]],
                score=0.99,
                element_id="a",
                attrs={"review_state": "auto_accepted"},
            ),
            MapElement(
                0, [[0, -2], [40, -2]], score=0.4, element_id="p", attrs={"review_state": "pending"}
            ),
        )
    )
    log_scene_map(rec, scene)
    close_recording(rec)
    del rec
    _, chunks, _ = _entities(path)
    r, g, b, a = REVIEW_COLORS["auto_accepted"]
    auto = (r << 24) | (g << 16) | (b << 8) | a
    for entity, kind in (
        ("/world/map/divider", "LineStrips3D"),
        ("/top/map/divider", "LineStrips2D"),
    ):
        rows = _rows(chunks, entity)
        assert rows[f"{kind}:colors"][-1][0] == auto
        assert rows[f"{kind}:colors"][-1][1] != auto
        assert rows[f"{kind}:labels"][-1] == ["a auto_accepted 0.99", "p pending 0.40"]
