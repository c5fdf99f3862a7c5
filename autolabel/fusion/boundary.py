"""Curbs on the fusion canvas: the seam between two off-road regions that meet, the fill past
the covered edge, and the cut of a fused curb where it runs along cells no keyframe covered."""

from __future__ import annotations

import cv2
import numpy as np
import shapely
from shapely.geometry import LineString

from autolabel.elements import MapElement
from autolabel.fusion.cells import densify
from autolabel.fusion.config import FusionConfig
from autolabel.grid import BOUNDARY, BevGrid


def boundary_seam(masks: np.ndarray, class_ids: np.ndarray, max_overlap: float) -> np.ndarray:
    """float32 [H, W]: 1 on the cells of a keyframe that lie in none of its boundary instances
    but within a cell of two distinct ones (sharing at most `max_overlap` of the smaller's
    cells): the one-cell line between two off-road regions that meet along a curb. The model's
    duplicates of one region lie on one another, and the cells along their common edge are no
    seam."""
    kernel = np.ones((3, 3), np.uint8)
    own = [m for m, c in zip(masks, class_ids, strict=True) if c == BOUNDARY and m.any()]
    seam = np.zeros(masks.shape[1:], bool)
    if len(own) < 2:
        return seam.astype(np.float32)
    inside = np.logical_or.reduce(own)
    grown = [cv2.dilate(m.view(np.uint8), kernel).view(bool) for m in own]
    sizes = [int(m.sum()) for m in own]
    boxes = [cv2.boundingRect(g.view(np.uint8)) for g in grown]  # x, y, w, h
    for i in range(len(own)):
        for j in range(i + 1, len(own)):
            (xi, yi, wi, hi), (xj, yj, wj, hj) = boxes[i], boxes[j]
            x0, y0 = max(xi, xj), max(yi, yj)
            x1, y1 = min(xi + wi, xj + wj), min(yi + hi, yj + hj)
            if x0 >= x1 or y0 >= y1:
                continue
            win = (slice(y0, y1), slice(x0, x1))
            meet = grown[i][win] & grown[j][win]
            if not meet.any():
                continue
            if (own[i][win] & own[j][win]).sum() <= max_overlap * min(sizes[i], sizes[j]):
                seam[win] |= meet
    return (seam & ~inside).astype(np.float32)


def extend_labels(labels: np.ndarray, covered: np.ndarray, band_px: int) -> np.ndarray:
    """`labels` (int32 [H, W]) with each uncovered cell within `band_px` of a covered one
    given its nearest covered cell's label: regions carried past the covered edge, never
    joined there."""
    if covered.all() or not covered.any():
        return labels
    dist, nearest = cv2.distanceTransformWithLabels(
        (~covered).view(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    lut = np.zeros(int(nearest.max()) + 1, labels.dtype)
    lut[nearest[covered]] = labels[covered]
    band = ~covered & (dist <= band_px)
    out = labels.copy()
    out[band] = lut[nearest[band]]
    return out


def grown_boxes(labels: np.ndarray, stats: np.ndarray) -> np.ndarray:
    """cv2's component stats (x, y, w, h, area per label) with each box grown to hold the
    label's cells in `labels`; areas as they were."""
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols]
    n = len(stats)
    lo_r, lo_c = np.full(n, labels.shape[0]), np.full(n, labels.shape[1])
    hi_r, hi_c = np.full(n, -1), np.full(n, -1)
    np.minimum.at(lo_r, lab, rows)
    np.minimum.at(lo_c, lab, cols)
    np.maximum.at(hi_r, lab, rows)
    np.maximum.at(hi_c, lab, cols)
    out = stats.copy()
    out[1:, 0], out[1:, 1] = lo_c[1:], lo_r[1:]
    out[1:, 2], out[1:, 3] = hi_c[1:] - lo_c[1:] + 1, hi_r[1:] - lo_r[1:] + 1
    return out


def drop_uncovered_runs(
    element: MapElement,
    uncovered: np.ndarray,
    grid: BevGrid,
    *,
    margin_px: int = FusionConfig.uncovered_margin_px,
    min_length_m: float = 1.0,
    simplify_m: float = 0.05,
) -> list[MapElement]:
    """Cut a fused boundary polyline where it runs along cells no keyframe covered.

    The fused counterpart of RemoveImageEdges: the edge of the covered area is not a curb.
    The polyline is densified to half a cell first (a long straight curb has no vertices in
    the middle to keep), cut, and each kept run simplified back within `simplify_m`.
    """
    if element.class_id != BOUNDARY:
        return [element]
    near = cv2.dilate(uncovered.astype(np.uint8), np.ones((2 * margin_px + 1,) * 2, np.uint8)) > 0
    dense = densify(element.points, grid.resolution_m / 2)
    rows, cols, inside = grid.cell_of(dense)
    bad = ~inside
    bad[inside] = near[rows[inside], cols[inside]]
    closed = len(dense) > 2 and np.allclose(dense[0], dense[-1])
    if closed and bad.any():
        # a closed outline (an island): start the scan on a dropped point, so that no kept run
        # is split in two where the ring happens to begin
        first = int(np.argmax(bad))
        dense = np.concatenate([dense[first:-1], dense[: first + 1]])
        bad = np.concatenate([bad[first:-1], bad[: first + 1]])
    out = []
    start = None
    for k in range(len(bad) + 1):
        if k < len(bad) and not bad[k]:
            start = k if start is None else start
            continue
        if start is not None and k - start >= 2:
            line = shapely.simplify(LineString(dense[start:k]), simplify_m)
            piece = element.with_points(np.asarray(line.coords))
            if piece.length_m() >= min_length_m:
                out.append(piece)
        start = None
    return out
