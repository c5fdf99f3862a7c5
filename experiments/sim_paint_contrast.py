"""Paint vs asphalt in simulated returns: single returns, and 0.15 m cells accumulated over 21
sweeps (2 s around a keyframe), on a procedural world with the vlp32 preset.

    .venv/bin/python experiments/sim_paint_contrast.py [--map procedural:2] [--lidar vlp32]
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np

from autolabel.maps import load_world
from autolabel.sim.lidar import build_lidar
from autolabel.sim.scene_sim import simulate_scene
from autolabel.sim.surface_raster import ROAD, SurfaceRaster


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="procedural:2")
    ap.add_argument("--lidar", default="vlp32")
    ap.add_argument("--seed", type=int, default=2)
    args = ap.parse_args(argv)
    world = load_world(args.map)
    lidar = build_lidar(args.lidar)
    ext = lidar.extrinsic()
    raster = SurfaceRaster(world.surface)
    pts, vals = [], []
    scene = simulate_scene(world, seconds=20, lidar=lidar, seed=args.seed)
    for k, (pose, sweep) in enumerate(itertools.islice(scene, 21)):
        p = sweep.points
        xyz = np.stack([p["x"], p["y"], p["z"]], 1).astype(np.float64)
        pts.append(pose.compose(ext).apply(xyz))
        vals.append(p["intensity"])
        if k == 10:
            center = pose
    xyz, inten = np.vstack(pts), np.concatenate(vals)
    ego = center.inverse().apply(xyz)
    patch = (np.abs(ego[:, 0]) < 30) & (np.abs(ego[:, 1]) < 15)
    g = world.ground_height(xyz[:, :2]) if world.ground_height else np.zeros(len(xyz))
    keep = patch & (np.abs(xyz[:, 2] - g) < 0.3)
    xy, ii = xyz[keep, :2], inten[keep]
    kind, paint = raster.lookup(xy)
    on, bare = paint > 0, (paint == 0) & (kind == ROAD)
    print(
        f"single returns: paint {on.sum()} mean {ii[on].mean():.1f} p50 {np.median(ii[on]):.0f}"
        f" | asphalt {bare.sum()} mean {ii[bare].mean():.1f} p50 {np.median(ii[bare]):.0f}"
    )
    cell = np.floor(xy / 0.15).astype(np.int64)
    _, inv, cnt = np.unique(
        cell[:, 0] * 1_000_003 + cell[:, 1], return_inverse=True, return_counts=True
    )
    mean = np.bincount(inv, ii) / cnt
    cell_paint = np.bincount(inv, on.astype(float)) / cnt > 0.5
    cell_bare = np.bincount(inv, bare.astype(float)) / cnt > 0.99
    for n_min in (1, 3):
        a, b = mean[cell_paint & (cnt >= n_min)], mean[cell_bare & (cnt >= n_min)]
        print(
            f"cells with >= {n_min} returns: paint {len(a)} mean {a.mean():.1f} | asphalt {len(b)}"
            f" mean {b.mean():.1f} | share of paint cells above the asphalt p90: "
            f"{np.mean(a > np.percentile(b, 90)):.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
