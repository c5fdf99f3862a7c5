import numpy as np
import pytest

from autolabel.bev import (
    BEV_CHANNELS,
    HEIGHT_SCALE_M,
    MOVING_LOW_M,
    BevConfig,
    SweepWindow,
    bev_features,
)
from autolabel.elements import Pose
from autolabel.grid import BevGrid
from autolabel.scene import POINT_DTYPE

CH = {name: i for i, name in enumerate(BEV_CHANNELS)}


def _cloud(xyzi):
    pts = np.zeros(len(xyzi), dtype=POINT_DTYPE)
    arr = np.asarray(xyzi, dtype=np.float32)
    for i, f in enumerate(("x", "y", "z", "intensity")):
        pts[f] = arr[:, i]
    return pts


def test_points_land_in_their_cells():
    g = BevGrid()
    feats = bev_features(_cloud([[10.05, 0.1, 0.0, 100.0], [10.1, 0.2, 0.0, 20.0]]), g)
    assert feats.shape == (len(BEV_CHANNELS), 200, 100)
    r, c = int((30 - 10.05) // 0.3), int((15 - 0.1) // 0.3)
    obs = np.argwhere(feats[CH["observed"]] > 0)
    assert obs.tolist() == [[r, c]]
    expect_mean = (np.log1p(100) + np.log1p(20)) / 2 / np.log(256)
    assert feats[CH["intensity_mean"], r, c] == pytest.approx(expect_mean, rel=1e-5)
    assert feats[CH["intensity_max"], r, c] == pytest.approx(np.log1p(100) / np.log(256), rel=1e-5)
    # nothing outside the observed cell
    assert np.count_nonzero(feats[CH["intensity_max"]]) == 1


def test_curb_step_shows_in_height_relative_to_ground():
    g = BevGrid()
    rng = np.random.default_rng(0)
    xs = rng.uniform(-25, 25, 40000)
    ys = rng.uniform(-14, 14, 40000)
    zs = np.where(ys > 5.0, 0.15, 0.0) + rng.normal(0, 0.01, len(xs))  # sidewalk left of y=5
    feats = bev_features(np.stack([xs, ys, zs, np.full_like(xs, 10)], 1), g)
    left = feats[CH["height_min"], :, : int((15 - 6) / 0.3)]  # y > 6
    right = feats[CH["height_min"], :, int((15 - 4) / 0.3) :]  # y < 4
    step = (np.median(left[left != 0]) - np.median(right[right != 0])) * HEIGHT_SCALE_M
    assert 0.1 < step < 0.2


def test_height_follows_a_cresting_crowned_road_and_keeps_the_curb():
    """A street over a crest (vertical curve) with a crowned cross-section and a sidewalk on
    the left: the road reads ~0 everywhere (a plane leaves 0.2 m), and the curb is still a
    0.15 m step from the gutter to the sidewalk beside it."""
    g = BevGrid()
    rng = np.random.default_rng(1)
    xs = rng.uniform(-29, 29, 60000)
    ys = rng.uniform(-14, 14, 60000)
    # crest: 0.34 m down 29 m ahead; crowned 2 % at the gutters; the sidewalk is 0.15 m
    # above the gutter it starts at (y > 8 m)
    road = -0.0004 * xs**2 + 0.03 * xs - 0.00125 * np.minimum(np.abs(ys), 8.0) ** 2
    zs = road + np.where(ys > 8.0, 0.15, 0.0) + rng.normal(0, 0.005, len(xs))
    feats = bev_features(np.stack([xs, ys, zs, np.full_like(xs, 10)], 1), g)
    hmin = feats[CH["height_min"]] * HEIGHT_SCALE_M
    obs = feats[CH["observed"]] > 0
    cols_road = slice(int((15 - 7) / 0.3), None)  # y < 7
    road_res = np.abs(hmin[:, cols_road][obs[:, cols_road]])
    assert np.percentile(road_res, 90) < 0.05  # a plane: 0.20
    gutter = hmin[:, int((15 - 7.7) / 0.3) : int((15 - 6.5) / 0.3)]  # y in (6.5, 7.7)
    walk = hmin[:, int((15 - 9.5) / 0.3) : int((15 - 8.3) / 0.3)]  # y in (8.3, 9.5)
    step = np.median(walk[walk != 0]) - np.median(gutter[gutter != 0])
    assert 0.12 < step < 0.18


def test_sweeps_accumulate_in_the_keyframe_frame_and_window():
    win = SweepWindow(window_s=0.5)
    landmark = np.array([105.0, 50.0])  # a fixed point in the map
    for k in range(10):
        t = k * 100_000_000
        pose = Pose.from_xy_yaw(100.0 + k, 50.0, 0.0, timestamp_ns=t)
        local = pose.inverse().apply(landmark[None])[0]
        win.push(t, pose, _cloud([[local[0], local[1], 0.0, 50.0]]))
    key = Pose.from_xy_yaw(104.0, 50.0, 0.0)
    pts = win.points_at(400_000_000, key)
    assert len(pts) == 10  # all within +-0.5 s of t = 0.4 s
    assert np.allclose(pts[:, :2], [[1.0, 0.0]], atol=1e-4)
    assert len(win.points_at(900_000_000, key)) == 6  # t in [0.4, 0.9] s
    win.evict_before(900_000_000)
    assert len(win.points_at(400_000_000, key)) == 6
    with pytest.raises(ValueError, match="out of order"):
        win.push(0, key, _cloud([[0, 0, 0, 0]]))


def test_empty_and_nonfinite_points():
    g = BevGrid()
    assert not bev_features(np.zeros((0, 4), np.float32), g).any()
    feats = bev_features(np.array([[np.nan, 0, 0, 1], [1.0, 1.0, np.inf, 1]], np.float32), g)
    assert not feats.any()
    with pytest.raises(ValueError, match="window_s"):
        BevConfig(window_s=-1)


def test_deterministic():
    rng = np.random.default_rng(3)
    pts = np.column_stack(
        [rng.uniform(-30, 30, (5000, 2)), rng.normal(0, 0.3, 5000), rng.uniform(0, 255, 5000)]
    )
    a = bev_features(pts.astype(np.float32), BevGrid())
    b = bev_features(pts.astype(np.float32), BevGrid())
    assert np.array_equal(a, b)


def test_window_features_equal_features_of_gathered_points():
    rng = np.random.default_rng(5)
    g = BevGrid()
    win = SweepWindow(window_s=1.0)
    win_sweeps = []
    for k in range(5):
        pts = np.column_stack(
            [rng.uniform(-40, 40, (3000, 2)), rng.normal(0, 0.2, 3000), rng.uniform(0, 255, 3000)]
        )
        win_sweeps.append((Pose.from_xy_yaw(2.0 * k, 0.5 * k, 0.05 * k), pts.astype(np.float32)))
        win.push(k * 200_000_000, *win_sweeps[k])
    key = Pose.from_xy_yaw(4.0, 1.0, 0.1)
    # moving objects kept: points_at hands over one point set, whose sweeps it cannot tell apart
    keep = BevConfig(drop_moving=False)
    a = win.features_at(400_000_000, key, g, keep)
    b = bev_features(win.points_at(400_000_000, key), g, keep)
    assert np.allclose(a, b, atol=1e-4)
    # a keyframe's own narrower window (datagen's drawn windows): the sweeps within it only,
    # here the one at 400 ms and its two neighbours 200 ms away; wider than the buffer: refused
    one = SweepWindow(window_s=0.2)
    for k in range(1, 4):
        one.push(k * 200_000_000, *win_sweeps[k])
    c = win.features_at(400_000_000, key, g, keep, window_s=0.2)
    # (the same up to float32 rounding: each buffer is offset by its own first pose)
    assert np.allclose(c, one.features_at(400_000_000, key, g, keep), atol=1e-4)
    assert not np.allclose(c, a, atol=1e-4)
    with pytest.raises(ValueError, match="keyframe window of 1.5 s must be 0 to the buffer's 1 s"):
        win.features_at(400_000_000, key, g, keep, window_s=1.5)


def test_every_channel_equals_a_numpy_reference():
    """The compiled passes against np.minimum.at / np.add.at on a random cloud of many points
    per cell (with the surface the kernel fitted): count, intensity mean / max, and the
    height statistics relative to that surface, points above max_height_m left out."""
    from autolabel.bev import _DENSITY_REF, _surface_fit

    rng = np.random.default_rng(11)
    g = BevGrid()
    n = 60_000
    xy = rng.uniform([-35.0, -18.0], [35.0, 18.0], (n, 2))
    z = 0.01 * xy[:, 0] + rng.normal(0, 0.05, n) + np.where(rng.random(n) < 0.1, 4.0, 0.0)
    inten = rng.uniform(-5, 300, n)
    pts = np.column_stack([xy, z, inten]).astype(np.float32)
    feats = bev_features(pts, g)
    p64 = pts.astype(np.float64)
    rows, cols, inside = g.cell_of(p64[:, :2])
    k = rows[inside] * g.shape[1] + cols[inside]
    px, py, pz = p64[inside, 0], p64[inside, 1], p64[inside, 2]
    z_min = np.full(g.shape[0] * g.shape[1], np.inf)
    np.minimum.at(z_min, k, pz)
    s = _surface_fit(z_min, g)
    rel = pz - s.height(px, py)
    li = np.log1p(np.clip(p64[inside, 3], 0, 255)) / np.log(256.0)
    keep = rel <= BevConfig().max_height_m
    k, rel, li = k[keep], rel[keep], li[keep]
    m = g.shape[0] * g.shape[1]
    count = np.bincount(k, minlength=m).astype(float)
    obs = count > 0
    li_max = np.zeros(m)
    np.maximum.at(li_max, k, li)
    h_min, h_max = np.full(m, np.inf), np.full(m, -np.inf)
    np.minimum.at(h_min, k, rel)
    np.maximum.at(h_max, k, rel)
    safe = np.maximum(count, 1)
    mean = np.bincount(k, rel, minlength=m) / safe
    spread = np.sqrt(np.maximum(np.bincount(k, rel * rel, minlength=m) / safe - mean**2, 0))
    top = BevConfig().max_height_m / HEIGHT_SCALE_M
    expect = {
        "intensity_mean": np.bincount(k, li, minlength=m) / safe,
        "intensity_max": li_max,
        "density": np.minimum(np.log1p(count) / np.log1p(_DENSITY_REF), 1.0),
        "height_min": np.clip(h_min / HEIGHT_SCALE_M, -2.0, top),
        "height_max": np.clip(h_max / HEIGHT_SCALE_M, -2.0, top),
        "height_mean": np.clip(mean / HEIGHT_SCALE_M, -2.0, top),
        "height_spread": np.clip(spread / HEIGHT_SCALE_M, -2.0, top),
        "observed": obs.astype(float),
    }
    assert obs.sum() > 10_000 and count.max() >= 5
    for name, ref in expect.items():
        got = feats[CH[name]].reshape(-1)
        np.testing.assert_allclose(got, np.where(obs, ref, 0.0), atol=1e-5, err_msg=name)


def test_kernel_cells_agree_with_grid():
    g = BevGrid(resolution_m=0.15)
    rng = np.random.default_rng(9)
    xy = rng.uniform(-31, 31, (2000, 2))
    feats = bev_features(np.column_stack([xy, np.zeros(2000), np.ones(2000)]).astype(np.float32), g)
    rows, cols, inside = g.cell_of(xy.astype(np.float32).astype(np.float64))
    expect = np.zeros(g.shape, bool)
    expect[rows[inside], cols[inside]] = True
    assert np.array_equal(feats[CH["observed"]] > 0, expect)


def test_streaming_keyframes_match_full_window_and_bound_memory():
    from autolabel.bev import stream_keyframe_features

    rng = np.random.default_rng(11)
    g = BevGrid()
    sweeps = []
    for k in range(30):  # 3 s at 10 Hz
        pts = np.column_stack(
            [rng.uniform(-35, 35, (2000, 2)), rng.normal(0, 0.2, 2000), rng.uniform(0, 255, 2000)]
        )
        sweeps.append(
            (k * 100_000_000, Pose.from_xy_yaw(1.0 * k, 0.0, 0.01 * k), pts.astype(np.float32))
        )
    keys = [(t, p) for t, p, _ in sweeps[::5]]  # 2 Hz
    cfg = BevConfig(window_s=1.0)  # shorter than the log: sweeps leave the buffer on the way
    full = SweepWindow(window_s=cfg.window_s)
    for t, p, pts in sweeps:
        full.push(t, p, pts)
    got = {i: bev for i, _, _, bev in stream_keyframe_features(iter(sweeps), keys, g, cfg)}
    assert sorted(got) == list(range(len(keys)))
    for i, (t, p) in enumerate(keys):
        assert np.allclose(got[i], full.features_at(t, p, g), atol=1e-5)
    # keyframes found on the way: every 5th sweep, the same features
    found = list(stream_keyframe_features(iter(sweeps), None, g, cfg, keyframe_every=5))
    assert [t for _, t, _, _ in found] == [t for t, _ in keys]
    assert all(np.array_equal(bev, got[i]) for i, _, _, bev in found)


def _ground(rng, n=20000):
    xy = rng.uniform([-28.0, -14.0], [28.0, 14.0], (n, 2))
    return np.column_stack([xy, rng.normal(0, 0.01, n), np.full(n, 10.0)])


def _box(x0, x1, y0, y1, top, n, rng):
    """Points on a box's faces and top, standing on the road (z from 0 to top)."""
    return np.column_stack(
        [rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), rng.uniform(0.0, top, n), np.full(n, 40.0)]
    )


