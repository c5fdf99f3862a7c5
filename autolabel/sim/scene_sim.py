"""Streaming scene simulation: ego poses along a drive and one LiDAR sweep per pose.

`simulate_scene` yields (Pose base_link -> map, LidarSweep in the sensor frame) at 10 Hz without
holding the scene, so an MCAP writer can stream it. Everything random comes from one seed.
Each sweep is cast from the pose at its timestamp (a motion-compensated sweep: no rolling
shutter across the 0.1 s revolution).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from autolabel.elements import Pose
from autolabel.scene import POINT_DTYPE, LidarSweep
from autolabel.sim.clutter import oriented_box, scatter_clutter
from autolabel.sim.drive import plan_drive
from autolabel.sim.intensity import IntensityModel
from autolabel.sim.lidar import LidarSpec
from autolabel.sim.raycast import PrismCache, cast_sweep
from autolabel.sim.surface_raster import SurfaceRaster
from autolabel.sim.traffic import Traffic, TrafficConfig, place_traffic
from autolabel.world import Obstacle, World

# The ego vehicle's own body (base_link frame, rear axle at x = 0): returns inside are dropped.
_EGO_BOX_M = (-1.0, 3.9, -1.0, 1.0)


@dataclass(frozen=True)
class SimConfig:
    """What a simulated scene contains besides the World."""

    intensity: IntensityModel = IntensityModel()
    clutter: bool = True  # buildings, trees, poles beside the road (when the World has none)
    # parked, queued and moving vehicles and pedestrians (autolabel.sim.traffic); None: none
    traffic: TrafficConfig | None = TrafficConfig()
    sweep_hz: float = 10.0
    # the ego drive on maps without a recorded trajectory (autolabel.sim.drive.plan_drive)
    speed_mps: tuple[float, float] = (5.0, 15.0)  # target speed range
    stop_prob: float = 0.0  # chance that the drive comes to rest once on the way


class SweepSimulator:
    """Casts sweeps of one `LidarSpec` in one `World` (holds the raster tile cache)."""

    def __init__(
        self,
        world: World,
        lidar: LidarSpec,
        *,
        intensity: IntensityModel | None = None,
        ground_range_m: float = 100.0,
    ) -> None:
        self.world = world
        self.ground_range_m = ground_range_m
        self.lidar = lidar
        self.intensity = intensity or IntensityModel()
        self.surface = SurfaceRaster(world.surface)
        self._dirs = lidar.ray_directions()  # [A, B, 3] sensor frame
        self._offsets = lidar.beam_offsets_m()
        self._extrinsic = lidar.extrinsic()
        self._prisms = PrismCache(self.world.ground_height, static=self.world.obstacles)

    def sweep(
        self, ego_pose: Pose, *, obstacles: Sequence[Obstacle] = (), rng: np.random.Generator
    ) -> LidarSweep:
        """One sweep from `ego_pose` (base_link -> map): points in the sensor frame."""
        sensor = ego_pose.compose(self._extrinsic)
        dirs_m = self._dirs @ sensor.rotation.T
        reach = self.lidar.max_range_m + 5.0
        prisms = self._prisms.near(obstacles, sensor.translation, reach)
        s = self.world.surface
        hits = cast_sweep(
            origin_m=sensor.translation,
            beam_offsets_m=self._offsets,
            dirs_m=dirs_m,
            surface=self.surface.window(sensor.translation[:2], self.ground_range_m),
            curb_height_m=s.curb_height_m,
            ground=self.world.ground_height,
            prisms=prisms,
            max_range_m=self.lidar.max_range_m,
            raised_material=s.raised_material,
            offroad_material=s.offroad_material,
            ground_range_m=self.ground_range_m,
        )
        a_idx, b_idx = np.nonzero(np.isfinite(hits.range_m))
        r = hits.range_m[a_idx, b_idx]
        inten, keep = self.intensity.sample(
            material=hits.material[a_idx, b_idx],
            paint=hits.paint[a_idx, b_idx],
            range_m=r,
            cos_incidence=hits.cos_incidence[a_idx, b_idx],
            rng=rng,
        )
        keep &= r >= self.lidar.min_range_m
        a_idx, b_idx, r, inten = a_idx[keep], b_idx[keep], r[keep], inten[keep]
        r = r + self.lidar.range_noise_m * rng.standard_normal(len(r))
        xyz = self._dirs[a_idx, b_idx] * r[:, None]
        xyz[:, 2] += self._offsets[b_idx]
        base = xyz @ self._extrinsic.rotation.T + self._extrinsic.translation
        x0, x1, y0, y1 = _EGO_BOX_M
        off_ego = ~((base[:, 0] > x0) & (base[:, 0] < x1) & (base[:, 1] > y0) & (base[:, 1] < y1))
        pts = np.empty(int(off_ego.sum()), POINT_DTYPE)
        pts["x"], pts["y"], pts["z"] = xyz[off_ego, 0], xyz[off_ego, 1], xyz[off_ego, 2]
        pts["intensity"] = inten[off_ego]
        pts["ring"] = b_idx[off_ego]
        return LidarSweep(timestamp_ns=ego_pose.timestamp_ns, points=pts)


def simulate_scene(
    world: World,
    *,
    seconds: float = 20.0,
    lidar: LidarSpec,
    seed: int = 0,
    config: SimConfig | None = None,
) -> Iterator[tuple[Pose, LidarSweep]]:
    """(ego Pose base_link -> map, LidarSweep in `lidar_top`) at `config.sweep_hz`.

    The lidar -> base_link calibration is `lidar.extrinsic()`. Deterministic for a given seed.
    """
    for pose, sweep, _obstacles in iter_scene(
        world, seconds=seconds, lidar=lidar, seed=seed, config=config
    ):
        yield pose, sweep


def iter_scene(
    world: World,
    *,
    seconds: float = 20.0,
    lidar: LidarSpec,
    seed: int = 0,
    config: SimConfig | None = None,
) -> Iterator[tuple[Pose, LidarSweep, tuple[Obstacle, ...]]]:
    """`simulate_scene` with the clutter and traffic obstacles of each sweep's time (beside the
    World's own), for sensors that look at the same scene (autolabel.sim.camera)."""
    cfg = config or SimConfig()
    rng = np.random.default_rng(seed)
    drive = plan_drive(
        world,
        seconds=seconds,
        rate_hz=cfg.sweep_hz,
        seed=int(rng.integers(2**31)),
        speed_mps=cfg.speed_mps,
        stop_prob=cfg.stop_prob,
    )
    # clutter only where the sensor can see it: a city-sized map would otherwise get thousands
    # of buildings that every sweep has to range-check
    path = shapely.LineString(
        [p.translation[:2] for p in drive.poses] + [drive.poses[-1].translation[:2] + 1e-3]
    )
    region = path.buffer(lidar.max_range_m)
    clutter_seed = int(rng.integers(2**31))
    static = scatter_clutter(world, seed=clutter_seed, region=region) if cfg.clutter else ()
    traffic_seed = int(rng.integers(2**31))
    bodies = [ego_body(p) for p in drive.poses]
    traffic = (
        place_traffic(
            world,
            ego_path=bodies,
            seconds=seconds,
            seed=traffic_seed,
            cfg=cfg.traffic,
            ego_poses=drive.poses,
        )
        if cfg.traffic is not None
        else Traffic()
    )
    static = static + traffic.static
    sim = SweepSimulator(world, lidar, intensity=cfg.intensity)
    t0 = drive.poses[0].timestamp_ns
    for pose, body in zip(drive.poses, bodies, strict=True):
        t_s = (pose.timestamp_ns - t0) * 1e-9
        moving = traffic.obstacles_at(t_s, ego=body.buffer(0.5))
        yield pose, sim.sweep(pose, obstacles=static + moving, rng=rng), static + moving


def ego_body(pose: Pose) -> shapely.Polygon:
    """The ego's footprint (_EGO_BOX_M) at `pose`, map frame."""
    x0, x1, y0, y1 = _EGO_BOX_M
    c, s = pose.rotation[0, 0], pose.rotation[1, 0]
    center = pose.apply(np.array([[(x0 + x1) / 2, (y0 + y1) / 2]]))[0]
    return oriented_box(center, float(np.arctan2(s, c)), x1 - x0, y1 - y0)
