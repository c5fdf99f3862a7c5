"""What the GT of a training or validation cache looks like, per keyframe: crossings, dividers
and curbs per keyframe, crossing size, how the crossings lie against the ego heading, and how
many dividers have a parallel twin close beside them (docs/MAPS.md compares the AV2
validation keyframes with the simulated caches this way).

    .venv/bin/python experiments/cache_gt_stats.py data/cache/val_av2_r data/cache/urban_a ...

Orientation: the long axis of each crossing's minimum rotated rectangle (crossings >= 4 m
long), folded into 0-90 degrees: 0 = along the ego heading (a side crossing, across the cross
street), 90 = across the ego's road; "slanted" = 15-75 degrees.

Twins: dividers >= 4 m long whose midpoint lies 0.3-2.5 m from another divider of the same
keyframe (bike-lane lines, split yellow centres: the AV2 maps draw one line per direction);
"twin gap" is the median of those distances.

Width: the ego's street curb to curb, along the lateral line through the ego (the nearest curb
crossing it on each side, keyframes with a curb within 15 m on both sides: not in a junction),
and how many dividers cross that line between the curbs; "wide bare" = the share of those
keyframes at least 14 m curb to curb with at most 2 lines between (the wide Pittsburgh streets
with a centre pair only).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from shapely.geometry import LineString, Polygon

from autolabel.dataset import iter_samples
from autolabel.grid import BOUNDARY, DIVIDER, PED_CROSSING
from autolabel.maps.geometry import nearest_line_distances

BINS = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.01)
TWIN_M = (0.3, 2.5)


def crossing_axis(points: np.ndarray) -> tuple[float, float]:
    """(long side in metres, its angle to the ego x axis folded into [0, 90] degrees)."""
    ring = np.asarray(Polygon(points).minimum_rotated_rectangle.exterior.coords)[:4]
    sides = [ring[1] - ring[0], ring[2] - ring[1]]
    long = max(sides, key=lambda v: float(np.hypot(*v)))
    return float(np.hypot(*long)), float(np.degrees(np.arctan2(abs(long[1]), abs(long[0]))))


def twin_gaps(dividers: list[np.ndarray]) -> tuple[int, list[float]]:
    """(dividers >= 4 m, the distances of those with a twin TWIN_M away) of one keyframe."""
    dist = nearest_line_distances(dividers)
    return len(dist), [d for d in dist if TWIN_M[0] <= d <= TWIN_M[1]]


WIDE_BARE = (14.0, 2)  # at least this wide curb to curb, at most this many lines between


def ego_street(curbs: list[np.ndarray], dividers: list[np.ndarray]) -> tuple[float, int] | None:
    """(curb-to-curb width at the ego, dividers crossing between), None unless a curb crosses
    the lateral line through the ego within 15 m on both sides."""
    lateral = LineString([(0.0, -15.0), (0.0, 15.0)])

    def hits(lines: list[np.ndarray]) -> list[float]:
        ys: list[float] = []
        for pts in lines:
            if len(pts) < 2:
                continue
            cut = LineString(pts).intersection(lateral)
            for g in getattr(cut, "geoms", [cut]):
                if not g.is_empty:
                    ys += [float(c[1]) for c in np.asarray(g.coords)]
        return ys

    ys = hits(curbs)
    left, right = [y for y in ys if y > 0], [y for y in ys if y < 0]
    if not left or not right:
        return None
    lo, hi = max(right), min(left)
    return hi - lo, sum(lo < y < hi for y in hits(dividers))


def cache_stats(cache: Path) -> dict:
    frames = 0
    counts = {DIVIDER: 0, PED_CROSSING: 0, BOUNDARY: 0}
    lengths, angles, gaps = [], [], []
    n_long = 0
    streets = []
    for s in iter_samples(cache):
        frames += 1
        divs = [e.points for e in s.elements if e.class_id == DIVIDER]
        street = ego_street([e.points for e in s.elements if e.class_id == BOUNDARY], divs)
        if street is not None:
            streets.append(street)
        n, g = twin_gaps(divs)
        n_long += n
        gaps += g
        for e in s.elements:
            counts[e.class_id] += 1
            if e.class_id == PED_CROSSING:
                length, angle = crossing_axis(e.points)
                if length >= 4.0:
                    lengths.append(length)
                    angles.append(angle)
    if not frames:
        raise ValueError(f"{cache}: no keyframes")
    a = np.asarray(angles)
    share = np.histogram(a, bins=BINS)[0] / max(len(a), 1)
    return {
        "keyframes": frames,
        "per_keyframe": {
            "divider": counts[DIVIDER] / frames,
            "ped_crossing": counts[PED_CROSSING] / frames,
            "boundary": counts[BOUNDARY] / frames,
        },
        "crossing_long_side_m_median": float(np.median(lengths)) if lengths else None,
        "crossing_angle_share": [float(v) for v in share],
        "crossings_slanted": float(((a > 15) & (a < 75)).mean()) if len(a) else None,
        "divider_twins": len(gaps) / max(n_long, 1),
        "divider_twin_gap_m_median": float(np.median(gaps)) if gaps else None,
        "street_keyframes": len(streets),
        "street_width_m_median": float(np.median([w for w, _ in streets])) if streets else None,
        "wide_bare": (
            sum(w >= WIDE_BARE[0] and n <= WIDE_BARE[1] for w, n in streets) / len(streets)
            if streets
            else None
        ),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("caches", type=Path, nargs="+")
    args = ap.parse_args()
    bins = " ".join(
        f"{int(lo)}-{int(round(hi))}" for lo, hi in zip(BINS[:-1], BINS[1:], strict=True)
    )
    print(
        f"{'cache':<22}{'kf':>6}{'div/kf':>8}{'ped/kf':>8}{'bnd/kf':>8}{'ped m':>7}  "
        f"crossing angle shares ({bins} deg)  slanted  twins  twin gap  street kf  width  wide bare"
    )
    for cache in args.caches:
        st = cache_stats(cache)
        pk = st["per_keyframe"]
        med = st["crossing_long_side_m_median"]
        print(
            f"{cache.name:<22}{st['keyframes']:>6}{pk['divider']:>8.1f}{pk['ped_crossing']:>8.1f}"
            f"{pk['boundary']:>8.1f}{(med or 0):>7.1f}  "
            + " ".join(f"{v:.2f}" for v in st["crossing_angle_share"])
            + f"  {st['crossings_slanted'] or 0:.2f}"
            + f"  {st['divider_twins']:.2f}  {st['divider_twin_gap_m_median'] or 0:.2f} m"
            + f"  {st['street_keyframes']:>9}  {st['street_width_m_median'] or 0:5.1f} m"
            + f"  {st['wide_bare'] or 0:.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
