"""How far the BEV's road surface fit lies from the road, per cache (per log for AV2 caches).

The height channels are heights above a smooth surface fitted to the lowest points of the
patch (`bev._surface_fit`: a spline along the heading, a quadratic across it, since session
21; a quadratic over the patch before). Where that surface follows the road, a cell of road
paint has its lowest point near 0; where it does not (relief under the road; before session
21 a street that climbs behind a flat junction), the road reads as raised and `BevConfig.drop_moving` no
longer sees the cars that pass over it. This reports, over the observed cells under the GT
divider and crossing masks (paint lies on the road), the median |lowest height| and the
share above 0.15 m (a curb's height; a car standing on the paint also counts there) and
above 0.5 m (`bev.MOVING_HEIGHT_M`: ground taken for something standing), and the share of
keyframes with more than a fifth of those cells above 0.15 m; then over the whole observed
road (the cells outside every boundary mask), the median over keyframes of each keyframe's
median |lowest height|, and the share of keyframes where that exceeds 0.15 m.

    .venv/bin/python experiments/ground_fit.py data/cache/val_av2_r_w2d data/cache/w2d/urban_a ...
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path

import numpy as np

from autolabel.bev import BEV_CHANNELS, HEIGHT_SCALE_M, MOVING_HEIGHT_M
from autolabel.dataset import iter_samples
from autolabel.grid import BOUNDARY

H_MIN = BEV_CHANNELS.index("height_min")
OBSERVED = BEV_CHANNELS.index("observed")
CURB_M = 0.15
MIN_CELLS = 20  # keyframes with fewer observed paint cells are left out


def keyframe_heights(bev: np.ndarray, masks: np.ndarray, class_ids: np.ndarray) -> np.ndarray:
    """Lowest heights (m) of the observed cells under the keyframe's divider and crossing
    masks."""
    paint = masks[class_ids != BOUNDARY]
    if not len(paint):
        return np.zeros(0)
    cells = paint.any(axis=0) & (bev[OBSERVED] > 0)
    return bev[H_MIN][cells] * HEIGHT_SCALE_M


def road_heights(bev: np.ndarray, masks: np.ndarray, class_ids: np.ndarray) -> np.ndarray:
    """Lowest heights (m) of the observed road cells: outside every boundary (off-road) mask."""
    off = masks[class_ids == BOUNDARY].any(axis=0) if (class_ids == BOUNDARY).any() else False
    return bev[H_MIN][~off & (bev[OBSERVED] > 0)] * HEIGHT_SCALE_M


def group_of(cache: Path, token: str) -> str:
    """An AV2 keyframe's log (tokens `av2:LOG/...`), else the cache."""
    return token.split("/")[0][:12] if token.startswith("av2:") else cache.name


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("caches", type=Path, nargs="+")
    ap.add_argument("--max-keyframes", type=int, default=300, help="per group (default 300)")
    args = ap.parse_args()
    print(
        f"{'cache or log':<22}{'kf':>5}  med |h|  >0.15 m  >0.5 m  kf with >20 % above 0.15 m"
        "  road: med |h|  kf with med > 0.15 m"
    )
    for cache in args.caches:
        rows: dict[str, list[np.ndarray]] = collections.defaultdict(list)
        roads: dict[str, list[float]] = collections.defaultdict(list)
        for s in iter_samples(cache):
            g = group_of(cache, s.token)
            if len(rows[g]) >= args.max_keyframes:
                continue
            h = keyframe_heights(s.bev, s.masks, s.class_ids)
            if len(h) >= MIN_CELLS:
                rows[g].append(h)
                r = road_heights(s.bev, s.masks, s.class_ids)
                roads[g].append(float(np.median(np.abs(r))) if len(r) else 0.0)
        if not rows:
            raise SystemExit(f"{cache}: no keyframe with {MIN_CELLS} observed paint cells")
        for g, hs in rows.items():
            med = np.median([np.median(np.abs(h)) for h in hs])
            above = np.array([(h > CURB_M).mean() for h in hs])
            high = np.mean([(h > MOVING_HEIGHT_M).mean() for h in hs])
            print(
                f"{g:<22}{len(hs):>5}  {med:6.3f}  {above.mean():7.3f}  {high:6.3f}"
                f"  {(above > 0.2).mean():27.2f}"
                f"  {np.median(roads[g]):13.3f}  {np.mean(np.array(roads[g]) > CURB_M):19.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
