"""Standing objects per distance band, real against simulated, at the pose of
experiments/traffic_bands.py: the drivable cells holding a point 0.3-2.5 m above the road
(traffic_bands.standing_cells) grouped into 8-connected blobs of at least MIN_CELLS, and per
band the blob count and the median blob size (cells). Tells "fewer objects" from "objects
showing fewer cells" (a car's footprint is ~97 cells of 0.3 m).

    python experiments/traffic_blobs.py --real runs/real/7fab2350.mcap \
        --map av2:../shared/data/av2/7fab2350-7eaf-3b7e-a39d-6937a4c1bede --seed 900 ... [--sweeps N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from traffic_bands import (  # noqa: E402
    BANDS_M,
    accumulate,
    cell_centres,
    drivable_cells,
    log_keyframe,
    sim_config,
    sim_keyframe,
    standing_cells,
)

MIN_CELLS = 4


def blobs(standing: np.ndarray, drivable: np.ndarray, grid) -> list[tuple[int, int]]:
    """(count, median size) of the standing blobs per band, a blob in the band of its centroid."""
    from scipy import ndimage

    lab, n = ndimage.label(standing & drivable, structure=np.ones((3, 3)))
    xy = cell_centres(grid)
    d = np.hypot(xy[..., 0], xy[..., 1])
    sizes = ndimage.sum(np.ones_like(lab), lab, index=np.arange(1, n + 1))
    dist = ndimage.mean(d, lab, index=np.arange(1, n + 1))
    out = []
    for lo, hi in zip(BANDS_M[:-1], BANDS_M[1:], strict=True):
        m = (sizes >= MIN_CELLS) & (dist >= lo) & (dist < hi)
        out.append((int(m.sum()), int(np.median(sizes[m])) if m.any() else 0))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real", type=Path, required=True)
    ap.add_argument("--map", required=True)
    ap.add_argument("--seed", type=int, action="append", default=[])
    ap.add_argument("--sweeps", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=14.0)
    args = ap.parse_args()

    from autolabel.grid import BevGrid
    from autolabel.maps import load_world

    grid = BevGrid()
    sim = sim_config([])
    t, pose, sw = log_keyframe(args.real, args.sweeps, None)
    rows = [
        (
            "real",
            blobs(
                standing_cells(accumulate(sw, pose), grid),
                drivable_cells(load_world(args.map, seed=0), pose, grid),
                grid,
            ),
        )
    ]
    for seed in args.seed:
        world = load_world(args.map, seed=seed)
        _t, p, s = sim_keyframe(world, seed, args.sweeps, t, args.seconds, sim)
        rows.append(
            (
                f"sim {seed}",
                blobs(standing_cells(accumulate(s, p), grid), drivable_cells(world, p, grid), grid),
            )
        )
    names = [
        f"{lo:g}-{hi:g}" if np.isfinite(hi) else f"{lo:g}+"
        for lo, hi in zip(BANDS_M[:-1], BANDS_M[1:], strict=True)
    ]
    print(
        f"{args.sweeps} sweep(s): blobs of >= {MIN_CELLS} standing drivable cells, count / median cells per band"
    )
    print(f"{'':<10}" + "".join(f"{n:>14}" for n in names))
    for name, r in rows:
        print(f"{name:<10}" + "".join(f"{c:>8} / {s:<4}" for c, s in r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
