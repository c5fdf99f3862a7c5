"""Cell arithmetic of the fusion canvas: sub-grids of it, windows on it, warps onto it."""

from __future__ import annotations

import cv2
import numpy as np

from autolabel.elements import Pose
from autolabel.grid import BevGrid


def offset_px(outer: BevGrid, inner: BevGrid) -> tuple[int, int]:
    uv = outer.to_px(np.array([[inner.x_max_m, inner.y_max_m]]))[0]
    return int(round(uv[1])), int(round(uv[0]))


def sub_grid(grid: BevGrid, r0: int, r1: int, c0: int, c1: int) -> BevGrid:
    """The grid of rows [r0, r1) and columns [c0, c1) of `grid`."""
    res = grid.resolution_m
    return BevGrid(
        x_min_m=grid.x_max_m - r1 * res,
        x_max_m=grid.x_max_m - r0 * res,
        y_min_m=grid.y_max_m - c1 * res,
        y_max_m=grid.y_max_m - c0 * res,
        resolution_m=res,
    )


def window_overlap(
    a: tuple[int, int, tuple[int, ...]], b: tuple[int, int, tuple[int, ...]]
) -> tuple[tuple[slice, slice], tuple[slice, slice]] | None:
    """Two arrays placed on one canvas, each as (row, col of its corner, shape): the slices
    of each that cover their common cells, or None when they share none."""
    r0, r1 = max(a[0], b[0]), min(a[0] + a[2][0], b[0] + b[2][0])
    c0, c1 = max(a[1], b[1]), min(a[1] + a[2][1], b[1] + b[2][1])
    if r0 >= r1 or c0 >= c1:
        return None
    return (
        (slice(r0 - a[0], r1 - a[0]), slice(c0 - a[1], c1 - a[1])),
        (slice(r0 - b[0], r1 - b[0]), slice(c0 - b[1], c1 - b[1])),
    )


def window_affine(canvas: BevGrid, r0: int, c0: int, ego_pose: Pose, grid: BevGrid) -> np.ndarray:
    """2x3 matrix taking the pixel centres of a window of the `canvas` grid whose corner is
    canvas pixel (r0, c0) to source (ego raster on `grid`) pixel centres, cv2-style."""
    dst = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], dtype=np.float64)
    canvas_uv = dst + 0.5 + np.array([c0, r0])
    ego = ego_pose.inverse_apply_2d(canvas.to_m(canvas_uv))
    src = grid.to_px(ego) - 0.5
    return cv2.getAffineTransform(dst.astype(np.float32), src.astype(np.float32))


def densify(points_m: np.ndarray, step_m: float) -> np.ndarray:
    """Insert points along each segment so that none is longer than `step_m`."""
    out = [points_m[:1]]
    for a, b in zip(points_m[:-1], points_m[1:], strict=True):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step_m)))
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)