def test_moving_objects_are_dropped_and_static_ones_kept():
    """A car drives 1.5 m per sweep along y = -3 through a window of 21 sweeps; a pole and a
    parked car stand still. With drop_moving the car's trail is gone (the ground it covered
    is still observed, from the sweeps before and after it passed), the static objects and
    a curb step keep their heights; without it the trail stands 1.6 m tall."""
    rng = np.random.default_rng(2)
    g = BevGrid()
    win = SweepWindow(window_s=1.0)
    for k in range(21):
        x = -15.0 + 1.5 * k  # the moving car's rear
        parts = [
            _ground(rng),
            _box(x, x + 4.6, -4.0, -2.0, 1.6, 400, rng),  # moving car
            _box(5.0, 5.3, 6.0, 6.3, 3.0, 60, rng),  # pole
            _box(-10.0, -5.4, 8.0, 9.9, 1.6, 400, rng),  # parked car
            np.column_stack(  # sidewalk beyond a curb at y = 11
                [
                    rng.uniform(-28, 28, 800),
                    rng.uniform(11, 14, 800),
                    np.full(800, 0.15),
                    np.full(800, 20.0),
                ]
            ),
        ]
        win.push(k * 100_000_000, Pose.identity(), np.concatenate(parts).astype(np.float32))
    t, key = 1_000_000_000, Pose.identity()
    kept = win.features_at(t, key, g, BevConfig(window_s=1.0, drop_moving=False))
    dropped = win.features_at(t, key, g, BevConfig(window_s=1.0, drop_moving=True))
    assert BevConfig().drop_moving  # docs/experiments/2026-12-20-moving-objects-dropped.md

    def region(feats, name, x0, x1, y0, y1):
        """The cells of the box x0-x1, y0-y1 (m): rows run along -x, columns along -y."""
        rows, cols, _ = g.cell_of(np.array([[x1, y1], [x0, y0]]))
        return feats[CH[name], rows[0] : rows[1] + 1, cols[0] : cols[1] + 1]

    hmax = "height_max"
    trail = (-5.0, 10.0, -3.8, -2.2)  # passed by the car, away from its ends
    assert np.median(region(kept, hmax, *trail)) * HEIGHT_SCALE_M > 1.0
    # at most a car's lowest 0.25 m where a sweep caught only that of it in a cell
    assert region(dropped, hmax, *trail).max() * HEIGHT_SCALE_M <= MOVING_LOW_M + 1e-3
    assert np.median(region(dropped, hmax, *trail)) * HEIGHT_SCALE_M < 0.05
    assert region(dropped, "observed", *trail).mean() > 0.9
    for static in [(5.05, 5.25, 6.05, 6.25), (-9.8, -5.6, 8.2, 9.7)]:
        assert np.array_equal(region(dropped, hmax, *static), region(kept, hmax, *static))
        assert np.median(region(dropped, hmax, *static)) * HEIGHT_SCALE_M > 1.0
    sidewalk = (-20.0, 20.0, 11.5, 13.5)
    assert np.array_equal(
        region(dropped, "height_min", *sidewalk), region(kept, "height_min", *sidewalk)
    )
    # away from moving things the two inputs are the same
    far = (-25.0, 25.0, 0.5, 5.0)
    for name in BEV_CHANNELS:
        assert np.array_equal(region(dropped, name, *far), region(kept, name, *far)), name


