"""Simulated vs real LiDAR on the Argoverse 2 log 7fab2350 (../shared/data): intensity quantiles
on paint / road / off-road, points per sweep, ground points per m^2 at 10/20/30 m.

The simulator sees the same map (autolabel.maps.av2, city frame), the same ego poses and the AV2
sensor preset; the real sweeps' own buildings and cars are not in the map, so the simulated
scene gets procedural clutter. Masks follow shared/data/README.md: ground = z_ego < 0.3 m and
range < 30 m; paint = within 0.12 m of a marked lane boundary (the GT dividers); road = drivable,
> 0.5 m from markings, outside crossings; off-road = outside the drivable area.

    .venv/bin/python experiments/calibrate_lidar.py [--seeds 3] [--markdown]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pyarrow.feather as feather
import shapely

from autolabel.elements import Pose
from autolabel.grid import DIVIDER, PED_CROSSING
from autolabel.maps.av2 import load_av2
from autolabel.scene import POINT_DTYPE
from autolabel.sim.clutter import scatter_clutter
from autolabel.sim.drive import follow_trajectory
from autolabel.sim.lidar import AV2_AXLE_HEIGHT_M, av2_dual_vlp32c
from autolabel.sim.scene_sim import SweepSimulator, ego_body
from autolabel.sim.surface_raster import ROAD, SurfaceRaster
from autolabel.sim.traffic import place_traffic

LOG = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "data"
    / "av2"
    / "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
)
QUANTILES = (10, 50, 90, 99)
RINGS_M = (10.0, 20.0, 30.0)


def real_sweeps(log: Path) -> list[tuple[int, np.ndarray]]:
    out = []
    for path in sorted((log / "sensors" / "lidar").glob("*.feather")):
        t = feather.read_table(path)
        pts = np.zeros(t.num_rows, POINT_DTYPE)
        for name in ("x", "y", "z", "intensity"):
            pts[name] = t[name].to_numpy().astype(np.float32)
        pts["ring"] = t["laser_number"].to_numpy().astype(np.float32)
        out.append((int(path.stem), pts))
    return out


def classify(world, ego_pose, pts: np.ndarray) -> dict[str, np.ndarray]:
    """Masks of README's table for points in the ego frame (base_link of `ego_pose`)."""
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], 1).astype(np.float64)
    city = ego_pose.apply(xyz)
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    ground = (xyz[:, 2] < 0.3) & (r < 30.0)
    marks = shapely.union_all([e.geometry() for e in world.gt.of_class(DIVIDER)])
    xings = shapely.union_all([e.geometry() for e in world.gt.of_class(PED_CROSSING)])
    drivable = world.surface.drivable
    d_mark = shapely.distance(marks, shapely.points(city[:, :2]))
    in_drv = shapely.contains_xy(drivable, city[:, 0], city[:, 1])
    in_x = shapely.contains_xy(xings, city[:, 0], city[:, 1])
    return {
        "paint": ground & (d_mark < 0.12),
        "road": ground & in_drv & (d_mark > 0.5) & ~in_x,
        "off-road": ground & ~in_drv,
        "crossing": ground & in_x,
        "_ground_any": xyz[:, 2] < 0.3,
        "_r": r,
        "_city": city,
    }


def stats(sweeps: list[tuple[np.ndarray, dict]]) -> dict:
    out: dict = {"points": [len(p) for p, _ in sweeps]}
    for name in [k for k in sweeps[0][1] if not k.startswith("_")]:
        vals = np.concatenate([p["intensity"][m[name]] for p, m in sweeps])
        out[name] = (
            len(vals),
            np.percentile(vals, QUANTILES) if len(vals) else [np.nan] * 4,
            float(vals.mean()) if len(vals) else np.nan,
        )
    dens = []
    for r0 in RINGS_M:
        area = np.pi * ((r0 + 1) ** 2 - (r0 - 1) ** 2)
        n = [np.sum(m["_ground_any"] & (np.abs(m["_r"] - r0) < 1.0)) for _, m in sweeps]
        dens.append(float(np.mean(n)) / area)
    out["density"] = dens
    return out


