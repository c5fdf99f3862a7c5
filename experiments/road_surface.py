"""How the BEV's road surface fit (`bev._surface_fit`) handles the streets it is for, on
synthetic clouds with a known ground: a street climbing 8 % / 12 % away from a flat junction,
a plain grade and a crest with sidewalks 0.15 m up beyond the curbs (roads 12 and 18 m wide),
and the time per fit. Prints, per case, the largest |height_min| on the road and the curb step
as the height channel shows it (sidewalk 3 m beyond the curb minus the road's centre: 0.15 m
when the surface stays on the road).

    .venv/bin/python experiments/road_surface.py
"""

from __future__ import annotations

import time

import numpy as np

from autolabel import bev
from autolabel.bev import HEIGHT_SCALE_M, _surface_fit, bev_features
from autolabel.grid import BevGrid

CASES = {
    "flat": lambda x: 0.0 * x,
    "8 % climb from x = 0": lambda x: np.where(x > 0, 0.08 * x, 0.0),
    "12 % climb from x = 5 m": lambda x: np.where(x > 5, 0.12 * (x - 5), 0.0),
    "4 % grade": lambda x: 0.04 * x,
    "crest (-0.002 x^2)": lambda x: -0.002 * x * x,
}


def main() -> int:
    g = BevGrid()
    rng = np.random.default_rng(0)
    # a commit without bev.ROAD_SURFACE fits the quadratic
    print(f"road surface {getattr(bev, 'ROAD_SURFACE', 'quadratic')!r}")
    print(f"{'ground':<26}{'road half-width':>16}{'road max |h|':>14}{'curb step':>11}")
    for name, lift in CASES.items():
        for half in (6.0, 9.0):
            xy = rng.uniform([-30, -15], [30, 15], (200_000, 2))
            z = np.where(np.abs(xy[:, 1]) > half, 0.15, 0.0) + lift(xy[:, 0])
            z += rng.normal(0, 0.005, len(z))
            pts = np.column_stack([xy, z, np.full(len(z), 10.0)]).astype(np.float32)
            hmin = bev_features(pts, g)[3] * HEIGHT_SCALE_M
            road_cols = np.abs(15 - (np.arange(100) + 0.5) * 0.3) < half - 0.3
            side = int((15 - (half + 3)) / 0.3)
            step = np.median(hmin[:, side] - hmin[:, 50])
            print(
                f"{name:<26}{half:>14.0f} m{np.abs(hmin[:, road_cols]).max():>12.3f} m{step:>9.3f} m"
            )
    h, w = g.shape
    z_min = np.where(rng.random(h * w) < 0.7, rng.normal(0, 0.02, h * w), np.inf)
    _surface_fit(z_min, g)
    t = time.perf_counter()
    for _ in range(20):
        _surface_fit(z_min, g)
    print(
        f"fit time {(time.perf_counter() - t) / 20 * 1e3:.1f} ms per keyframe (70 % of the cells seen)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
