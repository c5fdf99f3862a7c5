"""Ego drives: lane following with turns, speed and heading limits, recorded trajectories."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import box
from sim_worlds import straight_road

from autolabel.elements import MapElement, Pose, VectorMap
from autolabel.grid import PED_CROSSING
from autolabel.sim.drive import follow_trajectory, plan_drive
from autolabel.world import Surface, World


def _l_junction() -> World:
    """Lane 0 east along y = 0 to x = 100, a 90 degree left turn (radius 10 m), lane 2 north;
    lane 1 goes straight on east. Lane 0 may continue into the turn or straight on."""
    arc = np.radians(np.linspace(-90, 0, 20))
    turn = np.stack([100 + 10 * np.cos(arc), 10 + 10 * np.sin(arc)], 1)
    lanes = (
        np.array([[-100.0, 0.0], [100.0, 0.0]]),
        np.array([[100.0, 0.0], [300.0, 0.0]]),
        turn,
        np.array([[110.0, 10.0], [110.0, 300.0]]),
    )
    surface = Surface(
        drivable=box(-110, -10, 320, 10).union(box(100, -10, 120, 320)), raised=box(0, 0, 0, 0)
    )
    return World(
        name="junction",
        gt=straight_road().gt,
        surface=surface,
        lanes=lanes,
        successors={0: (1, 2), 2: (3,)},
    )


def _speeds(drive) -> np.ndarray:
    xy = np.array([p.translation[:2] for p in drive.poses])
    return np.hypot(*np.diff(xy, axis=0).T) * drive.rate_hz


def test_lane_following_timing_speed_and_keyframes():
    drive = plan_drive(straight_road(), seconds=20.0, seed=5)
    assert len(drive.poses) == 201
    ts = np.array([p.timestamp_ns for p in drive.poses])
    assert all(isinstance(p.timestamp_ns, int) for p in drive.poses)
    assert np.all(np.diff(ts) == 100_000_000)
    assert drive.keyframes == tuple(range(0, 201, 5))
    v = _speeds(drive)
    assert v.min() >= 5.0 and v.max() <= 15.0 + 1e-6
    # on a lane: the eastbound lane y = -1.75 heads +x, the westbound one -x
    y = np.array([p.translation[1] for p in drive.poses])
    yaw = np.array([p.yaw_rad for p in drive.poses])
    assert np.allclose(np.abs(y), 1.75, atol=1e-6)
    assert np.allclose(np.cos(yaw), np.where(y < 0, 1.0, -1.0), atol=1e-6)


def test_turns_at_the_junction_are_smooth_and_slow():
    world = _l_junction()
    turned = 0
    for seed in range(12):
        drive = plan_drive(world, seconds=25.0, seed=seed, start_ns=0)
        yaw = np.unwrap([p.yaw_rad for p in drive.poses])
        rate = np.abs(np.diff(yaw)) * drive.rate_hz
        v = _speeds(drive)
        assert rate.max() < 1.0  # rad/s: no heading jumps at lane joints
        # lateral acceleration v * yaw rate stays near the comfort limit
        assert np.max(v * rate[: len(v)]) < 3.5
        if yaw[-1] - yaw[0] > np.radians(80):
            turned += 1
            assert v.min() < 8.0
    assert 0 < turned < 12  # both branches get taken


def test_follows_a_recorded_trajectory_interpolated():
    traj = tuple(
        Pose.from_xy_yaw(2.0 * k, 0.0, 0.05 * k, z=1.0, timestamp_ns=1_000 + 250_000_000 * k)
        for k in range(100)
    )
    world = World(
        name="rec", gt=straight_road().gt, surface=straight_road().surface, trajectory=traj
    )
    drive = plan_drive(world, seconds=3.0)
    assert len(drive.poses) == 31
    assert drive.poses[0].timestamp_ns == 1_000
    p = drive.poses[5]  # t = 0.5 s is recorded pose 2
    np.testing.assert_allclose(p.translation, [4.0, 0.0, 1.0], atol=1e-9)
    q = drive.poses[1]  # t = 0.1 s: 40 % of the way to pose 1
    np.testing.assert_allclose(q.translation[:2], [0.8, 0.0], atol=1e-9)
    assert q.yaw_rad == pytest.approx(0.02, abs=1e-9)
    with_ground = World(
        name="rec",
        gt=world.gt,
        surface=world.surface,
        trajectory=traj,
        ground_height=lambda xy: np.full(len(xy), 0.25),
    )
    assert plan_drive(with_ground, seconds=1.0).poses[3].translation[2] == pytest.approx(0.25)
    with pytest.raises(ValueError, match="outside the trajectory"):
        follow_trajectory(traj, seconds=1.0, rate_hz=10.0, start_ns=0)


def test_bad_drives_are_named():
    empty = World(name="empty", gt=straight_road().gt, surface=straight_road().surface)
    with pytest.raises(ValueError, match="no lanes and no trajectory"):
        plan_drive(empty)
    with pytest.raises(ValueError, match="whole multiple"):
        plan_drive(straight_road(), rate_hz=10.0, keyframe_hz=3.0)


def test_the_car_pitches_and_rolls_with_the_ground_under_it():
    import dataclasses

    # a plane rising 5 % to the north-east-ish: z = 0.03 x + 0.04 y
    slope = np.array([0.03, 0.04])
    world = dataclasses.replace(
        _l_junction(), ground_height=lambda xy: np.asarray(xy, float).reshape(-1, 2) @ slope
    )
    drive = plan_drive(world, seconds=12.0, seed=1)
    normal = np.array([-0.03, -0.04, 1.0]) / np.linalg.norm([-0.03, -0.04, 1.0])
    for p in drive.poses:
        r = p.rotation
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
        assert np.linalg.det(r) > 0
        np.testing.assert_allclose(r[:, 2], normal, atol=1e-6)  # body z = the ground normal
        # the ground 15 m ahead and 5 m to the left is on the body's z = 0 plane
        for ahead, side in ((15.0, 0.0), (0.0, 5.0), (15.0, -5.0)):
            q = p.translation + r @ np.array([ahead, side, 0.0])
            assert abs(q[2] - q[:2] @ slope) < 1e-6
    # any heading: pitch and roll swap roles as the car turns, the body stays on the plane
    from autolabel.sim.drive import body_rotations

    yaws = np.radians([0.0, 37.0, 90.0, 200.0])
    for yaw, r in zip(yaws, body_rotations(world, np.zeros((4, 2)), yaws), strict=True):
        np.testing.assert_allclose(r[:, 2], normal, atol=1e-6)
        assert abs(np.arctan2(r[1, 0], r[0, 0]) - np.arctan2(np.sin(yaw), np.cos(yaw))) < 1e-9
    # on flat ground: yaw only, as before
    flat = plan_drive(_l_junction(), seconds=2.0, seed=1)
    assert all(p.rotation[2, 2] == 1.0 and p.rotation[0, 2] == 0.0 for p in flat.poses)


def test_a_drive_can_stop_wait_and_pull_away():
    world = straight_road()
    base = plan_drive(world, seconds=20.0, seed=3, speed_mps=(4.0, 8.0))
    # the option costs nothing when unused: the same seed gives the same drive as before
    same = plan_drive(world, seconds=20.0, seed=3, speed_mps=(4.0, 8.0), stop_prob=0.0)
    assert all(
        np.array_equal(a.translation, b.translation)
        for a, b in zip(base.poses, same.poses, strict=True)
    )
    stopped = plan_drive(
        world, seconds=20.0, seed=3, speed_mps=(4.0, 8.0), stop_prob=1.0, stop_s=(4.0, 4.0)
    )
    v = _speeds(stopped)
    rest = v < 1e-6
    assert 35 <= rest.sum() <= 45  # ~4 s at rest in 10 Hz steps
    runs = np.flatnonzero(np.diff(np.concatenate([[0], rest.astype(int), [0]])))
    assert len(runs) == 2  # one stop, and it is not at either end
    first, last = runs[0], runs[1] - 1
    assert first > 0 and last < len(v) - 1
    assert v[: first - 10].min() > 0.5 and v[last + 10 :].min() > 0.5  # it moves before and after
    # it brakes and pulls away, no jump to rest: speed changes by at most what the braking limit
    # gives over one 0.25 m path step (speed is constant along a step: sqrt(2 * 2.5 * 0.25) / 2)
    assert np.abs(np.diff(v)).max() < 0.6
    assert _speeds(base).min() >= 4.0 - 1e-6


def test_bad_drive_options_are_named():
    with pytest.raises(ValueError, match="speed_mps"):
        plan_drive(straight_road(), speed_mps=(0.0, 5.0))
    with pytest.raises(ValueError, match="stop_prob"):
        plan_drive(straight_road(), stop_prob=1.5)
    with pytest.raises(ValueError, match="stop_s"):
        plan_drive(straight_road(), stop_prob=1.0, stop_s=(5.0, 2.0))


def test_a_stop_comes_short_of_the_first_crossing_on_the_way():
    base = straight_road()
    xs = np.arange(-150.0, 200.0, 40.0)  # a 3 m crossing every 40 m
    crossings = tuple(
        MapElement(PED_CROSSING, np.array([[x, -3.5], [x + 3, -3.5], [x + 3, 3.5], [x, 3.5]]))
        for x in xs
    )
    world = replace(base, gt=VectorMap(tuple(base.gt) + crossings))
    for seed in range(4):
        drive = plan_drive(
            world, seconds=20.0, seed=seed, speed_mps=(4.0, 8.0), stop_prob=1.0, stop_s=(4.0, 4.0)
        )
        v = _speeds(drive)
        rest = np.flatnonzero(v < 1e-6)
        assert 35 <= len(rest) <= 45
        pose = drive.poses[rest[0]]
        x_rest = pose.translation[0]
        if np.cos(pose.yaw_rad) > 0:  # along +x: the crossing's near edge is its low x
            ahead = xs[xs > x_rest].min() - x_rest
        else:
            ahead = x_rest - (xs + 3)[xs + 3 < x_rest].max()
        assert 3.5 <= ahead <= 4.5, (seed, x_rest)
    # without crossings it still stops (somewhere on its way), as before
    plain = plan_drive(base, seconds=20.0, seed=0, stop_prob=1.0, stop_s=(4.0, 4.0))
    assert (_speeds(plain) < 1e-6).sum() >= 35
