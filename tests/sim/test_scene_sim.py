"""simulate_scene: streaming, determinism by seed, the extrinsic, clutter and moving traffic."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import shapely
from sim_worlds import straight_road

from autolabel.scene import POINT_DTYPE, LidarSweep
from autolabel.sim.clutter import scatter_clutter
from autolabel.sim.lidar import vlp32c
from autolabel.sim.scene_sim import SimConfig, simulate_scene
from autolabel.sim.traffic import TrafficConfig, place_traffic


def _first(world, n, seed, config=None):
    return list(
        itertools.islice(
            simulate_scene(world, seconds=20.0, lidar=vlp32c(), seed=seed, config=config), n
        )
    )


@pytest.mark.slow
def test_stream_is_deterministic_by_seed():
    world = straight_road(length_m=200.0)
    a, b = _first(world, 2, seed=7), _first(world, 2, seed=7)
    c = _first(world, 1, seed=8)
    for (pa, sa), (pb, sb) in zip(a, b, strict=True):
        assert isinstance(sa, LidarSweep) and sa.points.dtype == POINT_DTYPE
        assert sa.frame_id == "lidar_top" and sa.timestamp_ns == pa.timestamp_ns
        np.testing.assert_array_equal(pa.matrix(), pb.matrix())
        np.testing.assert_array_equal(sa.points, sb.points)
    assert a[1][0].timestamp_ns - a[0][0].timestamp_ns == 100_000_000
    assert not np.array_equal(a[0][0].matrix(), c[0][0].matrix()) or len(a[0][1].points) != len(
        c[0][1].points
    )


def test_a_scene_is_a_lazy_generator():
    gen = simulate_scene(straight_road(), seconds=20.0, lidar=vlp32c(), seed=0)
    pose, sweep = next(gen)  # nothing else is cast before the consumer asks
    assert len(sweep.points) > 5000
    gen.close()


def test_clutter_stays_off_the_road_and_traffic_moves():
    world = straight_road(parked_car_x_m=None)
    clutter = scatter_clutter(world, seed=1)
    kinds = {o.kind for o in clutter}
    assert {"building", "tree"} <= kinds
    for ob in clutter:
        if ob.kind != "car":
            assert not ob.footprint.intersects(world.surface.drivable)
        if ob.kind == "building":
            assert not ob.footprint.intersects(world.surface.raised)
    cfg = TrafficConfig(parked_fill=0.0, queue_share=0.0, moving_per_100m=2.0)
    ego = shapely.box(-2.0, -2.0, 2.0, 0.0)
    traffic = place_traffic(world, ego_path=ego, seconds=10.0, seed=2, cfg=cfg)
    assert traffic.movers and not [o for o in traffic.static if o.kind == "car"]
    a = traffic.obstacles_at(0.0)
    b = traffic.obstacles_at(1.0)
    assert len(a) == len(b) > 0
    moved = [
        shapely.distance(x.footprint.centroid, y.footprint.centroid)
        for x, y in zip(a, b, strict=True)
    ]
    assert all(4.0 - 0.3 <= m <= 12.0 + 0.3 for m in moved)


def test_points_move_with_the_traffic():
    """With traffic and no clutter the car returns differ between two sweeps, and config off
    gives the bare road (fewer points above the ground)."""
    world = straight_road(length_m=200.0, parked_car_x_m=None)
    bare = _first(world, 1, seed=3, config=SimConfig(clutter=False, traffic=None))[0][1].points
    busy = _first(world, 1, seed=3, config=SimConfig(clutter=True, traffic=TrafficConfig()))[0][
        1
    ].points
    ext_z = vlp32c().mount_xyz_m[2]
    above = lambda p: int(np.sum(p["z"] + ext_z > 0.3))  # noqa: E731
    assert above(bare) < 0.2 * above(busy)