def test_a_street_climbing_away_from_a_flat_junction_reads_flat_and_its_cars_are_dropped():
    """A flat junction behind the ego, then the street climbs 8 % from x = 0, with a sidewalk
    beyond a curb at y = 9 and a car driving up the climb through the window. The road
    surface follows the grade change: the road reads within 0.15 m of 0 (a quadratic over
    the patch left 2.3 m at the far end, so the whole climb "stood" and no car was dropped),
    the curb stays a 0.15 m step, and the car's trail is gone with drop_moving."""
    rng = np.random.default_rng(3)
    g = BevGrid()

    def lift(x):
        return np.where(x > 0, 0.08 * x, 0.0)

    win = SweepWindow(window_s=1.0)
    for k in range(21):
        ground = _ground(rng)
        ground[:, 2] += lift(ground[:, 0]) + np.where(ground[:, 1] > 9.0, 0.15, 0.0)
        car = _box(2.0 + 1.2 * k, 6.6 + 1.2 * k, -4.0, -2.0, 1.6, 400, rng)
        car[:, 2] += lift(car[:, 0])
        win.push(k * 100_000_000, Pose.identity(), np.concatenate([ground, car]).astype(np.float32))
    feats = win.features_at(1_000_000_000, Pose.identity(), g, BevConfig(window_s=1.0))

    def region(name, x0, x1, y0, y1):
        """Heights (m) of the cells of the box x0-x1, y0-y1 (m)."""
        rows, cols, _ = g.cell_of(np.array([[x1, y1], [x0, y0]]))
        return feats[CH[name], rows[0] : rows[1] + 1, cols[0] : cols[1] + 1] * HEIGHT_SCALE_M

    road = region("height_min", -27.0, 27.0, -14.0, 8.0)  # the car's lane too
    assert np.abs(road[road != 0]).max() < 0.15
    walk, gutter = (
        region("height_min", -25.0, 25.0, 10.0, 12.0),
        region("height_min", -25.0, 25.0, 6.0, 8.0),
    )
    assert 0.12 < np.median(walk[walk != 0]) - np.median(gutter[gutter != 0]) < 0.18
    # the car is 1.6 m tall; the climb's ground reads ~0.05 m
    assert np.median(region("height_max", 8.0, 20.0, -3.8, -2.2)) < 0.2