def simulate(
    world, stamps: list[int], seed: int, lidar, intensity=None
) -> list[tuple[int, np.ndarray, object]]:
    rng = np.random.default_rng(seed)
    poses = []
    for ts in stamps:
        (pose,) = follow_trajectory(world.trajectory, seconds=0.0, rate_hz=10.0, start_ns=ts)
        poses.append(pose)
    region = shapely.MultiPoint([p.translation[:2] for p in poses]).buffer(lidar.max_range_m)
    clutter = scatter_clutter(world, seed=seed, region=region)
    bodies = [ego_body(_on_ground(world, p)) for p in poses]
    traffic = place_traffic(world, ego_path=bodies, seconds=10.0, seed=seed)
    clutter = clutter + traffic.static
    sim = SweepSimulator(world, lidar, intensity=intensity)
    out = []
    for k, pose in enumerate(poses):
        ground_pose = _on_ground(world, pose)
        moving = traffic.obstacles_at(5.0 + 0.1 * k, ego=bodies[k].buffer(0.5))
        sweep = sim.sweep(ground_pose, obstacles=clutter + moving, rng=rng)
        out.append((stamps[k], sweep.points, ground_pose))
    return out


def _on_ground(world, pose):
    """AV2's ego origin is the rear axle; the simulator's base_link sits on the ground."""
    z = float(world.ground_height(pose.translation[None, :2])[0])
    return Pose(
        pose.rotation, np.array([pose.translation[0], pose.translation[1], z]), pose.timestamp_ns
    )


def to_ego(points: np.ndarray, lidar) -> np.ndarray:
    """Sensor-frame points -> base_link (the real AV2 sweeps are stored in the ego frame)."""
    ext = lidar.extrinsic()
    xyz = np.stack([points["x"], points["y"], points["z"]], 1).astype(np.float64)
    out = points.copy()
    e = ext.apply(xyz)
    out["x"], out["y"], out["z"] = e[:, 0], e[:, 1], e[:, 2]
    return out


def fmt_q(q) -> str:
    return " / ".join(f"{v:.0f}" for v in q)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--log", type=Path, default=LOG)
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)
    args.intensity = None
    if not args.log.is_dir():
        print(f"skip: {args.log} not present", file=sys.stderr)
        return 0
    world = load_av2(args.log, frame="city", seed=0)
    real = real_sweeps(args.log)
    stamps = [ts for ts, _ in real]
    real_rows = []
    for ts, pts in real:
        (pose,) = follow_trajectory(world.trajectory, seconds=0.0, rate_hz=10.0, start_ns=ts)
        # real points are in the AV2 ego frame (rear axle): classify with the recorded pose
        real_rows.append((pts, classify(world, pose, pts)))
    lidar = av2_dual_vlp32c()
    raster = SurfaceRaster(world.surface)
    sim_rows = []
    for seed in range(args.seeds):
        for _ts, pts, gpose in simulate(world, stamps, seed, lidar, args.intensity):
            # into the AV2 ego frame (rear axle, AV2_AXLE_HEIGHT_M above the ground) so that
            # README's z_ego < 0.3 m ground test means the same for both
            ego = to_ego(pts, lidar)
            ego["z"] -= AV2_AXLE_HEIGHT_M
            axle = Pose(gpose.rotation, gpose.translation + [0, 0, AV2_AXLE_HEIGHT_M])
            masks = classify(world, axle, ego)
            # the simulator knows where its paint is: exact paint vs bare asphalt
            kind, paint = raster.lookup(masks["_city"][:, :2])
            ground = masks["_ground_any"] & (masks["_r"] < 30.0)
            masks["sim: on a paint mark"] = ground & (paint > 0)
            masks["sim: bare asphalt"] = ground & (kind == ROAD) & (paint == 0)
            sim_rows.append((ego, masks))
    rs, ss = stats(real_rows), stats(sim_rows)
    print(
        f"# LiDAR calibration: AV2 log {args.log.name[:8]}, {len(real)} real sweeps vs "
        f"{len(sim_rows)} simulated ({args.seeds} seeds x {len(stamps)} poses)\n"
    )
    print(
        "| where | real points | real p10 / p50 / p90 / p99 (mean) | sim points | sim p10 / p50 / p90 / p99 (mean) |"
    )
    print("|---|---|---|---|---|")
    for name in ("paint", "road", "off-road", "crossing"):
        (rn, rq, rm), (sn, sq, sm) = rs[name], ss[name]
        print(f"| {name} | {rn} | {fmt_q(rq)} ({rm:.1f}) | {sn} | {fmt_q(sq)} ({sm:.1f}) |")
    for name in ("sim: on a paint mark", "sim: bare asphalt"):
        sn, sq, sm = ss[name]
        print(f"| {name} | - | - | {sn} | {fmt_q(sq)} ({sm:.1f}) |")
    print("\n| | real | sim |\n|---|---|---|")
    print(f"| points per sweep | {np.mean(rs['points']):.0f} | {np.mean(ss['points']):.0f} |")
    for r0, a, b in zip(RINGS_M, rs["density"], ss["density"], strict=True):
        print(f"| ground points per m^2 at {r0:.0f} m | {a:.2f} | {b:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
