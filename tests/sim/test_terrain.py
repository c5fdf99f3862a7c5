"""Off-road terrain (autolabel/sim/terrain.py): the road keeps its ground, the rest does not."""

from __future__ import annotations

import numpy as np
import pytest

from autolabel.bev import points_xyzi
from autolabel.sim.lidar import build_lidar
from autolabel.sim.scene_sim import SimConfig, simulate_scene
from autolabel.sim.terrain import TerrainConfig, with_terrain
from tests.sim.sim_worlds import straight_road

CFG = TerrainConfig(shoulder_m=(2.0, 2.0), slope=(0.2, 0.3), bump_m=(0.0, 0.0))


def _points(x, y):
    return np.stack([np.full_like(y, x), y], axis=1)


def test_the_road_and_its_shoulder_keep_the_ground_and_beyond_it_climbs():
    world = straight_road()  # road y in [-3.5, 3.5], flat ground
    hilly = with_terrain(world, seed=1, cfg=CFG)
    y = np.linspace(-5.0, 5.0, 41)  # the road and 1.5 m either side: within the 2 m shoulder
    np.testing.assert_allclose(hilly.ground_height(_points(10.0, y)), 0.0, atol=1e-9)
    far = hilly.ground_height(_points(10.0, np.array([-11.5, 11.5])))  # 8 m past the road
    # 6 m past the shoulder at a slope of 0.2-0.3 (the 1 m raster costs < 1 m of distance)
    assert np.all(far > 0.2 * 5) and np.all(far < 0.3 * 7)
    very_far = hilly.ground_height(_points(10.0, np.array([-40.0, 40.0])))
    np.testing.assert_allclose(very_far, CFG.max_rise_m)
    assert hilly.gt is world.gt and hilly.surface is world.surface


def test_terrain_is_seeded_bounded_and_adds_to_the_world_ground():
    world = straight_road()
    xy = np.random.default_rng(0).uniform([-150, -60], [150, 60], (2000, 2))
    a = with_terrain(world, seed=4).ground_height(xy)
    np.testing.assert_array_equal(a, with_terrain(world, seed=4).ground_height(xy))
    assert not np.allclose(a, with_terrain(world, seed=5).ground_height(xy))
    assert np.abs(a).max() <= TerrainConfig().max_rise_m + TerrainConfig().bump_m[1] + 1e-9
    tilted = world.__class__(**{**world.__dict__, "ground_height": lambda p: 0.01 * p[:, 0]})
    b = with_terrain(tilted, seed=4).ground_height(xy)
    np.testing.assert_allclose(b - a, 0.01 * xy[:, 0], atol=1e-9)


def test_bad_terrain_config_is_refused():
    with pytest.raises(ValueError, match="slope"):
        TerrainConfig(slope=(0.3, 0.1))
    with pytest.raises(ValueError, match="resolution_m"):
        TerrainConfig(resolution_m=0.0)


def test_lidar_returns_off_the_road_lie_on_the_terrain():
    world = with_terrain(straight_road(parked_car_x_m=None), seed=2, cfg=CFG)
    lidar = build_lidar("vlp32")
    ext = lidar.extrinsic()
    # nothing standing beside the road (clutter, road users): every return out there is ground
    quiet = SimConfig(clutter=False, traffic=None)
    pose, sweep = next(iter(simulate_scene(world, seconds=0.1, lidar=lidar, seed=0, config=quiet)))
    pts = points_xyzi(sweep.points)[:, :3].astype(np.float64)
    xyz = pose.apply(ext.apply(pts))
    far = np.abs(xyz[:, 1]) > 8.0  # past the 2 m shoulder beyond the road: on the slope
    assert far.sum() > 100
    ground = world.ground_height(xyz[far, :2])
    # the embankment is there: 2.5 m or more up a slope of 0.2 or steeper (flat ground: 0) ...
    assert np.median(ground) > 0.5
    # ... and the returns lie on it
    on_terrain = np.abs(xyz[far, 2] - ground) < 0.05
    assert on_terrain.mean() > 0.95
    assert np.mean(np.abs(xyz[far, 2]) < 0.05) < 0.1  # hardly any at the flat ground's z = 0


def test_a_recorded_world_keeps_its_own_ground():
    from dataclasses import replace

    from autolabel.elements import Pose

    world = straight_road()
    poses = tuple(Pose(np.eye(3), np.array([x, 0.0, 0.0]), int(x * 1e9)) for x in (0.0, 1.0))
    recorded = replace(world, trajectory=poses)
    assert with_terrain(recorded, seed=1) is recorded


def test_road_relief_moves_the_road_too_smoothly_and_the_roadside_with_it():
    world = straight_road()
    relief = TerrainConfig(road_relief_m=(0.3, 0.3), road_relief_wavelength_m=(30.0, 30.0))
    plain, bumpy = with_terrain(world, seed=3), with_terrain(world, seed=3, cfg=relief)
    # no relief asked for: the terrain is what it was, name included
    assert plain.name == f"{world.name}+terrain3" and bumpy.name.endswith("+relief")
    x = np.linspace(-100.0, 100.0, 401)
    on_road = bumpy.ground_height(np.stack([x, np.zeros_like(x)], 1))
    np.testing.assert_allclose(plain.ground_height(np.stack([x, np.zeros_like(x)], 1)), 0.0)
    assert 0.1 < np.ptp(on_road) <= 2 * 0.3 + 1e-9  # the road crests and sags within the cap
    assert np.abs(np.diff(on_road)).max() < 0.05  # smooth: < 5 cm per 0.5 m step (no steps)
    # the relief is one field under road and roadside: across the road edge (y = 3.5) the
    # ground moves by what it moves along the road, no step of its own
    edge = np.stack([x, np.full_like(x, 3.4)], 1), np.stack([x, np.full_like(x, 3.6)], 1)
    step = [bumpy.ground_height(p) - plain.ground_height(p) for p in edge]
    assert np.abs(step[1] - step[0]).max() < 0.02
    with pytest.raises(ValueError, match="road_relief"):
        TerrainConfig(road_relief_m=(-0.1, 0.2))
