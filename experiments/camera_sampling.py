"""How well does the camera BEV show the paint? Per-cell sampling (CameraBevConfig.supersample).

One simulated drive with the 6-camera rig, written to a scene log and read back as labeling
reads it; the camera BEV of every keyframe is built with 1 x 1 (the cell centre), 2 x 2 and
3 x 3 samples per cell. For each, how the GT divider cells stand out from the road cells away
from any divider or curb: the AUC of `cam_grey_mean` and of `cam_grey_max` (0.5 = no
signal, 1 = every divider cell brighter than every road cell), the medians, and the time per
keyframe.

    .venv/bin/python experiments/camera_sampling.py [--map procedural:1000] [--seconds 6]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(a positive scores above a negative), ties half (Mann-Whitney U / (n_pos n_neg))."""
    values = np.concatenate([pos, neg])
    order = values.argsort(kind="stable")
    ranks = np.empty(len(values))
    ranks[order] = np.arange(1, len(values) + 1)
    # average ranks of ties
    _, inv, counts = np.unique(values, return_inverse=True, return_counts=True)
    sums = np.bincount(inv, weights=ranks)
    ranks = (sums / counts)[inv]
    u = ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2
    return float(u / (len(pos) * len(neg)))


def divider_and_road_values(samples) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """`cam_grey_mean` (0) and `cam_grey_max` (1) of camera-BEV samples on the GT divider
    cells, and on the road cells away from dividers (2 px) and curbs, where a camera saw them."""
    import cv2

    from autolabel.grid import CLASSES

    div_vals: dict[int, list[np.ndarray]] = {0: [], 1: []}
    road_vals: dict[int, list[np.ndarray]] = {0: [], 1: []}
    for s in samples:
        cls = s.class_ids
        div = s.masks[cls == CLASSES.index("divider")].any(0)
        bnd = s.masks[cls == CLASSES.index("boundary")].any(0)
        near = cv2.dilate(div.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        seen = s.bev[4] > 0.3
        for ch in (0, 1):
            div_vals[ch].append(s.bev[ch][div & seen])
            road_vals[ch].append(s.bev[ch][~near & ~bnd & seen])
    return (
        {ch: np.concatenate(v) for ch, v in div_vals.items()},
        {ch: np.concatenate(v) for ch, v in road_vals.items()},
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="procedural:1000")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--lidar", default="av2")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--samples", default="1,2,3", help="supersample values to compare")
    args = ap.parse_args()

    from autolabel.camera_bev import CameraBevConfig, CameraBevProjector, stream_camera_features
    from autolabel.datagen import DatagenConfig, _samples
    from autolabel.io.mcap_reader import SceneLogReader
    from autolabel.logs.simulated import write_simulated_log
    from autolabel.maps import load_world

    world = load_world(args.map)
    dcfg = DatagenConfig(lidar=args.lidar, seconds=args.seconds, cameras=True)
    grid = dcfg.grid
    print(f"{args.map}, {args.seconds:g} s drive, 6 cameras 480 x 270 at 2 Hz")
    print(f"{'samples/cell':<14}{'AUC grey_mean':>14}{'AUC grey_max':>14}"
          f"{'divider p50':>12}{'road p50':>10}{'ms/kf':>8}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "scene.mcap"
        write_simulated_log(
            world, log, lidar_name=args.lidar, seconds=args.seconds, seed=args.seed, cameras=True
        )
        for n in (int(v) for v in args.samples.split(",")):
            with SceneLogReader(log) as r:
                keyframes = [(t, r.pose_at(t)) for t in r.keyframe_times(hz=2.0)]
                proj = CameraBevProjector(grid, r.cameras, CameraBevConfig(supersample=n))
                images = list(r.iter_images())  # decoded once, outside the timing
                t0 = time.perf_counter()
                stream = list(stream_camera_features(images, keyframes, r.pose_at, proj))
                dt = time.perf_counter() - t0
            samples = list(_samples(world, args.seed, iter(stream), dcfg))
            d, rd = divider_and_road_values(samples)
            print(
                f"{f'{n} x {n}':<14}{auc(d[0], rd[0]):>14.3f}{auc(d[1], rd[1]):>14.3f}"
                f"{np.median(d[0]):>12.3f}{np.median(rd[0]):>10.3f}"
                f"{1000 * dt / max(1, len(stream)):>8.0f}"
            )
    print(f"{len(samples)} keyframes inside the map; images decoded once, not timed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
