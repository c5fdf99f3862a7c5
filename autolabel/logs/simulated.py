"""One simulated drive through a World, streamed into a scene log (MCAP, Foxglove layout).

With `cameras`, the nuScenes-like 6-camera rig (autolabel.sim.camera) captures JPEG images at
`camera_hz` (at the sweep poses, 2 Hz = every 5th sweep) of the same scene, obstacles included.
The cameras draw from their own random stream, so the LiDAR part of a log is the same with and
without them.

The GT map of the log holds the World's elements that come within `gt_margin_m` of the drive,
whole (not cut): enough for every keyframe patch (60 x 30 m, corners within 34 m of the ego),
without embedding a city-sized map in every 20 s scene.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from autolabel.elements import VectorMap
from autolabel.io.mcap_writer import SceneLogWriter
from autolabel.scene import SceneInfo
from autolabel.world import World

if TYPE_CHECKING:
    from autolabel.sim.scene_sim import SimConfig


@dataclass(frozen=True)
class SimulatedLog:
    path: Path
    sweeps: int
    points: int
    gt_elements: int
    images: int = 0


def gt_near_drive(gt: VectorMap, xy_m: np.ndarray, margin_m: float) -> VectorMap:
    """The elements of `gt` within `margin_m` of the drive polyline `xy_m` [N, 2], uncut."""
    drive = LineString(xy_m) if len(xy_m) > 1 else Point(xy_m[0])
    corridor = drive.buffer(margin_m)
    geoms = [el.geometry() for el in gt]
    keep = shapely.intersects(geoms, corridor) if geoms else np.zeros(0, bool)
    return VectorMap(
        tuple(el for el, k in zip(gt, keep, strict=True) if k), frame=gt.frame, origin=gt.origin
    )


def write_simulated_log(
    world: World,
    out_path: str | Path,
    *,
    lidar_name: str = "vlp32",
    seconds: float = 20.0,
    seed: int = 0,
    name: str | None = None,
    gt_margin_m: float = 50.0,
    progress: Callable[[], None] | None = None,
    cameras: bool = False,
    camera_hz: float = 2.0,
    camera_size_px: tuple[int, int] = (480, 270),
    sim: SimConfig | None = None,
) -> SimulatedLog:
    """Simulate one scene (autolabel.sim.simulate_scene) into `out_path`; `progress()` per sweep.

    `cameras`: also the 6-camera rig at `camera_hz` (a divisor of the 10 Hz sweep rate),
    images of `camera_size_px` (width, height). `sim`: the scene's contents and ego drive
    (default SimConfig())."""
    from autolabel.sim.camera import CameraSimulator, nuscenes_rig
    from autolabel.sim.lidar import build_lidar
    from autolabel.sim.scene_sim import SimConfig, iter_scene

    lidar = build_lidar(lidar_name)
    sim = sim or SimConfig()
    sweep_hz = sim.sweep_hz
    every = round(sweep_hz / camera_hz) if camera_hz > 0 else 0
    if cameras and (every < 1 or abs(sweep_hz / every - camera_hz) > 1e-6):
        raise ValueError(
            f"camera_hz must divide the {sweep_hz:g} Hz sweep rate (e.g. 2 or 5), got {camera_hz}"
        )
    rig = nuscenes_rig(*camera_size_px) if cameras else ()
    cam_sim = CameraSimulator(world, rig) if cameras else None
    cam_rng = np.random.default_rng([seed, 0xCA])
    out_path = Path(out_path)
    info = SceneInfo(
        name=name or out_path.stem,
        origin=world.gt.origin,
        location=world.name,
        extra={
            "source": "simulated",
            "lidar": lidar_name,
            "seed": str(seed),
            "seconds": repr(seconds),
        },
    )
    xy: list[np.ndarray] = []
    t0: int | None = None
    n_points = 0
    if cameras:
        info.extra["cameras"] = ",".join(c.name for c in rig)
        info.extra["camera_hz"] = repr(float(camera_hz))
    calibs = [c.calibration() for c in rig]
    with SceneLogWriter(out_path, info=info, sensor_to_ego=lidar.extrinsic(), cameras=calibs) as w:
        scene = iter_scene(world, seconds=seconds, lidar=lidar, seed=seed, config=sim)
        for k, (pose, sweep, obstacles) in enumerate(scene):
            w.write_sweep(pose, sweep)
            if cam_sim is not None and k % every == 0:
                w.write_images(cam_sim.capture(pose, obstacles=obstacles, rng=cam_rng))
            xy.append(pose.translation[:2])
            t0 = pose.timestamp_ns if t0 is None else t0
            n_points += len(sweep.points)
            if progress is not None:
                progress()
        if t0 is None:
            raise ValueError(f"the drive through {world.name} produced no sweeps")
        gt = gt_near_drive(world.gt, np.array(xy), gt_margin_m)
        w.write_gt_map(gt, timestamp_ns=t0)
        sweeps, images = w.sweeps_written, w.images_written
    return SimulatedLog(
        path=out_path, sweeps=sweeps, points=n_points, gt_elements=len(gt), images=images
    )
