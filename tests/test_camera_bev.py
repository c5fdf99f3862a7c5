"""Camera BEV: projection geometry (hand-computed pixels), remap tables, and the BEV of a
simulated straight road showing its dividers where the GT puts them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autolabel.bev import SweepWindow, road_ground
from autolabel.camera_bev import (
    CAMERA_BEV_CHANNELS,
    CameraBevConfig,
    CameraBevProjector,
    ImageWindow,
    project_ego_points,
    relative_pose,
    stream_camera_features,
)
from autolabel.elements import Pose
from autolabel.grid import BevGrid
from autolabel.io import SceneLogReader
from autolabel.scene import CameraImage
from autolabel.sim.camera import CameraSpec, nuscenes_rig
from tests.helpers.scenes import write_straight_road_log

# f = 400 px, 480 x 270, principal point (240, 135), 1.5 m up, 1.7 m ahead of the rear axle.
FRONT = CameraSpec("CAM_F", 480, 270, 400.0, 400.0, 240.0, 135.0, mount_xyz_m=(1.7, 0.0, 1.5))
LEFT = CameraSpec(
    "CAM_L", 480, 270, 400.0, 400.0, 240.0, 135.0, mount_xyz_m=(1.7, 0.0, 1.5), yaw_rad=np.pi / 2
)


def test_a_known_ground_point_lands_on_the_hand_computed_pixel():
    # (11.7, 1.0, 0) in base_link: 10 m ahead of the front camera, 1 m left, 1.5 m below:
    # optical (-1, 1.5, 10) -> u = 240 + 400 * -1 / 10 = 200, v = 135 + 400 * 1.5 / 10 = 195.
    uv, depth = project_ego_points(np.array([[11.7, 1.0, 0.0]]), FRONT.calibration())
    np.testing.assert_allclose(uv, [[200.0, 195.0]], atol=1e-9)
    np.testing.assert_allclose(depth, [10.0], atol=1e-12)
    # the left camera looks along +y: (2.7, 10, 0) is 10 m ahead of it and 1 m to its right
    # (+x is its right): optical (1, 1.5, 10) -> (280, 195)
    uv, depth = project_ego_points(np.array([[2.7, 10.0, 0.0]]), LEFT.calibration())
    np.testing.assert_allclose(uv, [[280.0, 195.0]], atol=1e-9)
    # behind the camera: no pixel
    uv, depth = project_ego_points(np.array([[-5.0, 0.0, 0.0]]), FRONT.calibration())
    assert depth[0] < 0 and np.isnan(uv).all()


def test_tables_put_cells_where_projection_does_and_weights_fall_with_distance():
    grid = BevGrid()
    proj = CameraBevProjector(grid, {"CAM_F": FRONT.calibration()})
    map_x, map_y, weight = proj.tables("CAM_F")
    # the cell holding (11.7, 1.0): its centre projects to (map_x, map_y) of that cell
    rows, cols, _ = grid.cell_of(np.array([[11.7, 1.0]]))
    r, c = int(rows[0]), int(cols[0])
    centre = grid.to_m(np.array([[c + 0.5, r + 0.5]]))
    uv, _ = project_ego_points(np.column_stack([centre, [0.0]]), FRONT.calibration())
    np.testing.assert_allclose([map_x[r, c], map_y[r, c]], uv[0], atol=1e-3)
    assert abs(map_x[r, c] - 200) < 7 and abs(map_y[r, c] - 195) < 10
    # behind the camera and outside the image: weight 0; farther ahead: lower weight
    assert weight[grid.cell_of(np.array([[-10.0, 0.0]]))[0][0], 50] == 0
    near, far = (grid.cell_of(np.array([[x, 0.0]]))[0][0] for x in (8.0, 28.0))
    assert weight[near, 50] > 2 * weight[far, 50] > 0
    # the ego 0.9 m (3 cells) further ahead at the image's time: a cell 3 rows further
    # forward lands where this one did
    moved = proj.tables("CAM_F", rel=Pose.from_xy_yaw(-0.9, 0.0, 0.0))
    np.testing.assert_allclose(moved[0][r - 3, c], map_x[r, c], atol=1e-3)
    np.testing.assert_allclose(moved[1][r - 3, c], map_y[r, c], atol=1e-3)
    with pytest.raises(ValueError, match="unknown camera"):
        proj.tables("CAM_X")


def test_relative_pose_and_plane():
    a = Pose.from_xy_yaw(100.0, 5.0, 0.3, timestamp_ns=1)
    assert relative_pose(a, Pose.from_xy_yaw(100.0, 5.0, 0.3, timestamp_ns=2)) is None
    b = Pose.from_xy_yaw(101.0, 5.0, 0.3)
    rel = relative_pose(a, b)
    p = np.array([[3.0, 1.0, 0.0]])
    np.testing.assert_allclose(rel.apply(p), b.inverse().apply(a.apply(p)), atol=1e-9)


@pytest.fixture(scope="module")
def road_log(tmp_path_factory):
    """2 s along the straight road at 10 m/s, the 6-camera rig at 320 x 180, 2 Hz."""
    path = tmp_path_factory.mktemp("cam") / "road.mcap"
    return write_straight_road_log(path, seconds=2.0, cameras=nuscenes_rig(320, 180))


def _keyframe_features(path, t_ns, *, plane=None, grid=None):
    grid = grid or BevGrid()
    with SceneLogReader(path) as r:
        proj = CameraBevProjector(grid, r.cameras)
        kf = [(t_ns, r.pose_at(t_ns))]
        planes = None if plane is None else [plane]
        [(i, t, pose, feats)] = stream_camera_features(
            r.iter_images(), kf, r.pose_at, proj, planes=planes
        )
    assert (i, t) == (0, t_ns)
    return grid, feats


def test_camera_bev_shows_the_dividers_where_the_gt_puts_them(road_log):
    # keyframe at 1 s: ego at map (10, 0), heading +x; GT dividers at y = +-1.75 (the ego's
    # too), curbs at +-5.25, sidewalks beyond; the crossing (map x 40-44) is outside the patch
    grid, feats = _keyframe_features(road_log, 1_000_000_000)
    assert feats.shape == (len(CAMERA_BEV_CHANNELS), *grid.shape) and feats.dtype == np.float32
    grey, observed = feats[0], feats[4]
    div_cols = np.floor(grid.to_px(np.array([[0.0, 1.75], [0.0, -1.75]]))[:, 0]).astype(int)
    xs = grid.to_m(np.column_stack([np.zeros(grid.rows), np.arange(grid.rows) + 0.5]))[:, 0]
    rows = np.flatnonzero((np.abs(xs) > 6) & (np.abs(xs) < 22))  # seen well by the rig
    assert (observed[rows][:, div_cols] > 0.5).all()
    hits = 0
    for r in rows:
        for c in div_cols:
            band = grey[r, c - 4 : c + 5]  # +-1.2 m around the divider, all asphalt otherwise
            hits += abs(int(np.argmax(band)) - 4) <= 1
    # the brightest cell of (almost) every row lies within 1 px of the GT divider line
    assert hits >= 0.95 * 2 * len(rows)
    # dark asphalt elsewhere: cells > 0.6 m from a divider and > 0.6 m inside the curbs
    ys = grid.to_m(np.column_stack([np.arange(grid.cols) + 0.5, np.zeros(grid.cols)]))[:, 1]
    asphalt = (np.abs(np.abs(ys) - 1.75) > 0.6) & (np.abs(ys) < 4.65)
    paint_vals = grey[rows][:, div_cols]
    asphalt_vals = grey[rows][:, asphalt]
    assert np.percentile(asphalt_vals, 95) < np.median(paint_vals)
    assert np.median(paint_vals) > np.median(asphalt_vals) + 0.08
    # white paint is not yellow
    assert feats[2][rows][:, div_cols].max() < 0.05


def test_the_lidar_road_surface_is_used_and_flat_here(road_log):
    grid = BevGrid()
    with SceneLogReader(road_log) as r:
        window = SweepWindow(window_s=1.0)
        for s in r.iter_sweeps():
            window.push(s.timestamp_ns, r.pose_at(s.timestamp_ns), s.points)
        t = 1_000_000_000
        ground = road_ground(window.points_at(t, r.pose_at(t)), grid)
    assert ground.shape == grid.shape and np.abs(ground).max() < 0.03
    _, flat = _keyframe_features(road_log, t)
    _, fitted = _keyframe_features(road_log, t, plane=ground)
    assert np.abs(fitted - flat).mean() < 0.01
    # plane coefficients and the same plane as heights per cell agree
    cells = grid.to_m(
        np.stack(np.meshgrid(np.arange(grid.cols) + 0.5, np.arange(grid.rows) + 0.5), -1).reshape(
            -1, 2
        )
    )
    plane = np.array([0.1, 0.002, -0.003])
    heights = (plane[0] + cells @ plane[1:]).reshape(grid.shape)
    _, by_coef = _keyframe_features(road_log, t, plane=plane)
    _, per_cell = _keyframe_features(road_log, t, plane=heights)
    np.testing.assert_allclose(per_cell, by_coef, atol=1e-5)
    with pytest.raises(ValueError, match="ground must be plane coefficients"):
        _keyframe_features(road_log, t, plane=np.zeros(4))
    # a ground 0.5 m too high moves the ground points: the features change
    _, wrong = _keyframe_features(road_log, t, plane=np.array([0.5, 0.0, 0.0]))
    assert np.abs(wrong - flat).mean() > 0.01


def test_window_bounds_and_bad_input():
    cal = FRONT.calibration()
    proj = CameraBevProjector(BevGrid(), {"CAM_F": cal}, CameraBevConfig(window_s=0.5))
    win = ImageWindow(proj)
    px = np.full((270, 480, 3), 60, np.uint8)
    for k in range(5):
        win.push(CameraImage(k * 500_000_000, "CAM_F", b"", pixels=px), Pose.identity())
    win.evict_before(2_000_000_000)
    assert [t for t, *_ in win._buf] == [1_500_000_000, 2_000_000_000]  # noqa: SLF001
    with pytest.raises(ValueError, match="out of order"):
        win.push(CameraImage(0, "CAM_F", b"", pixels=px), Pose.identity())
    with pytest.raises(ValueError, match="not decoded"):
        win.push(CameraImage(3_000_000_000, "CAM_F", b""), Pose.identity())
    with pytest.raises(ValueError, match="unknown camera"):
        win.push(CameraImage(3_000_000_000, "CAM_B", b"", pixels=px), Pose.identity())
    with pytest.raises(ValueError, match="does not match its calibration"):
        proj.accumulate(proj.new_sums(), px[:100], "CAM_F")
    with pytest.raises(ValueError, match="no cameras"):
        CameraBevProjector(BevGrid(), {})
    skewed = dataclasses.replace(cal, K=np.array([[400.0, 0, 240], [3.0, 400, 135], [0, 0, 1]]))
    with pytest.raises(ValueError, match="K must be a pinhole"):
        CameraBevProjector(BevGrid(), {"CAM_F": skewed})
    # a uniform image: every seen cell gets the same grey, unseen ones 0
    sums = proj.new_sums()
    proj.accumulate(sums, px, "CAM_F")
    f = proj.features(sums)
    seen = f[4] > 0
    assert seen.any() and not seen.all()
    np.testing.assert_allclose(f[0][seen], f[0][seen].mean(), atol=1e-5)
    assert (f[:, ~seen] == 0).all()


def test_an_obstacle_hides_the_ground_behind_it_from_the_camera_not_before_it():
    grid = BevGrid()
    proj = CameraBevProjector(grid, {"CAM_F": FRONT.calibration()})
    top = np.zeros(grid.shape)
    rows, cols, _ = grid.cell_of(np.array([[10.0, -1.0], [11.0, 1.0]]))
    car = (slice(int(rows.min()), int(rows.max()) + 1), slice(int(cols.min()), int(cols.max()) + 1))
    top[car] = 1.5  # a car 10-11 m ahead, 1.5 m tall, as tall as the camera
    curb = np.zeros(grid.shape)
    curb[car] = 0.15  # lower than min_obstacle_m: hides nothing

    def hidden(xy, obstacles, name="CAM_F", rel=None):
        r, c, _ = grid.cell_of(np.asarray(xy, float))
        cells = r.astype(np.int64) * grid.shape[1] + c
        return proj.occluded(name, cells, obstacles, rel).tolist()

    # before it, on it, in its shadow (the ray from 1.5 m reaches 1.5 m only at the camera, so
    # everything straight behind is hidden), beside it
    assert hidden([[6.0, 0.0], [10.5, 0.0], [14.0, 0.0], [25.0, 0.0], [14.0, 6.0]], top) == [
        False,
        True,
        True,
        True,
        False,
    ]
    assert hidden([[6.0, 0.0], [10.5, 0.0], [14.0, 0.0]], curb) == [False, False, False]
    # from an image taken 12 m later (rel maps keyframe -> image-time frame) the camera is at
    # 13.7 m, past the car: the ground at 20 m is open again, at 14 m from the keyframe not
    later = Pose(np.eye(3), np.array([-12.0, 0.0, 0.0]))
    assert hidden([[20.0, 0.0]], top, rel=later) == [False]
    assert hidden([[20.0, 0.0]], top) == [True]
    with pytest.raises(ValueError, match="obstacles must be"):
        proj.occluded("CAM_F", np.array([0]), np.zeros((3, 3)))


def test_occlusion_drops_the_hidden_samples_and_needs_fused_input():
    from autolabel.model_input import lidar_obstacles, stream_keyframe_inputs

    grid = BevGrid()
    proj = CameraBevProjector(grid, {"CAM_F": FRONT.calibration()})
    img = np.full((270, 480, 3), 120, np.uint8)
    top = np.zeros(grid.shape)
    rows, cols, _ = grid.cell_of(np.array([[10.0, -1.0], [11.0, 1.0]]))
    top[int(rows.min()) : int(rows.max()) + 1, int(cols.min()) : int(cols.max()) + 1] = 1.5
    open_, occ = proj.new_sums(), proj.new_sums()
    proj.accumulate(open_, img, "CAM_F")
    proj.accumulate(occ, img, "CAM_F", obstacles=top)
    seen_open, seen_occ = open_[0] > 0, occ[0] > 0
    assert (seen_occ <= seen_open).all() and 0 < (seen_open & ~seen_occ).sum() < seen_open.sum()
    # a LiDAR BEV's obstacles: height_max in metres where observed
    x = np.zeros((8, *grid.shape), np.float32)
    x[4, 0, 0], x[7, 0, 0], x[4, 0, 1] = 3.0, 1.0, 3.0  # (0, 1) not observed
    obst = lidar_obstacles(x)
    assert obst[0, 0] == pytest.approx(1.5) and obst[0, 1] == 0.0
    with pytest.raises(ValueError, match="occlusion needs the LiDAR of fused input"):
        next(
            stream_keyframe_inputs(
                "camera",
                [],
                grid=grid,
                images=[],
                pose_at=lambda t: None,
                projector=proj,
                occlusion=True,
            )
        )


def test_supersampling_averages_the_samples_of_a_cell():
    grid = BevGrid()
    cam = {"CAM_F": FRONT.calibration()}
    one = CameraBevProjector(grid, cam, CameraBevConfig(exposure_target=0))
    four = CameraBevProjector(grid, cam, CameraBevConfig(exposure_target=0, supersample=2))
    assert four.tables("CAM_F")[0].shape == (2 * grid.shape[0], 2 * grid.shape[1])
    # an image white left of u = 250, black right of it: cells straddling the edge get the
    # share of each that their samples see, the others the same as one sample per cell
    img = np.zeros((270, 480, 3), np.uint8)
    img[:, :250] = 255  # the edge: the ground line y = -x / 40, across cells
    plane = np.array([0.0, 0.0, 0.0])
    top = np.zeros(grid.shape)
    feats = {}
    for name, proj in (("one", one), ("four", four)):
        sums = proj.new_sums()
        proj.accumulate(sums, img, "CAM_F", plane=plane, obstacles=top)
        feats[name] = proj.features(sums)
    seen = (feats["one"][4] > 0) & (feats["four"][4] > 0)
    a, b = feats["one"][0][seen], feats["four"][0][seen]
    assert np.mean(np.abs(a - b) < 1e-3) > 0.9  # away from the edge: the same
    # at the edge: more cells partly white (their samples fall on both sides)
    assert ((b > 0.05) & (b < 0.95)).sum() > ((a > 0.05) & (a < 0.95)).sum() > 0
    with pytest.raises(ValueError, match="supersample must be >= 1"):
        CameraBevConfig(supersample=0)
