"""Polylines that do not cross themselves: the last step of every traced divider and curb.

A traced outline can curl into a small loop where a region's boundary doubles back within a
pixel or two (a noisy predicted region, a potrace corner at a junction split), and such a curb
crosses itself: shapely's `is_simple` is False, and GIS tools reject or mis-draw it. The loop is
cut out at the crossing point, smallest loop first, until the line is simple. A closed ring
(first point == last) stays closed: a figure-eight keeps its larger lobe.
"""

from __future__ import annotations

import numpy as np
import shapely

from autolabel.tracing.centerline import ends_meet, polyline_length_px


def _crossing(p: np.ndarray, closed: bool) -> tuple[int, int, np.ndarray] | None:
    """The crossing of two non-adjacent segments i < j of `p` with the fewest segments between
    them, with its point; None when `p` is simple."""
    segs = shapely.linestrings(np.stack([p[:-1], p[1:]], axis=1))
    tree = shapely.STRtree(segs)
    a, b = tree.query(segs, predicate="intersects")
    n = len(segs)
    keep = b > a + 1
    if closed:
        keep &= ~((a == 0) & (b == n - 1))  # the ring's closing vertex joins them
    a, b = a[keep], b[keep]
    if not len(a):
        return None
    k = int(np.argmin(b - a))
    i, j = int(a[k]), int(b[k])
    where = shapely.intersection(segs[i], segs[j])
    point = np.asarray(shapely.get_coordinates(where)[0], dtype=np.float64)
    return i, j, point


def without_self_crossings(points: np.ndarray, *, max_cuts: int = 100) -> np.ndarray:
    """`points` [N, 2] with every self-crossing loop cut out (the line runs straight through
    the crossing point instead). Returns `points` itself when it is already simple."""
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 3 or shapely.LineString(p).is_simple:
        return p
    closed = ends_meet(p)
    p = _without_spikes(p)
    for _ in range(max_cuts):
        found = _crossing(p, closed)
        if found is None:
            break
        i, j, x = found
        loop = np.vstack([x, p[i + 1 : j + 1], x])  # segment i -> the loop -> segment j
        rest = np.vstack([p[: i + 1], x, p[j + 1 :]])
        if polyline_length_px(loop) <= polyline_length_px(rest) or len(loop) < 4:
            p = rest
        else:
            p = loop  # the line is mostly this loop: keep it (a ring), drop the tails
            closed = True
        p = _without_spikes(p[np.r_[True, np.any(np.diff(p, axis=0) != 0, axis=1)]])
        if len(p) < 4:
            break
    return p


def _without_spikes(p: np.ndarray) -> np.ndarray:
    """Drop the vertices where the line turns straight back on itself (two adjacent segments
    overlap: not simple, and no crossing of non-adjacent segments to cut)."""
    while len(p) >= 3:
        d = np.diff(p, axis=0)
        cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
        back = np.flatnonzero((np.abs(cross) <= 1e-12) & ((d[:-1] * d[1:]).sum(axis=1) < 0))
        if not len(back):
            break
        p = np.delete(p, back[0] + 1, axis=0)
    return p
