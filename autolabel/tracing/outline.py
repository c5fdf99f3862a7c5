"""Mask outlines as polygon rings, from either tracing backend, for the per-class rules.

Both backends give the same thing: closed rings [N, 2] in pixel-corner coordinates (u = column,
v = row; autolabel/grid.py), without the repeated closing vertex, with the nesting of holes.
- "potrace": our Potrace (autolabel/tracing/potrace.py), curves flattened to `tolerance_px`.
  Its outline runs along pixel edges, so a filled polygon's trace is unbiased.
- "opencv": cv2.findContours + approxPolyDP (the baseline, REFERENCE.md 7). Its contour runs
  through the centres of the region's edge pixels, i.e. half a pixel inside the region.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Backend = Literal["potrace", "opencv"]
BACKENDS: tuple[str, ...] = ("potrace", "opencv")


@dataclass(frozen=True, eq=False)
class Outline:
    """One closed ring of a mask: `ring` [N, 2] (u, v) px, sign +1 outer / -1 hole, `parent`
    the index of the enclosing outline (-1 at top level), `area_px` the enclosed area."""

    ring: np.ndarray
    sign: int
    parent: int
    area_px: float


def ring_area_px(ring: np.ndarray) -> float:
    """Signed shoelace area of a ring [N, 2] (positive for u-right/v-down clockwise on screen)."""
    u, v = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.dot(u, np.roll(v, -1)) - np.dot(v, np.roll(u, -1)))


def _outlines_potrace(
    mask: np.ndarray, *, alphamax: float, tolerance_px: float, turdsize: int
) -> list[Outline]:
    # imported here: the tracer is optional for the OpenCV baseline
    from autolabel.tracing.potrace import flatten, trace_bitmap

    paths = trace_bitmap(mask, turdsize=turdsize, alphamax=alphamax)
    out = []
    for p in paths:
        ring = np.asarray(flatten(p, tolerance_px=tolerance_px), dtype=np.float64)
        if len(ring) >= 3:
            out.append(
                Outline(
                    ring=ring, sign=int(p.sign), parent=int(p.parent), area_px=abs(float(p.area))
                )
            )
    return out


def _outlines_opencv(
    mask: np.ndarray, *, epsilon_px: float = 0.5, turdsize: int = 2
) -> list[Outline]:
    """Outlines of a bool [H, W] mask by cv2.findContours (RETR_CCOMP: outer rings and their
    holes) + approxPolyDP(epsilon_px), in pixel-corner coordinates. The contour runs through
    the centres of the region's edge pixels, so it lies half a pixel inside the region that
    Potrace's pixel-edge outline encloses; the per-class rules account for that."""
    import cv2  # deferred: the API image has no OpenCV, and the CLI imports this module

    contours, hierarchy = cv2.findContours(
        mask.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE
    )
    if hierarchy is None:
        return []
    hierarchy = hierarchy.reshape(-1, 4)
    out: list[Outline] = []
    index = {}
    for i, c in enumerate(contours):
        parent = int(hierarchy[i, 3])
        area = abs(cv2.contourArea(c))
        pix = len(c)
        # cv2 contours pass through pixel centres; + 0.5 puts them in pixel-corner coordinates
        if epsilon_px > 0 and pix > 3:
            c = cv2.approxPolyDP(c, epsilon_px, closed=True)
        ring = c.reshape(-1, 2).astype(np.float64) + 0.5
        if len(ring) < 3:
            # a one- or two-pixel run: its contour is degenerate, give it the pixel square(s)
            lo, hi = ring.min(axis=0) - 0.5, ring.max(axis=0) + 0.5
            ring = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
            area = float(np.prod(hi - lo))
        if max(area, pix) <= turdsize:
            continue
        index[i] = len(out)
        out.append(
            Outline(ring=ring, sign=1 if parent < 0 else -1, parent=parent, area_px=float(area))
        )
    return [
        Outline(ring=o.ring, sign=o.sign, parent=index.get(o.parent, -1), area_px=o.area_px)
        for o in out
    ]


def mask_outlines(
    mask: np.ndarray,
    *,
    backend: Backend = "potrace",
    alphamax: float = 1.0,
    tolerance_px: float = 0.1,
    epsilon_px: float = 0.5,
    turdsize: int = 2,
) -> list[Outline]:
    """Closed outlines of a bool [H, W] mask, outer rings and holes.

    `alphamax` and `tolerance_px` (flattening) apply to "potrace", `epsilon_px`
    (approxPolyDP) to "opencv". Regions of area <= `turdsize` px are dropped by both.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be [H, W], got shape {mask.shape}")
    if not mask.any():
        return []
    if backend == "potrace":
        return _outlines_potrace(
            mask, alphamax=alphamax, tolerance_px=tolerance_px, turdsize=turdsize
        )
    if backend == "opencv":
        return _outlines_opencv(mask, epsilon_px=epsilon_px, turdsize=turdsize)
    raise ValueError(f"unknown backend {backend!r}; expected one of {BACKENDS}")
