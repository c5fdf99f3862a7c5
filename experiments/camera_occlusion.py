"""Does the camera BEV's occlusion test help? (occluded samples get no weight)

One simulated drive is rendered twice by the 6-camera rig with the same noise and lighting: as
simulated (parked cars, clutter, buildings) and with every obstacle removed, so the second
camera BEV is what the ground looks like. The first one's camera BEV is built without and with
the occlusion test (obstacles from the keyframe's own LiDAR BEV, `model_input.lidar_obstacles`)
and compared with the clean one on the cells both see: mean |cam_grey_mean - clean|, the share
of cells off by more than 0.05 (a car painted on the road), and the coverage each keeps.

    .venv/bin/python experiments/camera_occlusion.py [--map procedural:1000] [--seconds 10]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="procedural:1000")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--lidar", default="av2")
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()

    from autolabel.bev import BevConfig, points_xyzi, stream_keyframe_features
    from autolabel.camera_bev import CameraBevProjector, ImageWindow
    from autolabel.grid import BevGrid
    from autolabel.maps import load_world
    from autolabel.model_input import lidar_obstacles
    from autolabel.scene import CameraImage
    from autolabel.sim.camera import CameraSimulator, Lighting, nuscenes_rig
    from autolabel.sim.lidar import build_lidar
    from autolabel.sim.scene_sim import iter_scene

    grid = BevGrid()
    world = load_world(args.map)
    clean_world = dataclasses.replace(world, obstacles=())
    rig = nuscenes_rig(480, 270)
    sim, clean_sim = CameraSimulator(world, rig), CameraSimulator(clean_world, rig)
    proj = CameraBevProjector(grid, {c.name: c.calibration() for c in rig})
    lidar = build_lidar(args.lidar)
    ext = lidar.extrinsic()

    sweeps, shots = [], []  # (t, pose, points) and (pose, images, clean images)
    for k, (pose, sweep, obstacles) in enumerate(
        iter_scene(world, seconds=args.seconds, lidar=lidar, seed=args.seed)
    ):
        pts = points_xyzi(sweep.points)
        pts[:, :3] = ext.apply(pts[:, :3].astype(np.float64)).astype(np.float32)
        sweeps.append((sweep.timestamp_ns, pose, pts))
        if k % 5 == 0:
            seed = [args.seed, k]
            light = Lighting.draw(np.random.default_rng(seed))
            imgs = sim.render(
                pose, obstacles=obstacles, rng=np.random.default_rng(seed), lighting=light
            )
            clean = clean_sim.render(pose, rng=np.random.default_rng(seed), lighting=light)
            # the noise floor: the clean world again, same lighting, other sensor noise
            other = clean_sim.render(pose, rng=np.random.default_rng([*seed, 1]), lighting=light)
            shots.append((pose, imgs, clean, other))
    keyframes = list(stream_keyframe_features(iter(sweeps), None, grid, BevConfig()))

    def window_of(which: int) -> ImageWindow:
        w = ImageWindow(proj)
        for pose, *views in shots:
            for cam, px in zip(rig, views[which], strict=True):
                w.push(CameraImage(int(pose.timestamp_ns), cam.name, b"", "jpeg", px), pose)
        return w

    real, clean, other = window_of(0), window_of(1), window_of(2)
    rows = {
        "noise floor (clean, other noise)": [],
        "without occlusion test": [],
        "with occlusion test": [],
    }
    cover = {k: [] for k in rows}
    ms = {k: 0.0 for k in rows}
    for _, t, pose, x_lidar in keyframes:
        target = clean.features_at(t, pose)
        obst = lidar_obstacles(x_lidar)
        for name, win, occ in (
            ("noise floor (clean, other noise)", other, None),
            ("without occlusion test", real, None),
            ("with occlusion test", real, obst),
        ):
            t0 = time.perf_counter()
            f = win.features_at(t, pose, obstacles=occ)
            ms[name] += time.perf_counter() - t0
            both = (f[4] > 0.05) & (target[4] > 0.05)
            err = np.abs(f[0] - target[0])[both]
            rows[name].append(err)
            cover[name].append(both.sum() / max(1, (target[4] > 0.05).sum()))
    n = len(keyframes)
    print(f"{args.map}, {args.seconds:g} s, {n} keyframes, {len(shots)} captures of 6 cameras")
    print(
        f"{'camera BEV':<34}{'mean |grey - clean|':>20}{'cells off > 0.05':>18}{'coverage':>10}{'ms/kf':>8}"
    )
    for name, errs in rows.items():
        e = np.concatenate(errs)
        print(
            f"{name:<34}{e.mean():>20.4f}{(e > 0.05).mean():>18.3%}"
            f"{np.mean(cover[name]):>10.3f}{1000 * ms[name] / n:>8.0f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
