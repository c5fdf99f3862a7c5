"""Which ground should the camera BEV sample on? Flat base_link, the LiDAR road surface, the truth.

The camera BEV puts each cell on a ground height and samples the images there ("project each
BEV cell on the local ground surface"). Labeling projects on z = 0 in
base_link: right under a car resting on flat ground, metres off on real terrain (a 2 % sag
15 m ahead is 0.3 m). This bench simulates one drive with LiDAR and the 6-camera rig, reads it
back as labeling does, and builds every keyframe's camera BEV three ways:

  flat    z = 0 in base_link (what the models are trained and labeled with today)
  lidar   the keyframe's LiDAR road surface (`bev.road_ground`: the trimmed road-surface fit to
          the lowest point per cell that the LiDAR height channels are measured from)
  truth   the simulated world's own ground under each cell (the ceiling; no log has it)

For each it prints how well `cam_grey_mean` / `cam_grey_max` separate the GT divider cells
from road cells away from dividers and curbs (AUC, 0.5 = no signal), as experiments/camera_sampling.py
does, and the camera BEV time per keyframe.

    .venv/bin/python experiments/camera_ground.py --map av2:../shared/data/av2/7fab2350-7eaf-3b7e-a39d-6937a4c1bede
    .venv/bin/python experiments/camera_ground.py --map procedural:1000 --terrain
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from camera_sampling import auc, divider_and_road_values  # noqa: E402


def true_ground(world, pose, grid) -> np.ndarray:
    """The world's ground under each cell centre, as z in the ego frame of `pose` [H, W]."""
    h, w = grid.shape
    cc, rr = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    xy = grid.to_m(np.stack([cc.ravel(), rr.ravel()], axis=1))
    ego = np.column_stack([xy, np.zeros(len(xy))])
    p = ego @ pose.rotation.T + pose.translation
    p[:, 2] = world.ground_height(p[:, :2]) if world.ground_height is not None else 0.0
    back = (p - pose.translation) @ pose.rotation  # R^T (p - t)
    return back[:, 2].reshape(h, w)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="procedural:1000")
    ap.add_argument("--terrain", action="store_true", help="off-road terrain (sim/terrain.py)")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--lidar", default="av2")
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()

    from autolabel.bev import SweepWindow, road_ground
    from autolabel.camera_bev import CameraBevProjector, stream_camera_features
    from autolabel.datagen import DatagenConfig, _samples
    from autolabel.grid import CLASSES
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.logs.simulated import write_simulated_log
    from autolabel.maps import load_world
    from autolabel.sim.terrain import with_terrain

    world = load_world(args.map)
    if args.terrain:
        world = with_terrain(world, seed=args.seed)
    dcfg = DatagenConfig(lidar=args.lidar, seconds=args.seconds, cameras=True)
    grid = dcfg.grid
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "scene.mcap"
        write_simulated_log(
            world, log, lidar_name=args.lidar, seconds=args.seconds, seed=args.seed, cameras=True
        )
        with SceneLogReader(log) as r:
            keyframes = [(t, r.pose_at(t)) for t in r.keyframe_times(hz=2.0)]
            proj = CameraBevProjector(grid, r.cameras)
            images = list(r.iter_images())  # decoded once, outside the timing
            window = SweepWindow(window_s=dcfg.bev.window_s)
            for sw in r.iter_sweeps():
                window.push(sw.timestamp_ns, r.pose_at(sw.timestamp_ns), sw.points)
            t0 = time.perf_counter()
            lidar = [road_ground(window.points_at(t, p), grid) for t, p in keyframes]
            t_lidar = (time.perf_counter() - t0) / max(1, len(keyframes))
            pose_at = r.pose_at
        grounds = {
            "flat": None,
            "lidar": lidar,
            "truth": [true_ground(world, p, grid) for _, p in keyframes],
        }
        print(
            f"{args.map}{' with terrain' if args.terrain else ''}, {args.seconds:g} s drive, "
            f"{len(keyframes)} keyframes, 6 cameras 480 x 270 at 2 Hz"
        )
        print(f"{'ground':<8}{'AUC grey_mean':>14}{'AUC grey_max':>14}{'ms/kf':>8}"
              f"{'|z - truth| p50':>17}{'p90 (m)':>9}")  # fmt: skip
        for name, planes in grounds.items():
            t0 = time.perf_counter()
            stream = list(stream_camera_features(images, keyframes, pose_at, proj, planes=planes))
            dt = (time.perf_counter() - t0) / max(1, len(stream))
            if name == "lidar":
                dt += t_lidar
            samples = list(_samples(world, args.seed, iter(stream), dcfg))
            by_time = {s.token.rsplit("/", 1)[1]: s for s in samples}
            d, rd = divider_and_road_values(samples)
            # ground error on the ego road: cells of no boundary mask, keyframes inside the map
            errs = []
            for k, (t, _) in enumerate(keyframes):
                s = by_time.get(str(t))
                if s is None:
                    continue
                road = ~s.masks[s.class_ids == CLASSES.index("boundary")].any(0)
                z = np.zeros(grid.shape) if planes is None else planes[k]
                errs.append(np.abs(z - grounds["truth"][k])[road])
            e = np.concatenate(errs) if errs else np.array([np.nan])
            print(
                f"{name:<8}{auc(d[0], rd[0]):>14.3f}{auc(d[1], rd[1]):>14.3f}{1000 * dt:>8.0f}"
                f"{np.median(e):>17.3f}{np.percentile(e, 90):>9.3f}"
            )
    print(f"{len(samples)} keyframes inside the map; images decoded once, not timed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
