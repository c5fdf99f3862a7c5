"""A corpus of instance masks for checking and timing the tracer (tests and bench/).

200 x 100 frames (the default BEV grid) with the shapes the tracer meets: discs, rotated
rectangles (crossings), thin straight and curved lines (dividers), curb regions touching the
border, masks with holes, one-pixel features, diagonal pixel chains (turn-policy cases), crossing lines, random
polygons and noise blobs.
Deterministic for a given seed.
"""

from __future__ import annotations

import cv2
import numpy as np

FRAME_SHAPE = (200, 100)


def _blank() -> np.ndarray:
    return np.zeros(FRAME_SHAPE, dtype=np.uint8)


def mask_corpus(seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """[(name, bool [200, 100] mask)], 90 masks."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, np.ndarray]] = []
    for k in range(8):  # discs, radius 2..30 px
        m = _blank()
        r = float(rng.uniform(2, 30))
        c = (float(rng.uniform(r, 100 - r)), float(rng.uniform(r, 200 - r)))
        cv2.circle(m, (int(c[0] * 16), int(c[1] * 16)), int(r * 16), 1, -1, cv2.LINE_8, 4)
        out.append((f"disc{k}", m))
    for k in range(10):  # rotated rectangles: crosswalk stripes and whole crossings
        m = _blank()
        w, h = float(rng.uniform(3, 40)), float(rng.uniform(2, 14))
        box = cv2.boxPoints(
            ((rng.uniform(25, 75), rng.uniform(40, 160)), (w, h), rng.uniform(0, 180))
        )
        cv2.fillPoly(m, [np.round(box * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        out.append((f"rect{k}", m))
    for k in range(12):  # thin lines, straight and curved, 1-3 px wide (dividers)
        m = _blank()
        t = np.linspace(0, 1, 40)
        x0, x1 = rng.uniform(5, 95, 2)
        bend = rng.uniform(-30, 30) if k % 2 else 0.0
        xs = x0 + (x1 - x0) * t + bend * np.sin(np.pi * t)
        ys = 5 + 190 * t
        pts = np.round(np.stack([xs, ys], 1) * 16).astype(np.int32)
        cv2.polylines(m, [pts], False, 1, int(1 + k % 3), cv2.LINE_8, 4)
        out.append((f"line{k}", m))
    for k in range(8):  # curb regions: the off-road side of a curve, touching the border
        m = _blank()
        rows = np.arange(200)
        edge = 20 + 15 * k % 50 + 10 * np.sin(rows / (30 + 10 * k)) + rng.uniform(0, 10)
        cols = np.arange(100)[None, :]
        m[(cols < edge[:, None]) if k % 2 else (cols > 100 - edge[:, None])] = 1
        out.append((f"curb{k}", m))
    for k in range(8):  # masks with holes (rings, rectangles with windows, a median)
        m = _blank()
        c = (int(rng.uniform(30, 70)), int(rng.uniform(40, 160)))
        r_out = int(rng.uniform(12, 28))
        cv2.circle(m, c, r_out, 1, -1)
        cv2.circle(m, c, int(r_out * rng.uniform(0.3, 0.7)), 0, -1)
        if k % 2:
            cv2.rectangle(m, (c[0] - 2, c[1] - 2), (c[0] + 2, c[1] + 2), 1, -1)  # island in hole
        out.append((f"holes{k}", m))
    for k in range(6):  # one-pixel features: single pixels, spurs, pinholes, speckles
        m = _blank()
        cv2.rectangle(m, (20, 40), (80, 160), 1, -1)
        for _ in range(6):
            m[int(rng.integers(42, 158)), int(rng.integers(22, 78))] = 0  # pinholes
        for _ in range(4):
            m[int(rng.integers(0, 200)), int(rng.integers(0, 100))] = 1  # isolated pixels
        m[40:44, 81 + k % 3] = 1  # one-pixel-wide spur
        m[100, 10 : 20 + k] = 1
        out.append((f"pixel{k}", m))
    for k in range(6):  # diagonal chains and checkerboard corners (ambiguous turns)
        m = _blank()
        for i in range(30 + 10 * k):
            m[20 + i, 10 + (i * (k + 2)) // 3 % 80] = 1
        m[150:160:2, 40:60:2] = 1
        m[151:161:2, 41:61:2] = 1
        out.append((f"diag{k}", m))
    for k in range(4):  # touching the border: edges, corners, full rows
        m = _blank()
        if k == 0:
            m[:, :8] = 1
        elif k == 1:
            m[:30, :30] = 1
            m[170:, 70:] = 1
        elif k == 2:
            m[0, :] = 1
            m[-1, :] = 1
            m[:, 0] = 1
            m[:, -1] = 1
        else:
            cv2.circle(m, (0, 100), 40, 1, -1)
        out.append((f"border{k}", m))
    for k in range(6):  # crossing dividers: two or three thin lines through each other
        m = _blank()
        for _ in range(2 + k % 2):
            p0 = (int(rng.uniform(0, 100) * 16), int(rng.uniform(0, 60) * 16))
            p1 = (int(rng.uniform(0, 100) * 16), int(rng.uniform(140, 200) * 16))
            cv2.line(m, p0, p1, 1, int(1 + k % 3), cv2.LINE_8, 4)
        out.append((f"cross{k}", m))
    for k in range(10):  # random convex and concave polygons
        m = _blank()
        n = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        rad = rng.uniform(8, 40, n)
        c = rng.uniform([30, 50], [70, 150])
        poly = c + np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
        cv2.fillPoly(m, [np.round(poly * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        out.append((f"poly{k}", m))
    for k in range(12):  # blobs: thresholded smooth noise, arbitrary shapes with holes
        noise = cv2.GaussianBlur(rng.standard_normal(FRAME_SHAPE), (0, 0), 3 + k % 4)
        m = (noise > np.quantile(noise, 0.6 + 0.02 * k)).astype(np.uint8)
        out.append((f"blob{k}", m))
    return [(name, m.astype(bool)) for name, m in out]
